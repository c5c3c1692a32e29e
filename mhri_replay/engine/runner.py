"""Work over a corpus, one session a task, into one Parquet table.

    report = run_corpus(resolve_corpus(["corpus/"]), task, Path("rows.parquet"),
                        RunConfig(workers=2))            # a local process pool
    RunConfig(ray="local")                              # a local Ray cluster (127.0.0.1)
    RunConfig(ray="ray://head:10001")                   # an existing Ray cluster

A task (``SessionTask``) turns one log into rows; it is pickled to the workers, which
``prepare`` it once a process (load a model, say) and call ``rows`` for each session.
The workers are a process pool of this machine (Pebble: a worker that dies fails its
own session only, and is replaced) or Ray tasks over the log paths, each fetching its
log itself, so the data goes from the store to the node that reads it, never through
this process. Rows are written in corpus order whatever order the sessions finish in:
at most ``4 x workers`` sessions are in flight or waiting for an earlier one, so memory
is flat in the corpus size. A damaged log (a ``MhriError`` from the reader), a worker
that dies, or an unexpected error is reported in one line and the session skipped;
the rest is kept, and the skipped sessions are listed in the table's metadata.

A pool worker runs torch (and OpenMP, BLAS) on one thread, as Ray's workers do: the
workers are the parallelism. The report counts the CPU seconds a session in the
workers (around each session, in the worker) and in this process during the run.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import logging
import os
import sys
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import pyarrow as pa
import pyarrow.parquet as pq

from mhri_replay.core.errors import InputError, MhriError
from mhri_replay.core.outputs import atomic_path
from mhri_replay.core.threads import one_thread_for_good
from mhri_replay.logs.corpus import is_uri, local_log

LOG_COLUMN = "log"
SKIPPED_KEY = b"mhri-replay.skipped"
# Rows are buffered up to about this many bytes (Arrow, in memory), then written as one
# row group: about 500 sessions of the eval table (40 rows of about 200 bytes a session),
# and what bounds the memory of a run, whatever the corpus size.
ROW_GROUP_BYTES = 4 << 20
# Sessions in flight or finished but waiting for an earlier one, per worker.
WINDOW_PER_WORKER = 4
MAX_WORKERS = 1024
# A generous estimate of one pool worker's resident memory while it runs a session
# (torch, the model, a decoded session): what --workers is capped by.
WORKER_BYTES = 1 << 30
# Ray decides the node's address from the route to the outside; for a cluster of its
# own on this machine it must use the loopback address only. Read when ray is imported.
RAY_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
RAY_HINT = "install the Ray extra: pip install 'mhri-replay[ray]'"
# The thread counts of the native libraries a task may use (OpenMP: torch; BLAS).


class SessionTask(Protocol):
    """One session's rows. Instances are pickled to the workers (once a pool worker; Ray
    keeps one copy in its object store): what they hold must reach every node, so a
    model travels as its file's bytes, not as a path on this machine."""

    schema: pa.Schema  # of ``rows``' tables; the runner adds the ``log`` column in front

    def key(self) -> Hashable:
        """What ``prepare``'s result depends on (a worker keeps one prepared task)."""

    def prepare(self) -> Any:
        """Once a worker process: load what every session needs."""

    def rows(self, prepared: Any, path: Path) -> pa.Table:
        """The rows of the log at ``path`` (a local file); a ``MhriError`` skips it."""


@dataclass(frozen=True)
class RunConfig:
    """Where the sessions run. ``workers``: processes of a local pool (None: one a CPU of
    this machine; 0: in this process, no pool); ``ray``: None for the local pool,
    "local" for a Ray cluster of ``workers`` CPUs started here on 127.0.0.1, else the
    address of a running cluster (``ray://host:10001``, ``host:6379`` or ``auto``)."""

    workers: int | None = None
    ray: str | None = None
    progress: bool = True

    def __post_init__(self):
        if self.workers is not None and not 0 <= self.workers <= MAX_WORKERS:
            raise InputError(
                f"{self.workers} workers (0 to {MAX_WORKERS})",
                "--workers",
                "give the number of processes, or leave it out for one a CPU",
            )
        if self.ray not in (None, "local") and os.path.exists(self.ray):
            raise InputError(
                f"'{self.ray}' is a path, not a Ray address",
                "--ray",
                "put --ray after the corpus, or write --ray=ADDRESS",
            )
        if self.ray is not None and self.workers == 0:
            raise InputError(
                "--workers 0 runs in this process, not on Ray",
                "--workers",
                "leave --workers out or give the CPUs of the local cluster",
            )

    @property
    def n_workers(self) -> int:
        return (os.cpu_count() or 1) if self.workers is None else self.workers


