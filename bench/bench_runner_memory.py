"""The corpus runner's own memory against the corpus size, without the model's work.

\b
    python bench/bench_runner_memory.py                    # 500 and 5,000 sessions, pool of 2
    python bench/bench_runner_memory.py --sessions 500 --sessions 20000 --workers 0

Each session is a task that makes 40 rows of the eval table's schema with distinct
strings (what ``eval`` makes of a session, without reading a log), so thousands of
sessions take seconds and what is measured is the runner: the window of sessions in
flight, the rows sent back, the row-group buffer, the Parquet writer. Each size runs
in a fresh process; its peak RSS is printed, and its ratio to the smallest size's.
"""

from __future__ import annotations

import multiprocessing as mp
import random
import resource
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import click
import pyarrow as pa

from mhri_replay.engine.corpus_eval import SCHEMA

ROWS = 40  # a session of the simulated corpus: 13 scored utterances x 3 methods


@dataclass(frozen=True)
class RowsTask:
    """40 rows a session, of the eval table's schema, with distinct strings."""

    schema: pa.Schema = field(default=SCHEMA)

    def key(self) -> str:
        return "rows"

    def prepare(self) -> None:
        return None

    def rows(self, _: None, path: Path) -> pa.Table:
        cols = {}
        for f in SCHEMA:
            if pa.types.is_string(f.type):
                cols[f.name] = pa.array(
                    [f"{path.stem}-{f.name}-{i}-{random.random()}" for i in range(ROWS)]
                )
            elif pa.types.is_boolean(f.type):
                cols[f.name] = pa.array([i % 2 == 0 for i in range(ROWS)])
            elif pa.types.is_integer(f.type):
                cols[f.name] = pa.array(range(ROWS), pa.int64())
            else:
                cols[f.name] = pa.array([random.random() for _ in range(ROWS)])
        return pa.table(cols, schema=SCHEMA)


def _run(n: int, workers: int, q) -> None:
    from mhri_replay.engine.runner import RunConfig, run_corpus

    with tempfile.TemporaryDirectory() as tmp:
        entries = [str(Path(tmp) / f"s{i:06d}.mcap") for i in range(n)]  # never read
        report = run_corpus(
            entries,
            RowsTask(),
            Path(tmp) / "rows.parquet",
            RunConfig(workers=workers, progress=False),
        )
    q.put(
        (report.rows, report.seconds, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    )  # Linux: KiB


@click.command()
@click.option(
    "--sessions",
    type=click.IntRange(1, 1_000_000),
    multiple=True,
    default=(500, 5000),
    show_default=True,
)
@click.option("--workers", type=click.IntRange(0, 64), default=2, show_default=True)
def main(sessions: tuple[int, ...], workers: int) -> None:
    ctx = mp.get_context("spawn")
    results = []
    for n in sorted(sessions):
        q = ctx.Queue()
        p = ctx.Process(target=_run, args=(n, workers, q))
        p.start()
        results.append((n, *q.get()))
        p.join()
    base = results[0][3]
    print(
        f"corpus runner, {ROWS} rows a session, "
        f"{'in one process' if workers == 0 else f'a pool of {workers}'}"
    )
    print(f"{'sessions':>9s}{'rows':>10s}{'s':>8s}{'peak RSS MB':>13s}{'ratio':>7s}")
    for n, rows, seconds, peak in results:
        print(f"{n:9d}{rows:10d}{seconds:8.1f}{peak:13.1f}{peak / base:7.3f}")


if __name__ == "__main__":
    main()
