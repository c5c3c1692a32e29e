"""``eval`` over a large corpus: 1 and 2 local workers, and a local Ray cluster.

\b
    mhri-replay record synth --sessions 60 --seed 0 --out corpus/
    python bench/bench_corpus.py --logs corpus/ --sessions 1000
    python bench/bench_corpus.py --logs corpus/ --sessions 100 --only pool2

The corpus of ``--sessions`` logs is made from the logs of ``--logs`` by hard links
under distinct names (``s00000.mcap``, ...; one real simulated log appears
``sessions / len(logs)`` times) in a temporary folder under ``--work`` (the system's
temporary folder by default; copies where it is on another filesystem than the logs,
which are never written to): simulating 1,000 new sessions costs about 25
CPU-minutes. The operating system caches the few distinct files, so reading costs
less than from a cold disk or an object store; the model's work is the same.

Each configuration runs the real command, ``mhri-replay eval CORPUS --workers N``
(``--ray`` for the local cluster, which the command starts on 127.0.0.1 with N CPUs and
stops), in a fresh process whose process tree (the workers, the forkserver, Ray's
raylet and workers) is sampled with psutil every 0.2 s. Figures: the command's wall
time; the runner's sessions/s after its workers are up (and the time to start them);
the scaling of 2 workers over 1 and Ray's overhead over the pool of 2, both measured
in the same run; the size of the Parquet table; peak RSS of the command's own process (what must
stay flat in the
corpus size) and of the whole tree (RSS counts pages shared between processes once
a process); CPU seconds a session (user + system): of the whole tree, start-up
included (what a core costs a session whatever the load), and its split as the runner
measures it, the workers' tasks (``workers``) and the command's own process during the
run (``driver``: receiving the rows, writing the table, the pool's or Ray's threads);
the rest of the tree's figure is start-up (imports, the forkserver, Ray's daemons) and
the command's reading back of Table I. The machine's load average is printed before
and after: on a shared machine the scaling shows the cores we got, not only the code.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import click
import psutil

TARGET_SCALING = 1.7
CONFIGS = {  # name -> extra eval options
    "pool1": ["--workers", "1"],
    "pool2": ["--workers", "2"],
    "ray2": ["--workers", "2", "--ray"],
}
REPORT = re.compile(
    r"(\d+) of (\d+) sessions, (\d+) rows in ([\d.]+) s \(([\d.]+) sessions/s; "
    r"([\d.]+) s to start the workers\) on .*; CPU s a session: ([\d.]+) in the "
    r"workers, ([\d.]+) here"
)


def make_corpus(logs: list[Path], n: int, folder: Path) -> Path:
    """``n`` names in ``folder`` for the ``logs``, in turn (hard links; copies across
    filesystems)."""
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        src, dst = logs[i % len(logs)], folder / f"s{i:05d}.mcap"
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy(src, dst)
    return folder


class TreeSampler(threading.Thread):
    """Peak RSS of a process and of its whole tree, sampled until ``stop``."""

    def __init__(self, pid: int, every_s: float = 0.2):
        super().__init__(daemon=True)
        self.proc, self.every_s, self.done = psutil.Process(pid), every_s, threading.Event()
        self.own_mb = self.tree_mb = 0.0
        self.processes = 0
        self.cpu_s: dict[int, float] = {}  # pid -> user + system CPU seconds, last seen

    @property
    def cpu_total_s(self) -> float:
        return sum(self.cpu_s.values())

    def run(self) -> None:
        while not self.done.is_set():
            try:
                own = self.proc.memory_info().rss
                kids = self.proc.children(recursive=True)
            except psutil.NoSuchProcess:
                return
            tree = own
            for p in (self.proc, *kids):
                with contextlib.suppress(psutil.NoSuchProcess):
                    t = p.cpu_times()
                    self.cpu_s[p.pid] = t.user + t.system
                    if p is not self.proc:
                        tree += p.memory_info().rss
            self.own_mb = max(self.own_mb, own / 2**20)
            self.tree_mb = max(self.tree_mb, tree / 2**20)
            self.processes = max(self.processes, 1 + len(kids))
            self.done.wait(self.every_s)

    def stop(self) -> None:
        self.done.set()
        self.join()


def run_eval(corpus: Path, model: str | None, extra: list[str], out: Path) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "mhri_replay",
        "eval",
        str(corpus),
        "--no-progress",
        "--predictions",
        str(out),
        *(["--model", model] if model else []),
        *extra,
    ]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sampler = TreeSampler(proc.pid)
    sampler.start()
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - t
    sampler.stop()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{stderr[-2000:]}")
    m = REPORT.search(stderr) or REPORT.search(stdout)
    if m is None:
        raise SystemExit(f"no run report in the output of {' '.join(cmd)}:\n{stderr[-2000:]}")
    done, sessions, rows, seconds, _, startup, workers_cpu, driver_cpu = m.groups()
    work = float(seconds) - float(startup)
    return {
        "wall": wall,
        "sessions": int(sessions),
        "done": int(done),
        "rows": int(rows),
        "startup": float(startup),
        "work": work,
        "rate": int(sessions) / work,
        "own_mb": sampler.own_mb,
        "tree_mb": sampler.tree_mb,
        "processes": sampler.processes,
        "table_mb": out.stat().st_size / 2**20,
        "cpu_per_session": sampler.cpu_total_s / int(sessions),
        "workers_cpu": float(workers_cpu),
        "driver_cpu": float(driver_cpu),
    }


@click.command()
@click.option(
    "--logs",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    required=True,
    help="Folder of simulated logs to make the corpus from.",
)
@click.option("--sessions", type=click.IntRange(1, 100_000), default=1000, show_default=True)
@click.option(
    "--model",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="Checkpoint (default: the bundled model).",
)
@click.option(
    "--only",
    type=click.Choice(list(CONFIGS)),
    multiple=True,
    help="Run only these configurations (repeatable).",
)
@click.option(
    "--work",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    help="Where to make the corpus's links [default: the system's temporary folder].",
)
def main(
    logs: Path, sessions: int, model: str | None, only: tuple[str, ...], work: Path | None
) -> None:
    sources = sorted(logs.glob("*.mcap"))
    if not sources:
        raise SystemExit(f"{logs}: no .mcap files")
    names = list(only) or list(CONFIGS)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-corpus-", dir=work) as tmp:
        corpus = make_corpus(sources, sessions, Path(tmp) / "corpus")
        results = {
            n: run_eval(corpus, model, CONFIGS[n], Path(tmp) / f"{n}.parquet") for n in names
        }
    load1 = os.getloadavg()
    print(
        f"eval of {sessions} sessions ({min(sessions, len(sources))} distinct simulated logs "
        f"of {logs}, hard-linked), model: {model or 'default'}; {os.cpu_count()} CPUs; "
        "load average "
        f"{load0[0]:.2f} before, {load1[0]:.2f} after (1 min)"
    )
    print(
        f"{'':8s}{'wall s':>9s}{'start s':>9s}{'sessions/s':>12s}{'rows':>9s}"
        f"{'table MB':>10s}{'own MB':>9s}{'tree MB':>9s}{'procs':>7s}"
        f"{'CPU s/session: tree':>21s}{'workers':>9s}{'driver':>8s}"
    )
    for n, r in results.items():
        print(
            f"{n:8s}{r['wall']:9.1f}{r['startup']:9.1f}{r['rate']:12.2f}{r['rows']:9d}"
            f"{r['table_mb']:10.2f}{r['own_mb']:9.0f}{r['tree_mb']:9.0f}{r['processes']:7d}"
            f"{r['cpu_per_session']:21.4f}{r['workers_cpu']:9.4f}{r['driver_cpu']:8.4f}"
        )
    if "pool1" in results and "pool2" in results:
        s = results["pool2"]["rate"] / results["pool1"]["rate"]
        w = results["pool1"]["wall"] / results["pool2"]["wall"]
        print(
            f"scaling, 2 workers over 1: {s:.2f}x sessions/s ({w:.2f}x wall); target "
            f"{TARGET_SCALING}x: {'met' if s >= TARGET_SCALING else 'not met'}"
        )
        one, two = results["pool1"], results["pool2"]
        print(
            f"CPU s a session, pool of 2 against 1: workers {two['workers_cpu']:.4f} / "
            f"{one['workers_cpu']:.4f} ({two['workers_cpu'] / one['workers_cpu']:.2f}x), "
            f"driver {two['driver_cpu']:.4f} / {one['driver_cpu']:.4f}, whole tree "
            f"{two['cpu_per_session']:.4f} / {one['cpu_per_session']:.4f}"
        )
    if "pool2" in results and "ray2" in results:
        p, r = results["pool2"], results["ray2"]
        print(
            f"Ray over the pool of 2: {r['rate'] / p['rate']:.2f}x sessions/s, "
            f"{r['wall'] - p['wall']:+.1f} s wall ({r['startup'] - p['startup']:+.1f} s "
            f"to start), {r['tree_mb'] - p['tree_mb']:+.0f} MB tree"
        )


if __name__ == "__main__":
    main()
