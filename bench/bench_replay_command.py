"""The replay command as a user runs it: CPU and wall time, and the recording's size.

    python bench/bench_replay_command.py                    # the 3-minute sample, 3 runs each
    python bench/bench_replay_command.py LOG.mcap --repeat 5

``python -m mhri_replay LOG --save X.rrd --cameras C`` in a fresh process, for C =
jpeg and video, the runs taken in turn (jpeg, video, jpeg, ...) so that the machine's
load falls on both alike; beside them in the same run, ``python -c pass`` (a process's
start) and a bare iteration of every message of the log with the mcap library. Each
run's CPU time is its process tree's user + sys (the ``/usr/bin/time`` figure). The
recording's size is given against the log's, and whether identical runs gave
recordings of identical sizes. The date and the load average are printed before and
after.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "mhri_replay" / "sample_logs" / "task_01.mcap"
BARE = (
    "from mcap.reader import make_reader; import sys; "
    "f = open(sys.argv[1], 'rb'); print(sum(1 for _ in make_reader(f).iter_messages()))"
)


def _run(argv: list[str]) -> tuple[float, float]:
    """(wall, CPU) seconds of a child process tree."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(argv, check=True, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _stamp(what: str) -> None:
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"{what}: {datetime.now(timezone.utc).isoformat(timespec='seconds')}, "
        f"load average {load} ({os.cpu_count()} CPUs)",
        flush=True,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, default=SAMPLE)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--model", default=None)
    args = ap.parse_args()
    log = args.log.resolve()
    _stamp("start")
    runs: dict[str, list[tuple[float, float, int]]] = {
        "pass": [],
        "bare": [],
        "jpeg": [],
        "video": [],
    }
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        for k in range(args.repeat):
            runs["pass"].append((*_run([sys.executable, "-c", "pass"]), 0))
            runs["bare"].append((*_run([sys.executable, "-c", BARE, str(log)]), 0))
            for cameras in ("jpeg", "video"):
                out = Path(tmp) / f"{cameras}{k}.rrd"
                argv = [
                    sys.executable,
                    "-m",
                    "mhri_replay",
                    str(log),
                    "--save",
                    str(out),
                    "--cameras",
                    cameras,
                    *(["--model", args.model] if args.model else []),
                ]
                wall, cpu = _run(argv)
                runs[cameras].append((wall, cpu, out.stat().st_size))
    size = log.stat().st_size
    print(f"log: {log.name}, {size / 1e6:.2f} MB; {args.repeat} runs each, in turn")
    for name, rows in runs.items():
        walls, cpus = [r[0] for r in rows], [r[1] for r in rows]
        line = (
            f"{name:>5}: wall median {statistics.median(walls):.2f} s "
            f"(best {min(walls):.2f}), CPU median {statistics.median(cpus):.2f} s "
            f"({min(cpus):.2f}-{max(cpus):.2f})"
        )
        if name in ("jpeg", "video"):
            sizes = sorted({r[2] for r in rows})
            line += (
                f"; .rrd {sizes[0] / 1e6:.3f}-{sizes[-1] / 1e6:.3f} MB = "
                f"{sizes[0] / size:.2f}-{sizes[-1] / size:.2f}x the log; "
                f"identical runs, {len(sizes)} size(s), spread {sizes[-1] - sizes[0]} B"
            )
        print(line)
    _stamp("end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
