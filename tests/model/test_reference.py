"""The reference of bench/bench_reference.py: vectors pooled from the network's own inputs
(bench/pooled.py) on the rows eval scores, its turn context the network's, its
speaker-relative classes mapped back to the sets they name."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mhri_replay.engine.evaluate import session_rows
from mhri_replay.engine.methods import resolve_methods
from mhri_replay.engine.results import scored_rows
from mhri_replay.engine.train import load_corpus
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.dataset import model_inputs
from mhri_replay.inputs.encoders import text_encoder
from mhri_replay.logs.reader import SessionLog, find_logs
from mhri_replay.model.network import turn_context

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "mhri_replay" / "sample_logs"


def bench_module(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def pooled():
    return bench_module("pooled")


@pytest.fixture(scope="module")
def sessions():
    from mhri_replay.inputs.session import FrameConfig

    return load_corpus([SAMPLES], FrameConfig(4, 96, 72, 24, False), progress=False)


def test_turn_context_is_the_networks(pooled, sessions):
    for s in sessions:
        x = model_inputs(s, text_encoder("hashed:512"))
        want = turn_context(
            torch.from_numpy(x[C.IS_ROBOT])[None], torch.from_numpy(x[C.CUES])[None]
        )[0].numpy()
        np.testing.assert_allclose(pooled.turn_context(x[C.IS_ROBOT], x[C.CUES]), want)


def test_relative_classes_name_the_sets_they_came_from(pooled):
    for n_h in range(1, 5):
        for sp in range(1, n_h + 1):
            for mask in range(0, 1 << (n_h + 1), 2):  # sets of humans (bit 0: the robot)
                rel = pooled.rel_class(mask, sp, n_h)
                if rel >= 0:
                    assert pooled.allowed(np.array([n_h]))[0, rel]
                    assert pooled.abs_mask(rel, sp, n_h) == mask
                else:  # only 3-4 humans have sets the pooling cannot name
                    assert n_h >= 3


def test_rows_are_the_rows_eval_scores(pooled, sessions):
    rows = pooled.pool(sessions, text_encoder("hashed:512"))
    method = resolve_methods([None])[0]
    scored = [scored_rows(session_rows(method, SessionLog(p))) for p in find_logs([SAMPLES])]
    keys = {
        (r.session, r.utterance_id)
        for df in scored
        for r in df[df["method"] == method.name].itertuples()
    }
    assert set(zip(rows.session, rows.utterance, strict=True)) == keys
    assert rows.matrix().shape[0] == len(rows) and np.isfinite(rows.matrix()).all()
    # the truth, pooled and mapped back, is the annotated set
    truth = pooled.decide(rows, np.eye(4)[np.maximum(rows.y, 0)], np.arange(4))
    named = rows.y >= 0
    assert (truth[named] == rows.mask[named]).all()
    # a learner fits and decides sets of the session's humans
    learner = pooled.Learner("lr").fit(rows, log=lambda *_: None)
    pred = learner.predict(rows)
    assert all(m < (1 << (n + 1)) and m % 2 == 0 for m, n in zip(pred, rows.n_humans, strict=True))
    assert (pred == rows.mask).mean() > 0.5
