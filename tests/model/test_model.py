"""The model: causal, streaming equals the full sequence, masks, priors, the ignore rule."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from factory import write_corpus

from mhri_replay.core.errors import ConfigError
from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS, response_classes
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.dataset import IGNORE, load_session, response_targets
from mhri_replay.inputs.session import N_CUES, N_PERSON_FEATURES, FrameConfig
from mhri_replay.inputs.vad import N_AUDIO
from mhri_replay.model.network import (
    CUE_ENDS_WITH_QUESTION,
    TURNS_SINCE_CLIP,
    ModelConfig,
    UtteranceContext,
    WhomToRespond,
    turn_context,
)
from mhri_replay.model.predict import masks
from mhri_replay.model.priors import START, context, fit_priors
from mhri_replay.model.streaming import StreamingStep, model_cues

K, H, W, TEXT = 2, 24, 32, 16
# The frames through the CNN, head crops and no wide path (not the shipped defaults), so
# that every input of the network is exercised; ``over`` turns parts off or on.
PIXELS = {"video": "cnn", "people": "crops", "wide": False}


def small_model(**over) -> WhomToRespond:
    torch.manual_seed(0)
    cfg = ModelConfig(
        n_responses=4,
        d_model=32,
        n_head=4,
        n_layer=2,
        text_dim=TEXT,
        frames=FrameConfig(K, W, H, head_crop=0),
        **{**PIXELS, **over},
    )
    return WhomToRespond(cfg).eval()


def inputs(b: int = 2, t: int = 6, seed: int = 0):
    """Batched inputs by name (the frames, text, timing and who spoke: the rest unknown)
    and the masks of two humans."""
    g = torch.Generator().manual_seed(seed)
    x = {
        C.VIDEO: torch.randint(0, 256, (b, t, 2, K, H, W), generator=g, dtype=torch.uint8),
        C.TEXT: torch.randn(b, t, TEXT, generator=g),
        C.TIMING: torch.rand(b, t, 4, generator=g),
        C.IS_ROBOT: torch.rand(b, t, generator=g) < 0.3,
    }
    slot_mask, class_mask = masks(2, response_classes(2))
    return x, slot_mask.expand(b, -1), class_mask.expand(b, -1)


def row(x: dict, b: int, t: int) -> dict:
    """Utterance t of session b as the folded step takes it: arrays by name."""
    return {k: (v[b] if C.INPUTS[k].per_session else v[b, t]).numpy() for k, v in x.items()}


KEYS = ("speaker_logits", "listener_logits", "response_logits", "scene_feature", "response_feature")


CROP = 8


@pytest.mark.parametrize(
    "over",
    [
        {},
        {"use_video": False},
        {"use_text": False},
        {"video": "features", "video_dim": 12, "video_tokens": 4},
        {"audio_cues": True, "mouth_cues": True},
        {"people": "faces", "video": "none"},
        {"people": "faces", "video": "cnn"},
        {"wide": True},
        {"wide": True, "wide_text": True},
        {"wide": True, "use_text": False},
        {"wide": True, "audio_cues": True, "mouth_cues": True},
        {"wide": True, "people": "faces", "video": "none"},
    ],
    ids=[
        "full",
        "text_only",
        "video_only",
        "frozen_features",
        "audio_and_mouth_cues",
        "faces",
        "faces_and_frames",
        "wide",
        "wide_text",
        "wide_video_only",
        "wide_audio_and_mouth_cues",
        "wide_faces",
    ],
)
@pytest.mark.parametrize("humans", [1, 2])
@pytest.mark.parametrize("known", ["unknown", "speaker_and_cues", "placeholder_video"])
def test_folded_streaming_step_equals_full_sequence(over, humans, known):
    """StreamingStep, the step streaming runs, gives forward's outputs utterance by utterance."""
    torch.manual_seed(0)
    cfg = ModelConfig(
        n_responses=4,
        d_model=32,
        n_head=4,
        n_layer=2,
        text_dim=TEXT,
        frames=FrameConfig(K, W, H, head_crop=CROP),
        **{**PIXELS, **over},
    )
    model = WhomToRespond(cfg).eval()
    if model.wide is not None:  # weights as large as a trained wide path's: a wrong input shows
        torch.nn.init.normal_(model.wide.weight, std=1.0)
    b, t = 1, 7
    x, _, _ = inputs(b, t, seed=humans)
    if cfg.video == "features":
        x[C.VIDEO] = torch.randn(b, t, cfg.video_tokens, cfg.video_dim)
    heads = torch.randint(0, 256, (b, t, 2, 4, K, CROP, CROP), dtype=torch.uint8)
    heads[:, :, :, humans:] = 0  # as inputs.decode_frames: no crops past the session's humans
    x[C.HEADS] = heads
    # face features (inputs.face_features), zero past the session's humans
    if cfg.people == "faces":
        x[C.FACES] = torch.randn(b, t, 4, N_PERSON_FEATURES)
        x[C.FACES][:, :, humans:] = 0
    slot_mask, class_mask = masks(humans, response_classes(2))
    if known != "unknown":
        x.update(known_context(b, t, known == "placeholder_video"))
        x[C.KNOWN_SPEAKER].clamp_(max=humans)  # only the session's slots
    absent = bool(x.get(C.VIDEO_ABSENT, torch.zeros(1, dtype=torch.bool))[0])
    with torch.inference_mode():
        full = model(x, slot_mask[None], class_mask[None])
        before = {k: v.clone() for k, v in model.state_dict().items()}
        step = StreamingStep(model, slot_mask, class_mask, absent)
        assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items()), (
            "folding changed the model's weights"
        )
        steps = [step(row(x, 0, i)) for i in range(t)]
    for k in KEYS:
        torch.testing.assert_close(
            torch.from_numpy(np.stack([s[k] for s in steps])), full[k][0], atol=1e-5, rtol=1e-5
        )


