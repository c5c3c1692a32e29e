"""Replay to .rrd: wall time, peak memory and recording size against the log.

\b
    python bench/bench_replay.py          # mhri_replay/sample_logs/task_01.mcap, default model
    python bench/bench_replay.py LOG.mcap --model m.pt --repeat 3

Each measurement runs in a fresh process (so peak RSS is its own): a bare iteration
of every message of the file with the mcap library (the baseline), and
``mhri_replay.apps.replay.replay()`` of the same log with the model to a .rrd (the
streaming predictions, t-SNE placement and the Rerun recording, with the model
loaded first and not timed; the imports of rerun and the scoring, paid once a process,
are timed apart). Figures: best wall time of --repeat runs and its ratio
to the bare iteration, peak RSS above the process's import baseline, and the .rrd
size as a ratio to the log's size. Targets: under 5 s for the 3-minute sample
session; a recording at most 1.5 times the log.
"""

from __future__ import annotations

import multiprocessing as mp
import resource
import tempfile
import time
from pathlib import Path

import click

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 5.0
TARGET_SIZE_RATIO = 1.5


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def _bare(path: str, q) -> None:
    from mcap.reader import make_reader

    base = _peak_mb()
    t = time.perf_counter()
    with open(path, "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages())
    q.put((time.perf_counter() - t, _peak_mb() - base, n, 0.0))


def _replay(path: str, model: str | None, out: str, q) -> None:
    from mhri_replay.apps.replay import replay
    from mhri_replay.model.checkpoint import load_checkpoint

    lm = load_checkpoint(model)
    base = _peak_mb()
    t = time.perf_counter()
    # Imported once a process, before the first session: timed apart from the replay.
    import rerun  # noqa: F401

    import mhri_replay.engine.evaluate
    import mhri_replay.viz.recording  # noqa: F401

    imports = time.perf_counter() - t
    t = time.perf_counter()
    replay([path], lm, out)
    q.put((time.perf_counter() - t, _peak_mb() - base, Path(out).stat().st_size, imports))


def run(target, *args) -> tuple:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(*args, q))
    p.start()
    result = q.get()
    p.join()
    return result


@click.command()
@click.argument("log", required=False, type=click.Path(exists=True, dir_okay=False))
@click.option(
    "--model",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="Checkpoint (default: the bundled model).",
)
@click.option("--repeat", type=int, default=3, show_default=True)
def main(log: str | None, model: str | None, repeat: int) -> None:
    path = Path(log or REPO / "mhri_replay" / "sample_logs" / "task_01.mcap")
    size = path.stat().st_size
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "replay.rrd")
        bare = min((run(_bare, str(path)) for _ in range(repeat)), key=lambda r: r[0])
        rep = min((run(_replay, str(path), model, out) for _ in range(repeat)), key=lambda r: r[0])
    from mhri_replay.logs.reader import SessionLog

    duration = SessionLog(path).duration_s
    print(
        f"log: {path.name}, {duration:.0f} s of session, {size / 1e6:.2f} MB, "
        f"model: {model or 'default'}; best of {repeat}, one process each"
    )
    print(f"{'':34s}{'wall s':>9s}{'ratio':>8s}{'peak MB':>10s}")
    print(f"{'bare mcap iteration (baseline)':34s}{bare[0]:9.3f}{1.0:8.1f}{bare[1]:10.1f}")
    print(
        f"{'replay() to .rrd with the model':34s}{rep[0]:9.3f}{rep[0] / bare[0]:8.1f}{rep[1]:10.1f}"
    )
    print(f"{'  + imports (rerun, scoring), once':34s}{rep[3]:9.3f}")
    ok_t = "meets" if rep[0] < TARGET_S else "misses"
    print(
        f"replay wall time {rep[0]:.2f} s {ok_t} the target of {TARGET_S:.0f} s "
        f"({duration / rep[0]:.0f}x real time)"
    )
    ratio = rep[2] / size
    ok_s = "meets" if ratio <= TARGET_SIZE_RATIO else "misses"
    print(
        f".rrd {rep[2] / 1e6:.2f} MB = {ratio:.2f}x the log, {ok_s} the target of "
        f"{TARGET_SIZE_RATIO}x"
    )


if __name__ == "__main__":
    main()
