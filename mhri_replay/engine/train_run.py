"""What one ``mhri-replay train`` does, as a typed value: ``TrainRun`` (the corpus, the
folds, the model's inputs and recipe) and the two steps the command prints between,
``TrainRun.cross_validate`` (Table I by session) and ``TrainRun.fit_and_save`` (the
final model, written with its metrics, corpus fingerprint and t-SNE reference map)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from mhri_replay.engine.crossval import cross_validate
from mhri_replay.engine.train import TrainConfig, fit, load_corpus, reference_map
from mhri_replay.inputs.dataset import SessionData, corpus_fingerprint
from mhri_replay.inputs.encoders import HFFrozenVideo, TextEncoder
from mhri_replay.inputs.session import FrameConfig
from mhri_replay.logs.reader import find_logs
from mhri_replay.model.checkpoint import save_checkpoint
from mhri_replay.model.losses import LossConfig
from mhri_replay.model.network import ModelConfig


@dataclass
class TrainRun:
    """A training run: the logs of ``corpus`` cross-validated in ``folds`` folds (0: none)
    for each of ``variants``, the logs of ``also`` in every training fold and never held
    out; then the final model on both. ``frames``, ``text`` and ``video`` make the
    inputs, ``model`` is the architecture (from ``--init``'s file when fine-tuning),
    ``train`` and ``loss`` the recipe; ``jobs`` folds train at once."""

    corpus: list[str]
    frames: FrameConfig
    text: TextEncoder
    video: HFFrozenVideo | None
    model: ModelConfig
    train: TrainConfig = field(default_factory=TrainConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    folds: int = 0
    variants: list[str] = field(default_factory=lambda: ["full"])
    also: list[str] = field(default_factory=list)
    jobs: int = 1
    progress: bool = False
    sessions: list[SessionData] = field(default_factory=list, repr=False)  # of ``corpus``
    extra: list[SessionData] = field(default_factory=list, repr=False)  # of ``also``

    def load(self) -> TrainRun:
        """Read the logs' arrays (from the feature cache where they are there)."""
        self.sessions = load_corpus(self.corpus, self.frames, self.progress)
        self.extra = load_corpus(self.also, self.frames, self.progress) if self.also else []
        return self

    def cross_validate(self) -> tuple[pd.DataFrame, dict[str, Any]]:
        """The per-utterance CV predictions and Table I (with its wall seconds)."""
        t0 = time.perf_counter()
        df, table = cross_validate(
            self.sessions,
            self.frames,
            self.text,
            self.video,
            self.train,
            self.loss,
            self.folds,
            self.variants,
            self.progress,
            self.model,
            self.jobs,
            self.extra,
        )
        table["cv_wall_seconds"] = time.perf_counter() - t0
        return df, table

    def fit_and_save(
        self,
        out: str | Path,
        metrics: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Train on every session (``also``'s included) and write the model to ``out``
        with ``metrics`` (the CV table's); returns the final training's figures."""
        sessions = self.sessions + self.extra
        loaded = fit(
            sessions,
            self.frames,
            self.text,
            self.video,
            self.train,
            self.loss,
            self.model,
            name=Path(out).stem,
            desc="final model",
            progress=self.progress,
        )
        train = loaded.metrics["train"]
        loaded.metrics = {**(metrics or {}), "train": train}
        loaded.corpus = {
            "fingerprint": corpus_fingerprint(sessions),
            "sessions": len(sessions),
            "utterances": int(sum(len(s) for s in sessions)),
        }
        loaded.reference = reference_map(loaded, sessions, self.train.seed)
        save_checkpoint(
            out,
            loaded,
            {"train": asdict(self.train), "loss": asdict(self.loss)},
            find_logs([*self.corpus, *self.also]),
        )
        return train


__all__ = ["TrainRun"]
