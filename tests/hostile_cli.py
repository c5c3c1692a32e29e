"""Run command lines in this one process, as ``mhri-replay ARGS`` would, and write one
result a case: the exit code, stderr, stdout, seconds, and any exception that escaped
the command line's own handling (a traceback). A case may give ``env``, ``cwd`` and
``pythonpath`` (folders put first on ``sys.path`` for it: a ``python:`` method's module).
Used by tests/apps/test_hostile.py, which starts this under a memory limit (RLIMIT_AS)
so that a case allocating gigabytes fails.

    python tests/hostile_cli.py cases.json results.json
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import time
import traceback


class Hang(BaseException):
    """A case past its time limit (not an Exception: nothing in the command catches it)."""


def _alarm(signum, frame):
    raise Hang()


def run(case: dict) -> dict:
    from mhri_replay.cli import main

    env = case.get("env", {})
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    cwd = os.getcwd()
    path = list(sys.path)
    sys.path[:0] = case.get("pythonpath", [])  # python: methods' modules
    if case.get("cwd"):
        os.chdir(case["cwd"])
    err, out = io.StringIO(), io.StringIO()
    rc, escaped = None, None
    t0 = time.monotonic()
    signal.alarm(int(case.get("timeout", 60)))
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = main(case["argv"])
    except Hang:
        escaped = "hang"
    except BaseException:  # what the suite looks for
        escaped = traceback.format_exc(limit=-4)
    finally:
        signal.alarm(0)
        os.chdir(cwd)
        sys.path[:] = path
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return {
        "name": case["name"],
        "rc": rc,
        "stderr": err.getvalue(),
        "stdout": out.getvalue(),
        "seconds": time.monotonic() - t0,
        "escaped": escaped,
    }


if __name__ == "__main__":
    signal.signal(signal.SIGALRM, _alarm)
    os.environ.setdefault("TQDM_DISABLE", "1")
    with open(sys.argv[1], encoding="utf-8") as f:
        cases = json.load(f)
    results = []
    for c in cases:
        results.append(run(c))
        with open(sys.argv[2], "w", encoding="utf-8") as f:  # what ran, if a case kills us
            json.dump(results, f)