@dataclass
class RunReport:
    """What a run did. ``skipped``: (log, one-line reason) in corpus order."""

    sessions: int
    rows: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0  # the whole run, the start of the workers included
    startup_s: float = 0.0  # starting the workers (a pool, or a Ray cluster or connection)
    where: str = ""  # the workers, in words
    # CPU seconds (user + system, all threads): the workers' sessions (and on Ray the
    # task's ``prepare``, done with a worker's first session), and this process during
    # the run (receiving the rows, writing the table, the pool's or Ray's threads).
    worker_cpu_s: float = 0.0
    driver_cpu_s: float = 0.0

    @property
    def done(self) -> int:
        return self.sessions - len(self.skipped)

    def line(self, rows_are: str = "rows") -> str:
        """The run in one line; ``rows_are``: what a row of the task's table is."""
        rate = self.sessions / self.seconds if self.seconds > 0 else float("nan")
        n = max(1, self.sessions)
        return (
            f"{self.done} of {self.sessions} sessions, {self.rows} {rows_are} in "
            f"{self.seconds:.1f} s ({rate:.2f} sessions/s; {self.startup_s:.1f} s to "
            f"start the workers) on {self.where}; CPU s a session: "
            f"{self.worker_cpu_s / n:.4f} in the workers, {self.driver_cpu_s / n:.4f} here"
            + (f"; {len(self.skipped)} skipped" if self.skipped else "")
        )


# -- in a worker ------------------------------------------------------------------------
# A session's outcome: its rows with the ``log`` column, or why it was skipped; and the
# CPU seconds the worker spent on it.
Outcome = tuple[pa.Table | str, float]
_PREPARED: dict[Hashable, Any] = {}  # this process's prepared task, at most one
_TASK: list[SessionTask] = []  # a pool worker's task, given once when it starts


def _install(task: SessionTask) -> None:
    one_thread_for_good()
    _TASK[:] = [task]


def _run_installed(entry: str) -> Outcome:
    return run_session(_TASK[0], entry)


def _prepare_installed() -> None:
    _prepared(_TASK[0])


def _prepared(task: SessionTask) -> Any:
    key = task.key()
    if key not in _PREPARED:
        _PREPARED.clear()
        _PREPARED[key] = task.prepare()
    return _PREPARED[key]


def run_session(task: SessionTask, entry: str) -> Outcome:
    """One session in a worker: its rows with the ``log`` column, or why it was skipped,
    and the CPU seconds it took (the task's ``prepare`` included, if it was not done)."""
    cpu0 = time.process_time()
    prepared = _prepared(task)
    try:
        with local_log(entry) as path:
            table = task.rows(prepared, path)
    except MhriError as e:
        return str(e), time.process_time() - cpu0
    table = table.add_column(0, LOG_COLUMN, pa.array([entry] * table.num_rows, pa.string()))
    return table, time.process_time() - cpu0


# -- backends: submit(entry) -> a handle; wait(handles) -> the finished ones -------------
def _unexpected(e: BaseException) -> str:
    return (
        f"unexpected {type(e).__name__}: {' '.join(str(e).split())} — this is a bug; "
        f"please report it with the log"
    )


class _InProcess:
    here = True  # the sessions run in this process, on its CPU time

    def __init__(self, task: SessionTask):
        self.task, self.where = task, "this process"

    def submit(self, entry: str) -> cf.Future:
        fut: cf.Future = cf.Future()
        fut.set_result(run_session(self.task, entry))
        return fut

    def wait(self, handles) -> list:
        return list(handles)

    def result(self, handle) -> Outcome:
        return handle.result()

    def close(self, ok: bool) -> None:
        pass


