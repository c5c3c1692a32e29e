"""A corpus task whose worker dies on chosen sessions: the way to show that a dead
worker costs its own session only. Ray pickles it by value (see the tests)."""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from pathlib import Path

from mhri_replay.corpus_eval import EvalTask

DIE_MARK = "die"  # a log whose name holds this kills the worker that reads it


@dataclass(frozen=True)
class DyingEvalTask(EvalTask):
    def rows(self, lm, path: Path):
        if DIE_MARK in path.stem:
            os.kill(os.getpid(), signal.SIGKILL)
        return super().rows(lm, path)
