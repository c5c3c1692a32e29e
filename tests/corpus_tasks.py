"""Corpus tasks for the tests: one whose worker dies on chosen sessions (the way to
show that a dead worker costs its own session only), one that says how its worker
runs. Ray pickles them by value (see the tests)."""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa

from mhri_replay.engine.corpus_eval import EvalTask

DIE_MARK = "die"  # a log whose name holds this kills the worker that reads it


@dataclass(frozen=True)
class DyingEvalTask(EvalTask):
    def rows(self, lm, path: Path):
        if DIE_MARK in path.stem:
            os.kill(os.getpid(), signal.SIGKILL)
        return super().rows(lm, path)


@dataclass(frozen=True)
class WorkerTask:
    """One row a session: the worker's process id, torch's thread count there and the
    largest of its BLAS libraries' (numpy's OpenBLAS, OpenCV's), after ``BUSY_S`` of CPU
    time, which the run's report must count."""

    BUSY_S = 0.05
    schema: pa.Schema = field(
        default=pa.schema(
            [("pid", pa.int64()), ("threads", pa.int64()), ("blas_threads", pa.int64())]
        ),
        compare=False,
    )

    def key(self) -> str:
        return "worker"

    def prepare(self) -> None:
        return None

    def rows(self, _: None, path: Path) -> pa.Table:
        import cv2  # noqa: F401  (its bundled OpenBLAS, as a real task has it)
        import numpy  # noqa: F401
        import torch
        from threadpoolctl import threadpool_info

        end = time.process_time() + self.BUSY_S
        while time.process_time() < end:
            pass
        blas = max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
        return pa.table(
            {"pid": [os.getpid()], "threads": [torch.get_num_threads()], "blas_threads": [blas]},
            schema=self.schema,
        )