def test_turn_context_counts_the_turns_since_the_robot_spoke():
    """TURN_CONTEXT from the robot's turns: previous turn the robot's, turns since it
    spoke (clipped at 5, scaled; 1 before it ever spoke), its last turn ended with '?'."""
    is_robot = torch.tensor([[0, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0]]).bool()
    cues = torch.zeros(1, 11, N_CUES)
    cues[0, 1, CUE_ENDS_WITH_QUESTION] = 1.0  # the robot's first turn asks, its second not
    cues[0, 2, CUE_ENDS_WITH_QUESTION] = 1.0  # a human's question is not the robot's
    ctx = turn_context(is_robot, cues)[0]
    assert ctx[:, 0].tolist() == [0, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0]
    assert (ctx[:, 1] * TURNS_SINCE_CLIP).round().tolist() == [5, 5, 1, 2, 3, 1, 2, 3, 4, 5, 5]
    assert ctx[:, 2].tolist() == [0, 0, 1, 1, 1, 0, 0, 0, 0, 0, 0]


def test_wide_path_moves_only_the_respond_logit_and_old_models_have_none():
    model = small_model(wide=True)
    assert small_model().wide is None and "wide.weight" not in small_model().state_dict()
    x, slot_mask, class_mask = inputs()
    x.update(known_context(2, 6, False))
    with torch.inference_mode():
        before = model(x, slot_mask, class_mask)["response_logits"]
        model.wide.bias += 3.0
        after = model(x, slot_mask, class_mask)["response_logits"]
    moved = after - before  # (B, T, R): the sets of humans by +3, "none" not at all
    torch.testing.assert_close(moved[..., 0], torch.zeros_like(moved[..., 0]))
    torch.testing.assert_close(moved[..., 1:], torch.full_like(moved[..., 1:], 3.0))


def test_decision_n_uses_only_utterances_up_to_n():
    model = small_model()
    x, slot_mask, class_mask = inputs(b=1, t=6)
    y = {k: z.clone() for k, z in x.items()}
    y[C.VIDEO][:, 4:] = 255 - y[C.VIDEO][:, 4:]  # change the video and text of utterances 5, 6
    y[C.TEXT][:, 4:] += 3.0
    with torch.inference_mode():
        a, b = model(x, slot_mask, class_mask), model(y, slot_mask, class_mask)
    for k in KEYS:
        torch.testing.assert_close(a[k][:, :4], b[k][:, :4])
        assert not torch.allclose(a[k][:, 4:], b[k][:, 4:])


