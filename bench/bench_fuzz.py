"""Fuzzing info, replay and eval with hostile and damaged logs; and what a cut-off keeps.

\b
    python bench/bench_fuzz.py --cases 10000              # the full run
    python bench/bench_fuzz.py --cases 500 --cuts 120     # a quick one

Cases, drawn with a seed, in one process with a per-case watchdog (SIGALRM):
- hostile: a well-formed log with extreme contents (tests/hostile.py: escape sequences
  in names, 12,000-character utterances, 520 utterances, fx of 1e12 or Infinity, a JPEG
  header claiming 65000x65000, log times near 2^64, format version 99, only robot
  turns annotated, respond_to naming one id twice, 0 to 8 humans, ...);
- mutated: a small valid log with 1-16 bytes overwritten at random;
- cut: a small valid log cut off at a random byte.
Each case runs ``info`` (inspect_log), replay (replay_session, t-SNE placement included)
and eval (evaluate_logs) with a tiny model, as the commands do. A case ends normally or in
an MhriError; anything else is a traceback, a case past --timeout seconds is a hang.
Peak memory is the process's maximum resident set (ru_maxrss).

The cut-off measure writes one --cut-seconds log with the project's writer and cuts it
at --cuts evenly spaced bytes. A cut stands for a recorder stopped while it wrote the
chunk holding that byte; the loss is the time from that chunk's last message back to
the last message the reader gets (the target: under a second, the writer's chunk).
"""

from __future__ import annotations

import collections
import os
import resource
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

import click
import numpy as np

os.environ.setdefault("TQDM_DISABLE", "1")  # the cases are counted here, not shown
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_case(path: Path, model, steps: collections.Counter) -> None:
    from mhri_replay.apps.info import inspect_log
    from mhri_replay.engine.evaluate import evaluate_logs
    from mhri_replay.logs.reader import SessionLog
    from mhri_replay.viz.replayer import replay_session

    inspect_log(path)
    steps["info"] += 1
    log = SessionLog(path)
    replay_session(model, log, seed=0)
    steps["replay"] += 1
    if log.has_annotations:
        evaluate_logs(model, [str(path)])
        steps["eval"] += 1


def damaged(base: bytes, rng: np.random.Generator, kind: str) -> bytes:
    data = bytearray(base)
    if kind == "cut":
        return bytes(data[:int(rng.integers(1, len(data)))])
    for _ in range(int(rng.integers(1, 17))):
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
    return bytes(data)


def cut_losses(folder: Path, seconds: float, cuts: int) -> list[float]:
    """Seconds of log time lost, for each of ``cuts`` evenly spaced cuts of one log.

    A cut at byte b stands for a recorder stopped while it wrote the chunk that holds b:
    by then it had recorded up to that chunk's last message. What is lost is the time
    from there back to the last message the reader gets from the cut file."""
    from conftest import write_log

    from mhri_replay.core.errors import MhriError
    from mhri_replay.logs.reader import SessionLog

    made = write_log(folder / "whole.mcap", seconds=seconds, fps=10.0, size=(64, 48))
    data = made.path.read_bytes()
    chunks = sorted(SessionLog(made.path)._chunks, key=lambda c: c.offset)
    first_ns = min(t for _, t, _ in made.frames)
    cut = folder / "cut.mcap"
    lost = []
    for k in range(1, cuts + 1):
        b = len(data) * k // (cuts + 1)
        holding = [c for c in chunks if c.offset <= b]
        if not holding:
            continue  # cut before the first chunk: nothing was recorded yet
        recorded_ns = holding[-1].end_ns
        cut.write_bytes(data[:b])
        try:
            kept = max((m.log_time_ns for m in SessionLog(cut).messages()), default=first_ns)
        except MhriError:
            kept = first_ns
        lost.append(max(0, recorded_ns - kept) / 1e9)
    return lost


@click.command()
@click.option("--cases", type=click.IntRange(1), default=1000, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--timeout", type=click.IntRange(1), default=20, show_default=True,
              help="Seconds a case may take before it counts as a hang.")
