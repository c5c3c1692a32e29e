"""The test suite's count and time, as the README gives them.

    python bench/bench_tests.py               # python -m pytest -q under nice -n 19
    python bench/bench_tests.py -- -m "not slow"

Runs the tests from the repository root and prints pytest's closing line (how many
passed, failed, were skipped) with the wall time, the date and the load average
before and after (the machine is usually shared: the time means little without it).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> int:
    extra = sys.argv[1:]
    if extra[:1] == ["--"]:
        extra = extra[1:]
    start, load = datetime.now(timezone.utc), _load()
    t = time.perf_counter()
    proc = subprocess.run(
        ["nice", "-n", "19", sys.executable, "-m", "pytest", "-q", *extra],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    print(lines[-1] if lines else proc.stderr.strip()[-500:])
    print(
        f"wall {wall / 60:.0f} min {wall % 60:.0f} s; {start.isoformat(timespec='seconds')}; "
        f"load average before {load}, after {_load()} ({os.cpu_count()} CPUs)"
    )
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