def test_absent_slots_and_impossible_classes_get_no_probability():
    model = small_model()
    x, _, _ = inputs(b=1)
    slot_mask, class_mask = masks(1, response_classes(2))  # one human: classes none, A
    with torch.inference_mode():
        out = model(x, slot_mask[None], class_mask[None])
    assert torch.all(out["speaker_logits"].softmax(-1)[..., 2:] == 0)
    assert torch.all(torch.sigmoid(out["listener_logits"])[..., 2:] == 0)
    p = out["response_logits"].softmax(-1)
    assert class_mask.tolist() == [True, True, False, False]
    assert torch.all(p[..., 2:] == 0) and torch.allclose(p.sum(-1), torch.ones(1, 6))


def test_config_checks_say_what_to_fix():
    with pytest.raises(ConfigError, match="multiple of n_head"):
        ModelConfig(d_model=30, n_head=4)
    with pytest.raises(ConfigError, match="keep at least one"):
        ModelConfig(use_text=False, use_video=False)


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))
    return [load_session(p) for p in write_corpus(tmp_path / "logs", n=2, n_utts=8)]


def test_response_targets_ignore_robot_utterances(tiny):
    classes = response_classes(2)
    for data in tiny:
        targets = response_targets(data, classes)
        robot = data.speaker == 0
        assert robot.any() and np.all(targets[robot] == IGNORE)
        assert np.all(targets[~robot] >= 0)


def test_priors_are_the_training_sets_counts(tiny):
    classes = response_classes(2)
    priors = fit_priors(tiny, classes)
    counts = np.ones((N_SLOTS + 1, N_SLOTS))
    for data in tiny:
        prev = [START] + [int(s) for s in data.speaker[:-1]]
        for p, s in zip(prev, data.speaker, strict=True):
            counts[p, s] += 1
    np.testing.assert_allclose(
        priors.speaker_transition, counts / counts.sum(1, keepdims=True), rtol=1e-6
    )
    rsp = np.ones((2, 2, len(classes)))
    for data in tiny:
        _, robot_last = context(data)
        for t, y in enumerate(response_targets(data, classes)):
            if y != IGNORE:
                rsp[int(data.addresses_robot[t]), int(robot_last[t]), y] += 1
    np.testing.assert_allclose(priors.response, rsp / rsp.sum(-1, keepdims=True), rtol=1e-6)


def known_context(b: int, t: int, absent: bool) -> dict[str, torch.Tensor]:
    """The inputs beyond video, text and timing, by name: the transcript's speaker, the
    text cues, the named humans, the placeholder video, the audio cues, the mouths."""
    g = torch.Generator().manual_seed(1)
    speaker = torch.randint(-1, 3, (b, t), generator=g)  # -1 unknown, 0 robot, 1-2 humans
    cues = (torch.rand(b, t, N_CUES, generator=g) < 0.5).float()
    named = torch.zeros(b, t, MAX_HUMANS)
    named[:, ::2, 0] = 1.0
    audio = torch.rand(b, t, N_AUDIO, generator=g)
    audio[..., 0] = 1.0  # a microphone
    mouth = torch.rand(b, t, MAX_HUMANS, generator=g)
    return {
        C.KNOWN_SPEAKER: speaker,
        C.CUES: cues,
        C.NAMED: named,
        C.VIDEO_ABSENT: torch.full((b,), absent),
        C.AUDIO: audio,
        C.MOUTH: mouth,
    }