class _Pool(_InProcess):
    """Pebble's process pool: a worker that dies fails its own session only."""

    here = False

    def __init__(self, task: SessionTask, workers: int):
        import multiprocessing as mp

        from pebble import ProcessPool

        super().__init__(task)
        # forkserver, not fork: the parent may hold torch's threads or an open viewer;
        # the task's module is imported once in the server, not in every worker.
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__, type(task).__module__])
        # The task goes to each worker once (it may hold a model), then only the paths.
        self.pool = ProcessPool(
            max_workers=workers, initializer=_install, initargs=(task,), context=ctx
        )
        self.where = f"a pool of {workers} local process{'es' if workers > 1 else ''}"
        # Start the workers and prepare the task in each now, so that what the run
        # reports as start-up is that, and sessions/s the sessions alone. A failing
        # ``prepare`` is left for the sessions to report.
        for fut in [self.pool.schedule(_prepare_installed) for _ in range(workers)]:
            fut.exception()

    def submit(self, entry: str) -> cf.Future:
        return self.pool.schedule(_run_installed, (entry,))

    def wait(self, handles) -> list:
        return list(cf.wait(handles, return_when=cf.FIRST_COMPLETED).done)

    def result(self, handle) -> Outcome:
        from pebble import ProcessExpired

        try:
            return handle.result()
        except ProcessExpired as e:
            return f"the worker died ({died(e.exitcode)})", 0.0
        except Exception as e:  # a bug in a task must not lose the other sessions
            return _unexpected(e), 0.0

    def close(self, ok: bool) -> None:
        if ok:
            self.pool.close()
        else:
            self.pool.stop()
        self.pool.join()


def died(exitcode: int | None) -> str:
    import signal

    if exitcode is not None and exitcode < 0:
        return f"killed by {signal.Signals(-exitcode).name}"
    return f"exit code {exitcode}"


def import_ray(local: bool):
    if local:
        os.environ.setdefault(RAY_LOOPBACK_ENV, "0")
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs Ray, which is not installed", "--ray", RAY_HINT) from None
    return ray


class _Ray:
    """Ray tasks over the log paths; each fetches and reads its own log."""

    here = False

    def __init__(self, task: SessionTask, address: str, workers: int | None):
        local = address == "local"
        ray = self.ray = import_ray(local)
        self.owned = not ray.is_initialized()
        if self.owned:
            try:
                if local:
                    ray.init(
                        num_cpus=workers,
                        include_dashboard=False,
                        logging_level=logging.WARNING,
                        log_to_driver=False,
                    )
                else:
                    ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
            except (ConnectionError, ValueError, RuntimeError) as e:
                raise InputError(
                    f"cannot reach the Ray cluster ({e})",
                    f"--ray {address}",
                    "give the address of a running cluster (ray status shows "
                    "it), or --ray alone for a local one",
                ) from None
        self.cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        # No retries: a session that kills its worker would kill three more.
        self.remote = ray.remote(num_cpus=1, max_retries=0)(run_session)
        self.task_ref = ray.put(task)
        self.where = f"Ray at {ray.get_runtime_context().gcs_address} ({self.cpus} CPUs)"

    def submit(self, entry: str):
        return self.remote.remote(self.task_ref, entry)

    def wait(self, handles) -> list:
        ready, rest = self.ray.wait(list(handles), num_returns=1)
        if rest:  # and whatever else is done by now, without waiting
            more, _ = self.ray.wait(rest, num_returns=len(rest), timeout=0)
            ready += more
        return ready

    def result(self, handle) -> Outcome:
        exc = self.ray.exceptions
        try:
            return self.ray.get(handle)
        except (exc.WorkerCrashedError, exc.NodeDiedError, exc.ObjectLostError) as e:
            return f"the worker died ({type(e).__name__})", 0.0
        except exc.RayTaskError as e:
            return _unexpected(e.cause if e.cause is not None else e), 0.0

    def close(self, ok: bool) -> None:
        if self.owned:
            self.ray.shutdown()


