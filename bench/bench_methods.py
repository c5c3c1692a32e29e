"""Replay start-up and decision latency of the default model through the method protocol.

    python bench/bench_methods.py [LOG.mcap] [--before OTHER_TREE] [--repeat 5]

In the same run, each figure measured in fresh processes (best of --repeat):

- ``python -c pass`` and a bare iteration of the log's messages with the mcap library
  (the baselines);
- start-up: from the process's start to the first decision of the default model on the
  log, as the replay command gets there (its module imported, ``--model default``
  resolved, the first decision streamed);
- the whole replay to .rrd of the default model (imports, loading, decisions, scoring,
  t-SNE, the recording) and the process's peak RSS;
- the decision latency (median and p99 a decision over the log), through the method
  (``NetworkMethod.predictions``) and straight from ``model.predict.predict_log``, the
  two alternating utterance streams in one process.

With ``--before`` the start-up and the direct latency are measured again on another
checkout of the project (say, the commit before the methods), so the two trees are
compared on the same machine in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

STARTUP = r"""
import time, sys, json
t0 = time.perf_counter()
log = sys.argv[1]
try:
    import mhri_replay.apps.replay  # noqa: F401  the command's module
    from mhri_replay.engine.methods import resolve_methods
    method = resolve_methods(["default"])[0]
    from mhri_replay.logs.reader import SessionLog
    first = next(iter(method.predictions(SessionLog(log))))
except ImportError:  # a tree before the method protocol
    import mhri_replay.apps.replay  # noqa: F401
    from mhri_replay.model.checkpoint import load_checkpoint
    from mhri_replay.model.predict import predict_log
    from mhri_replay.logs.reader import SessionLog
    first = next(iter(predict_log(load_checkpoint(None), SessionLog(log))))
import mhri_replay
print(json.dumps({"startup_s": time.perf_counter() - t0, "start": START,
                  "package": mhri_replay.__file__}))
"""

REPLAY = r"""
import json, resource, sys, tempfile, time
from pathlib import Path
t0 = time.perf_counter()
try:
    from mhri_replay.apps.replay import replay
except ImportError:  # a tree before the replay's work moved to engine/
    from mhri_replay.viz.replayer import replay
with tempfile.TemporaryDirectory() as tmp:
    replay([sys.argv[1]], None, Path(tmp) / "r.rrd")
print(json.dumps({"wall_s": time.perf_counter() - t0,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

LATENCY = r"""
import json, sys, time
import numpy as np
from mhri_replay.core.threads import compute_threads
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import load_checkpoint
from mhri_replay.model.predict import predict_log
log, rounds = sys.argv[1], int(sys.argv[2])
lm = load_checkpoint(None)
try:
    from mhri_replay.engine.methods import NetworkMethod
    method = NetworkMethod(lm)
except ImportError:
    method = None
out = {"direct": [], "method": []}
with compute_threads(1):
    for _ in range(rounds):
        for name in ("direct", "method"):
            if name == "method" and method is None:
                continue
            stream = predict_log(lm, SessionLog(log)) if name == "direct" else \
                method.predictions(SessionLog(log))
            t = time.perf_counter()
            for p in stream:
                now = time.perf_counter()
                out[name].append(now - t)
                t = now
print(json.dumps({k: [float(np.median(v)) * 1e3, float(np.quantile(v, 0.99)) * 1e3]
                  if v else None for k, v in out.items()}))
"""


def run(tree: Path, code: str, *args: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    code = code.replace("START", repr(time.time()))
    # run from the tree's root: `python -c` puts the working folder first on sys.path
    proc = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tree,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def wall(cmd: list[str], env: dict | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "log",
        nargs="?",
        type=lambda p: str(Path(p).resolve()),
        default=str(REPO / "mhri_replay" / "sample_logs" / "task_01.mcap"),
    )
    ap.add_argument("--before", type=Path, default=None, help="another checkout to compare")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3, help="streams of the log a latency run")
    ap.add_argument("--replays", type=int, default=2, help="whole replays a tree (best of)")
    args = ap.parse_args()
    bare = (
        "import sys; from mcap.reader import make_reader; "
        "print(sum(1 for _ in make_reader(open(sys.argv[1], 'rb')).iter_messages()))"
    )
    py = min(wall([sys.executable, "-c", "pass"]) for _ in range(args.repeat))
    it = min(wall([sys.executable, "-c", bare, args.log]) for _ in range(args.repeat))
    trees = {"this tree": REPO, **({"before": args.before} if args.before else {})}
    print(
        f"log: {Path(args.log).name}; best of {args.repeat} fresh processes; load "
        f"{os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print(f"{'python -c pass':44s}{py:9.3f} s")
    print(f"{'bare mcap iteration of the log':44s}{it:9.3f} s")
    startup = {}
    for _ in range(args.repeat):  # the trees alternate
        for name, tree in trees.items():
            got = run(tree, STARTUP, args.log)
            assert got["package"].startswith(str(Path(tree).resolve())), got["package"]
            s = got["startup_s"]
            startup[name] = min(startup.get(name, s), s)
    for name in trees:
        print(
            f"{'start-up to the first decision, ' + name:44s}{startup[name]:9.3f} s"
            f"{startup[name] / py:8.1f}x python -c pass"
        )
    if args.before:
        print(f"start-up ratio, this tree / before: {startup['this tree'] / startup['before']:.3f}")
    rep: dict[str, dict] = {}
    for _ in range(args.replays):  # the trees alternate
        for name, tree in trees.items():
            got = run(tree, REPLAY, args.log)
            if name not in rep or got["wall_s"] < rep[name]["wall_s"]:
                rep[name] = got
    for name in trees:
        print(
            f"{'whole replay to .rrd, ' + name:44s}{rep[name]['wall_s']:9.3f} s"
            f"{rep[name]['peak_mb']:9.1f} MB peak RSS"
        )
    if args.before:
        print(
            f"replay ratio, this tree / before: wall "
            f"{rep['this tree']['wall_s'] / rep['before']['wall_s']:.3f}, peak RSS "
            f"{rep['this tree']['peak_mb'] / rep['before']['peak_mb']:.3f}"
        )
    lat = {name: run(tree, LATENCY, args.log, str(args.rounds)) for name, tree in trees.items()}
    print(f"{'decision latency, ms (reading the window incl.)':44s}{'median':>9s}{'p99':>9s}")
    for name in trees:
        for kind in ("direct", "method"):
            v = lat[name][kind]
            if v is not None:
                label = ("through the method" if kind == "method" else "predict_log") + f", {name}"
                print(f"  {label:42s}{v[0]:9.3f}{v[1]:9.3f}")
    m, d = lat["this tree"]["method"], lat["this tree"]["direct"]
    print(f"median ratio, through the method / predict_log: {m[0] / d[0]:.3f}")
    if args.before:
        print(
            f"median ratio, predict_log this tree / before: {d[0] / lat['before']['direct'][0]:.3f}"
        )


if __name__ == "__main__":
    main()
