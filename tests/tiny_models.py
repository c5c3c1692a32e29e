"""Tiny logs and tiny models trained on them, for the replay and diff tests.

Real training through the ``train`` command on a few seconds of synthetic sessions:
a couple of epochs, so the models are poor but real, and differ by seed.
"""

from __future__ import annotations

from pathlib import Path

from conftest import write_log

from mhri_replay.cli import main

CORPUS_SESSIONS = 3


def tiny_corpus(folder: Path, sessions: int = CORPUS_SESSIONS) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(sessions):
        write_log(folder / f"train_{k}.mcap", seconds=10, seed=100 + k, utterance_s=1.0)
    return folder


def train_tiny(corpus: Path, out: Path, seed: int, epochs: int = 2, lr: float = 1e-4) -> Path:
    rc = main(
        [
            "train",
            str(corpus),
            "--out",
            str(out),
            "--epochs",
            str(epochs),
            "--lr",
            str(lr),
            "--seed",
            str(seed),
            "--threads",
            "1",
            "--no-progress",
            # three sessions: none to spare for early stopping (the recipe's default)
            "--no-wide",
            "--validation",
            "0",
        ]
    )
    assert rc == 0 and out.is_file()
    return out
