"""The input contract drives the code: a toy input added to the schema alone goes
through the cache, the padding, the network and its folded step, and streaming."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
from factory import write_session

from mhri_replay.core.errors import ModelError
from mhri_replay.core.vocabulary import response_classes
from mhri_replay.engine.train import TrainConfig, collate, fit, run_model, training_item
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.dataset import load_session, session_key
from mhri_replay.inputs.encoders import text_encoder
from mhri_replay.inputs.session import CAMERAS, N_CUES, FrameConfig
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.losses import LossConfig
from mhri_replay.model.network import ModelConfig, WhomToRespond
from mhri_replay.model.predict import (
    StreamingPredictor,
    masks,
    model_reads,
    predict_log,
    predict_session,
    session_inputs,
)
from mhri_replay.model.priors import fit_priors
from mhri_replay.model.streaming import StreamingStep


def toy_row(u) -> np.ndarray:
    """The toy input of one utterance: its length in seconds and its words, scaled."""
    utt = u.window.utterance
    return np.array([(utt.end_ns - utt.start_ns) / 5e9, len(utt.text.split()) / 10], np.float32)


TOY = C.Input(
    "toy",
    "float32",
    (2,),
    "an utterance's length and words",
    flag="toy_cues",
    cue=True,
    extract=toy_row,
)


@dataclass
class ToyConfig(ModelConfig):
    """A ModelConfig with the toy input's flag (a new input's one field in config.py)."""

    toy_cues: bool = True


def test_model_inputs_names_the_schema():
    """The typed mapping the network and its step take has the schema's names, no other."""
    assert set(C.ModelInputs.__annotations__) == set(C.INPUTS)
    assert set(C.per_session()) == {C.VIDEO_ABSENT, C.SLOT_MASK, C.CLASS_MASK}


def test_check_refuses_a_wrong_dtype_shape_or_value():
    cues = C.INPUTS[C.CUES]
    ok = np.zeros((3, N_CUES), np.float32)
    assert cues.check(ok, lead=1) is ok
    for bad, what in (
        (ok.astype(np.float64), "float64"),
        (ok[:, :2], r"\(2,\)"),
        (np.full((3, N_CUES), np.nan, np.float32), "not finite"),
    ):
        with pytest.raises(ModelError, match=what):
            cues.check(bad, lead=1)
    video = C.INPUTS[C.VIDEO]  # frames, or a frozen encoder's tokens
    sizes = {"Kv": 2, "H": 6, "W": 8, "Nv": 4, "Dv": 5}
    assert video.problem(np.zeros((2, 2, 6, 8), np.uint8), 0, sizes) is None
    assert video.problem(np.zeros((4, 5), np.float32), 0, sizes) is None
    assert "uint8" in video.problem(np.zeros((2, 2, 6, 9), np.uint8), 0, sizes)


@pytest.fixture
def logs(tmp_path, monkeypatch):
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))
    return [write_session(tmp_path / f"s{i}.mcap", seed=i, n_utts=n) for i, n in enumerate((5, 8))]