@pytest.mark.parametrize("absent", [False, True], ids=["video", "placeholder_video"])
@pytest.mark.parametrize("audio", [False, True], ids=["text_cues", "audio_and_mouth_cues"])
def test_streaming_equals_full_sequence_with_speaker_and_cues(absent, audio):
    """The numpy streaming step given the numpy cues (``streaming.model_cues``, as a
    replay makes them from one utterance's inputs) gives forward's outputs; its turn
    context and wide path are the torch ones (``turn_context``, ``wide_inputs``)."""
    model = small_model(audio_cues=audio, mouth_cues=audio, wide=True)
    torch.nn.init.normal_(model.wide.weight, std=1.0)  # as large as a trained wide path's
    x, slot_mask, class_mask = inputs()
    plain = dict(x)
    x.update(known_context(2, 6, absent))
    c = UtteranceContext.of(x)
    with torch.inference_mode():
        full = model(x, slot_mask, class_mask)
        unknown = model(plain, slot_mask, class_mask)
        cues_torch = c.model_cues(model.cfg)  # (B, T, n_cues)
        turns = turn_context(x[C.IS_ROBOT], cues_torch)  # (B, T, N_TURN_CONTEXT)
        wide = model.wide(model.wide_inputs(x))[..., 0]  # (B, T)
    for b in range(2):
        step = StreamingStep(model, slot_mask[b], class_mask[b], absent)
        outs = []
        for t in range(6):
            cues = model_cues(model.cfg, row(x, b, t), absent)
            np.testing.assert_allclose(cues, cues_torch[b, t].numpy(), rtol=0, atol=0)
            np.testing.assert_allclose(step.turn_context(t), turns[b, t].numpy(), atol=1e-6)
            assert step.wide_logit(cues, t) == pytest.approx(float(wide[b, t]), abs=1e-4)
            outs.append(step(row(x, b, t)))
        for k in KEYS:
            torch.testing.assert_close(
                torch.from_numpy(np.stack([o[k] for o in outs])), full[k][b], atol=1e-5, rtol=1e-5
            )
    if audio:  # without a microphone or mouths the numpy cues are zeros there, as torch's
        bare = {k: v for k, v in row(x, 0, 0).items() if k not in (C.AUDIO, C.MOUTH)}
        none = model_cues(model.cfg, bare, absent)
        zeros = UtteranceContext.of({k: v for k, v in x.items() if k not in (C.AUDIO, C.MOUTH)})
        np.testing.assert_array_equal(none, zeros.model_cues(model.cfg)[0, 0].numpy())
    assert not torch.allclose(full["response_logits"], unknown["response_logits"])
    if audio:  # the microphone and the mouths move the decisions of a model that reads them
        for left_out in (C.AUDIO, C.MOUTH):
            muted = {k: v for k, v in x.items() if k != left_out}
            with torch.inference_mode():
                other = model(muted, slot_mask, class_mask)
            moved = not torch.allclose(full["response_logits"], other["response_logits"])
            # A placeholder video shows no mouths: only the microphone's absence is seen.
            assert moved == (left_out == C.AUDIO or not absent)


def test_placeholder_video_is_left_out():
    torch.manual_seed(0)
    model = WhomToRespond(
        ModelConfig(
            n_responses=4,
            d_model=32,
            n_head=4,
            n_layer=2,
            text_dim=TEXT,
            frames=FrameConfig(K, W, H, head_crop=8),
            **PIXELS,
        )
    ).eval()
    x, slot_mask, class_mask = inputs(b=1)
    heads = torch.randint(0, 256, (1, 6, 2, MAX_HUMANS, K, 8, 8), dtype=torch.uint8)
    other = {**x, C.VIDEO: 255 - x[C.VIDEO], C.HEADS: 255 - heads}
    x = {**x, C.HEADS: heads}
    with torch.inference_mode():
        outs = [
            model({**v, **known_context(1, 6, absent)}, slot_mask, class_mask)
            for absent in (True, False)
            for v in (x, other)
        ]
    torch.testing.assert_close(outs[0]["response_logits"], outs[1]["response_logits"])
    assert not torch.allclose(outs[2]["response_logits"], outs[3]["response_logits"])


def test_compute_threads_sets_torch_opencv_and_blas_and_restores_them():
    import cv2
    from threadpoolctl import threadpool_info

    from mhri_replay.core.threads import compute_threads

    def blas() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = torch.get_num_threads(), cv2.getNumThreads(), blas()
    assert before[2], "numpy's BLAS is loaded, so there is a BLAS pool to set"
    with compute_threads(1):
        assert (torch.get_num_threads(), cv2.getNumThreads()) == (1, 1)
        assert set(blas()) == {1}
    assert (torch.get_num_threads(), cv2.getNumThreads(), blas()) == before
