"""Reader throughput and simulator speed.

\b
    python bench/bench_logs.py                 # mhri_replay/sample_logs/*.mcap, or a simulated log
    python bench/bench_logs.py LOG.mcap [...] --repeat 3 --sessions 3

Reader: SessionLog.frames() (protobuf-decoded frames) and .windows() (per-utterance
frame lists) beside a bare iteration of the same file's camera topics with the mcap
library (``make_reader(f).iter_messages()``, undecoded), as MB/s of file and frames/s;
the ratio is ours / bare (1.0 = as fast as the bare library). Best of --repeat runs.
Simulator: session-minutes written per second of wall time, through its Python API
(simulate_session + write_session), one core.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import click

from mhri_replay.core.constants import CAMERA_TOPICS
from mhri_replay.logs.reader import SessionLog


def best_of(repeat: int, fn) -> tuple[float, int]:
    """(seconds of the fastest run, the count it returned)."""
    best, count = float("inf"), 0
    for _ in range(repeat):
        t = time.perf_counter()
        count = fn()
        best = min(best, time.perf_counter() - t)
    return best, count


def bare_mcap(path: Path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages(topics=list(CAMERA_TOPICS.values())))


def our_frames(path: Path) -> int:
    return sum(1 for _ in SessionLog(path).frames())


def our_windows(path: Path) -> int:
    # Frames are counted once per window they fall in; the file is read once.
    return sum(len(fs) for w in SessionLog(path).windows() for fs in w.frames.values())


def bench_reader(paths: list[Path], repeat: int) -> None:
    size = sum(p.stat().st_size for p in paths)
    print(f"reader: {len(paths)} log(s), {size / 1e6:.1f} MB")
    t_bare, n_bare = best_of(repeat, lambda: sum(bare_mcap(p) for p in paths))
    rows = [("mcap make_reader().iter_messages()", t_bare, n_bare)]
    for name, fn in (("SessionLog.frames()", our_frames), ("SessionLog.windows()", our_windows)):
        t, n = best_of(repeat, lambda fn=fn: sum(fn(p) for p in paths))
        rows.append((name, t, n))
    print(f"  {'':36} {'MB/s':>8} {'frames/s':>10} {'frames':>8} {'vs bare':>8}")
    for name, t, n in rows:
        print(f"  {name:36} {size / 1e6 / t:8.1f} {n / t:10.0f} {n:8d} {t_bare / t:8.2f}x")


def bench_simulator(sessions: int) -> None:
    try:
        from mhri_replay.recorders.synth.config import SimConfig
        from mhri_replay.recorders.synth.simulate import simulate_session, write_session
    except ImportError as e:
        print(f"simulator: not available ({e})")
        return
    cfg = SimConfig(seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        minutes = 0.0
        for i in range(sessions):
            sim = simulate_session(cfg, i)
            write_session(sim, cfg, Path(tmp) / f"s{i}.mcap")
            minutes += sim.duration_s / 60
        dt = time.perf_counter() - t
    print(
        f"simulator: {sessions} sessions, {minutes:.1f} session-minutes in {dt:.1f} s = "
        f"{minutes / dt:.2f} session-minutes/s ({minutes * 60 / dt:.0f}x real time)"
    )


def simulated_log(folder: Path) -> list[Path]:
    from mhri_replay.recorders.synth.config import SimConfig
    from mhri_replay.recorders.synth.simulate import simulate_session, write_session

    cfg = SimConfig(seed=1)
    path = folder / "bench.mcap"
    write_session(simulate_session(cfg, 0), cfg, path)
    return [path]


@click.command(help=__doc__)
@click.argument("logs", nargs=-1, type=click.Path(exists=True, path_type=Path))
@click.option("--repeat", default=3, show_default=True, help="Runs per reader; best counts.")
@click.option("--sessions", default=3, show_default=True, help="Sessions to simulate.")
def main(logs: tuple[Path, ...], repeat: int, sessions: int) -> None:
    from mhri_replay.logs.reader import find_logs

    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        samples = repo / "mhri_replay" / "sample_logs"
        paths = find_logs(logs) if logs else sorted(samples.glob("*.mcap"))
        if not paths:
            print("no sample logs: reading a freshly simulated one")
            paths = simulated_log(Path(tmp))
        bench_reader(paths, repeat)
    bench_simulator(sessions)


if __name__ == "__main__":
    main()