@click.option("--cuts", type=click.IntRange(0), default=360, show_default=True)
@click.option("--cut-seconds", type=float, default=60.0, show_default=True)
@click.option("--report-every", type=click.IntRange(1), default=1000, show_default=True,
              help="Print the counts so far every this many cases.")
def main(cases: int, seed: int, timeout: int, cuts: int, cut_seconds: float,
         report_every: int) -> None:
    from conftest import write_log
    from hostile import hostile_log
    from tiny_models import tiny_corpus, train_tiny

    from mhri_replay.core.errors import MhriError
    from mhri_replay.model.checkpoint import load_checkpoint
    from mhri_replay.model.predict import compute_threads

    rng = np.random.default_rng(seed)
    tmp = Path(tempfile.mkdtemp(prefix="bench-fuzz-"))
    model = load_checkpoint(train_tiny(tiny_corpus(tmp / "corpus"), tmp / "m.pt", seed=0))
    base = write_log(tmp / "base.mcap", seconds=3, size=(32, 24)).path.read_bytes()
    counts: collections.Counter = collections.Counter()
    steps: collections.Counter = collections.Counter()
    errors: collections.Counter = collections.Counter()
    escapes: list[str] = []
    hangs: list[str] = []
    slowest = (0.0, "")
    signal.signal(signal.SIGALRM, _alarm)
    started = time.perf_counter()
    path = tmp / "case.mcap"
    with compute_threads(1):
        for i in range(cases):
            kind = ("hostile", "mutated", "cut")[int(rng.choice(3, p=[0.6, 0.25, 0.15]))]
            counts[kind] += 1
            label = f"case {i} ({kind})"
            t = time.perf_counter()
            signal.alarm(timeout)
            try:
                if kind == "hostile":
                    drawn = hostile_log(path, rng)
                    label += f" {drawn}"
                else:
                    path.write_bytes(damaged(base, rng, kind))
                run_case(path, model, steps)
                counts["accepted"] += 1
            except MhriError as e:
                errors[type(e).__name__] += 1
            except Hang:
                hangs.append(label)
            except Exception:  # noqa: BLE001 - what the benchmark counts
                escapes.append(f"{label}\n{traceback.format_exc(limit=-3)}")
                (tmp / f"escape-{i}.mcap").write_bytes(path.read_bytes())
            finally:
                signal.alarm(0)
            took = time.perf_counter() - t
            if took > slowest[0]:
                slowest = (took, label)
            if (i + 1) % report_every == 0 and i + 1 < cases:
                print(f"  after {i + 1} cases, {time.perf_counter() - started:.0f} s: "
                      f"{len(escapes)} tracebacks, {len(hangs)} hangs, {peak_mb():.0f} MB peak",
                      flush=True)
    wall = time.perf_counter() - started

    print(f"cases: {cases} ({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))}) "
          f"in {wall:.0f} s ({cases / wall:.1f} cases/s), one process, seed {seed}")
    print(f"  ran to the end: info {steps['info']}, replay {steps['replay']}, "
          f"eval {steps['eval']}")
    print(f"  one-line errors: {', '.join(f'{k} {v}' for k, v in errors.most_common())}")
    print(f"  tracebacks: {len(escapes)}")
    for e in escapes[:5]:
        print("    " + e.replace("\n", "\n    "))
    print(f"  hangs (over {timeout} s): {len(hangs)}" + "".join(f"\n    {h}" for h in hangs[:5]))
    print(f"  slowest case: {slowest[0]:.2f} s ({slowest[1][:120]})")
    print(f"  peak memory (max RSS of the process): {peak_mb():.0f} MB")
    if cuts:
        lost = cut_losses(tmp, cut_seconds, cuts)
        print(f"cut-off log ({cut_seconds:.0f} s, {len(lost)} cuts inside its chunks): log time "
              f"lost: median {np.median(lost):.2f} s, worst {max(lost):.2f} s, "
              f"{sum(x > 1.0 for x in lost)} cuts over 1 s")
    print(f"cases that escaped are kept in {tmp}")


if __name__ == "__main__":
    main()