def test_a_toy_input_goes_through_the_schema_end_to_end(logs):
    frames = FrameConfig(2, 32, 24, head_crop=0)
    plain_key = session_key(frames)
    with C.added(TOY):
        assert session_key(frames) != plain_key  # a new column: a new cache entry
        # -- the cache: extracted, saved, read back -------------------------------------
        fresh = [load_session(p, frames) for p in logs]
        cached = [load_session(p, frames) for p in logs]
        for data, again, path in zip(fresh, cached, logs, strict=True):
            utts = SessionLog(path).utterances
            want = np.array(
                [[(u.end_ns - u.start_ns) / 5e9, len(u.text.split()) / 10] for u in utts],
                np.float32,
            )
            np.testing.assert_array_equal(data.arrays["toy"], want)
            np.testing.assert_array_equal(again.toy, want)  # from the cache entry
        # -- padding: two sessions of 5 and 8 utterances --------------------------------
        text, classes = text_encoder("hashed:16"), response_classes(2)
        priors = fit_priors(fresh, classes)
        items = [training_item(s, text, None, classes, priors) for s in fresh]
        batch = collate(items)
        assert batch["toy"].shape == (2, 8, 2) and not batch["toy"][0, 5:].any()
        # -- forward reads it: the toy input joins the cue vector -----------------------
        torch.manual_seed(0)
        cfg = ToyConfig(
            n_responses=len(classes),
            d_model=16,
            n_head=2,
            n_layer=1,
            text_dim=text.dim,
            frames=frames,
        )
        assert cfg.n_cues == ModelConfig().n_cues + 2 and "toy" in C.reads(cfg)
        model = WhomToRespond(cfg).eval()
        torch.nn.init.normal_(model.fusion.cue_proj.weight, std=1.0)  # a large share: seen
        with torch.inference_mode():
            full = run_model(model, batch)
            moved = run_model(model, {**batch, "toy": batch["toy"] + 1.0})
        assert not torch.allclose(full["response_logits"], moved["response_logits"])
        # -- the folded step equals forward, utterance by utterance ---------------------
        for b, data in enumerate(fresh):
            step = StreamingStep(
                model, batch[C.SLOT_MASK][b], batch[C.CLASS_MASK][b], bool(batch[C.VIDEO_ABSENT][b])
            )
            for t in range(len(data)):
                x = {
                    k: (v[b] if k in C.per_session() else v[b, t]).numpy()
                    for k, v in batch.items()
                    if k in C.INPUTS
                }
                out = step(x)
                for k in ("speaker_logits", "response_logits", "scene_feature"):
                    np.testing.assert_allclose(out[k], full[k][b, t].numpy(), atol=1e-5, rtol=1e-5)
        # -- streaming: a trained model with it extracts the cache's row of it ----------
        loaded = fit(
            fresh,
            frames,
            text,
            None,
            TrainConfig(epochs=1, validation=0, threads=1),
            LossConfig(),
            ToyConfig(d_model=16, n_head=2, n_layer=1),
            progress=False,
        )
        assert "toy" in model_reads(loaded.config)
        for data, path in zip(fresh, logs, strict=True):
            log = SessionLog(path)
            rows = session_inputs(data, loaded.text, None)
            sp = StreamingPredictor(loaded, log.info, log.where)
            for t, w in enumerate(log.windows(CAMERAS)):
                assert torch.equal(torch.from_numpy(sp.inputs(w)["toy"]), rows["toy"][t])
            streamed, from_cache = (
                list(predict_log(loaded, log)),
                predict_session(loaded, data, log.info),
            )
            assert [p.response_probs for p in streamed] == [p.response_probs for p in from_cache]
    assert "toy" not in C.INPUTS and session_key(frames) == plain_key  # as it was


def test_collate_pads_with_each_inputs_fill(logs):
    """Padding past a session's end: the speaker unknown (-1), the targets IGNORE."""
    frames = FrameConfig(2, 32, 24, head_crop=0)
    data = [load_session(p, frames) for p in logs]
    text, classes = text_encoder("hashed:16"), response_classes(2)
    items = [training_item(s, text, None, classes, fit_priors(data, classes)) for s in data]
    batch = collate(items)
    assert C.fill(C.KNOWN_SPEAKER) == -1 and (batch[C.KNOWN_SPEAKER][0, 5:] == -1).all()
    assert (batch[C.SPEAKER][0, 5:] == C.IGNORE).all()
    assert (batch[C.RESPONSE][0, 5:] == C.IGNORE).all()
    assert batch[C.VIDEO_ABSENT].shape == (2,) and batch[C.SLOT_MASK].shape[0] == 2
    slot_mask, _ = masks(2, classes)
    assert torch.equal(batch[C.SLOT_MASK][0], slot_mask)