def available_bytes() -> int | None:
    """Memory this machine can still give (MemAvailable of /proc/meminfo); None elsewhere."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def capped_workers(asked: int, echo=None, option: str = "--workers") -> int:
    """``asked`` processes, at most one a CPU and as many as the free memory holds at
    ``WORKER_BYTES`` each (at least one); a cap is said in one line on stderr."""
    cpus = os.cpu_count() or 1
    free = available_bytes()
    by_memory = max(1, free // WORKER_BYTES) if free is not None else asked
    n = max(1, min(asked, cpus, by_memory))
    if n < asked:
        memory = (
            f", {free / 2**30:.1f} GiB free at about {WORKER_BYTES / 2**30:.1f} GiB a worker"
            if free is not None
            else ""
        )
        (echo or (lambda line: print(line, file=sys.stderr)))(
            f"{option} {asked} capped to {n} ({cpus} CPUs{memory})"
        )
    return n


def _backend(task: SessionTask, cfg: RunConfig):
    if cfg.ray is not None:
        local = cfg.ray == "local" and cfg.workers is not None
        return _Ray(task, cfg.ray, capped_workers(cfg.workers) if local else cfg.workers)
    if cfg.n_workers == 0:
        return _InProcess(task)
    return _Pool(task, capped_workers(cfg.n_workers))


# -- the driver ----------------------------------------------------------------------------
def run_corpus(
    entries: Sequence[str],
    task: SessionTask,
    out: str | Path,
    cfg: RunConfig = RunConfig(),
    on_skip: Callable[[str, str], None] | None = None,
) -> RunReport:
    """Run ``task`` on every log of ``entries`` and write the rows, in corpus order, to
    the Parquet file ``out`` (atomically). ``on_skip(entry, reason)`` is called for each
    skipped session (default: one line on stderr above the progress bar)."""
    from tqdm import tqdm

    schema = task.schema.insert(0, pa.field(LOG_COLUMN, pa.string()))
    report = RunReport(len(entries))
    t0, cpu0 = time.perf_counter(), time.process_time()
    backend = _backend(task, cfg)
    report.where, report.startup_s = backend.where, time.perf_counter() - t0
    # disable=None: no bar when stderr is not a terminal (a log file, CI)
    bar = tqdm(
        total=len(entries),
        unit=" sessions",
        desc="sessions",
        disable=None if cfg.progress else True,
        file=sys.stderr,
        smoothing=0.1,
    )
    say = on_skip or (lambda entry, why: bar.write(f"skipped {entry}: {why}", file=sys.stderr))
    window = WINDOW_PER_WORKER * max(1, getattr(backend, "cpus", cfg.n_workers))
    ok = False
    try:
        with (
            atomic_path(out, inputs=[e for e in entries if not is_uri(e)]) as tmp,
            pq.ParquetWriter(tmp, schema) as writer,
        ):
            pending: dict[Any, int] = {}
            finished: dict[int, Outcome] = {}
            buffered: list[pa.Table] = []
            n_buffered = next_submit = next_write = 0
            while next_write < len(entries):
                while next_submit < min(len(entries), next_write + window):
                    pending[backend.submit(entries[next_submit])] = next_submit
                    next_submit += 1
                for handle in backend.wait(pending):
                    finished[pending.pop(handle)] = backend.result(handle)
                while next_write in finished:
                    result, cpu_s = finished.pop(next_write)
                    report.worker_cpu_s += cpu_s
                    if isinstance(result, str):
                        report.skipped.append((entries[next_write], result))
                        say(entries[next_write], result)
                    else:
                        buffered.append(result.cast(schema))
                        n_buffered += result.nbytes
                        report.rows += result.num_rows
                    if n_buffered >= ROW_GROUP_BYTES:
                        writer.write_table(pa.concat_tables(buffered))
                        buffered, n_buffered = [], 0
                    next_write += 1
                    bar.update()
            if buffered:
                writer.write_table(pa.concat_tables(buffered))
            writer.add_key_value_metadata({SKIPPED_KEY: json.dumps(report.skipped)})
        ok = True
    finally:
        backend.close(ok)
        bar.close()
    report.seconds = time.perf_counter() - t0
    report.driver_cpu_s = time.process_time() - cpu0 - (report.worker_cpu_s if backend.here else 0)
    return report


def skipped_of(path: str | Path) -> list[tuple[str, str]]:
    """The (log, reason) pairs a run skipped, from its table's metadata."""
    meta = pq.read_metadata(path).metadata or {}
    return [tuple(x) for x in json.loads(meta.get(SKIPPED_KEY, b"[]"))]


__all__ = ["RunConfig", "RunReport", "SessionTask", "run_corpus", "skipped_of"]
