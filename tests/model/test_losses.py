"""Each loss term against a direct computation on small tensors, and the ignore rules."""

from __future__ import annotations

import math

import pytest
import torch

from mhri_replay.core.errors import ConfigError
from mhri_replay.inputs.dataset import IGNORE
from mhri_replay.model.losses import LossConfig, listener_bce, masked_ce, masked_kl, total_loss
from mhri_replay.model.network import NEG


def test_masked_ce_matches_direct_computation():
    logits = torch.tensor([[[2.0, 0.0, -1.0], [0.5, 0.5, 0.0], [9.0, 9.0, 9.0]]])  # (1, 3, 3)
    target = torch.tensor([[0, 2, IGNORE]])
    want = 0.0
    for t, y in ((0, 0), (1, 2)):
        z = logits[0, t]
        want += -(z[y] - torch.logsumexp(z, 0))
    assert masked_ce(logits, target).item() == pytest.approx(want.item() / 2, abs=1e-6)


def test_masked_ce_with_nothing_to_score_is_zero_and_differentiable():
    logits = torch.randn(1, 2, 3, requires_grad=True)
    loss = masked_ce(logits, torch.full((1, 2), IGNORE))
    loss.backward()
    assert loss.item() == 0.0 and logits.grad is not None


def test_listener_bce_matches_direct_computation():
    logits = torch.tensor([[[1.0, -2.0, 0.3], [0.0, 4.0, -1.0]]])  # (1, 2, 3)
    target = torch.tensor([[[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]])
    valid = torch.tensor([[True, False]])
    slots = torch.tensor([[True, True, False]])  # slot 2 absent: not scored
    terms = []
    for s in (0, 1):
        p = 1 / (1 + math.exp(-logits[0, 0, s].item()))
        y = target[0, 0, s].item()
        terms.append(-(y * math.log(p) + (1 - y) * math.log(1 - p)))
    assert listener_bce(logits, target, valid, slots).item() == pytest.approx(
        sum(terms) / 2, abs=1e-6
    )


def test_masked_kl_matches_direct_computation_with_renormalised_prior():
    logits = torch.tensor([[[1.0, 0.0, NEG], [0.2, -0.3, NEG]]])  # third class impossible
    prior = torch.tensor([[[0.5, 0.3, 0.2], [0.1, 0.1, 0.8]]])
    support = torch.tensor([[True, True, False]])
    valid = torch.tensor([[True, True]])
    want = 0.0
    for t in range(2):
        p = torch.softmax(logits[0, t, :2], 0)
        q = prior[0, t, :2] / prior[0, t, :2].sum()
        want += float((p * (p / q).log()).sum())
    got = masked_kl(logits, prior, valid, support).item()
    assert got == pytest.approx(want / 2, abs=1e-6)
    assert math.isfinite(got)


def test_kl_is_zero_when_prediction_equals_prior():
    prior = torch.tensor([[[0.2, 0.5, 0.3]]])
    logits = prior.log()
    kl = masked_kl(logits, prior, torch.tensor([[True]]), torch.tensor([[True, True, True]]))
    assert kl.item() == pytest.approx(0.0, abs=1e-6)


def batch(b: int = 2, t: int = 4, s: int = 5, r: int = 4) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    speaker = torch.randint(0, 3, (b, t), generator=g)
    response = torch.randint(0, r, (b, t), generator=g)
    speaker[1, -1] = IGNORE  # padding
    response[1, -1] = IGNORE  # padding
    response[0, 1] = IGNORE  # a robot utterance
    slot_mask = torch.zeros(b, s, dtype=torch.bool)
    slot_mask[:, :3] = True
    return {
        "speaker": speaker,
        "response": response,
        "listeners": torch.randint(0, 2, (b, t, s), generator=g).float(),
        "slot_mask": slot_mask,
        "class_mask": torch.ones(b, r, dtype=torch.bool),
        "speaker_prior": torch.softmax(torch.randn(b, t, s, generator=g), -1),
        "response_prior": torch.softmax(torch.randn(b, t, r, generator=g), -1),
    }


def outputs(b: int = 2, t: int = 4, s: int = 5, r: int = 4) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    absent = torch.zeros(s, dtype=torch.bool)
    absent[3:] = True
    return {
        "speaker_logits": torch.randn(b, t, s, generator=g).masked_fill(absent, NEG),
        "listener_logits": torch.randn(b, t, s, generator=g).masked_fill(absent, NEG),
        "response_logits": torch.randn(b, t, r, generator=g),
    }


def test_total_loss_is_the_papers_sum_with_lambdas():
    x, out = batch(), outputs()
    loss, parts = total_loss(out, x, LossConfig())
    want = (
        parts["response_ce"]
        + 0.01 * parts["response_kl"]
        + parts["speaker_ce"]
        + parts["listener_bce"]
        + 0.01 * parts["speaker_kl"]
    )
    assert loss.item() == pytest.approx(want, rel=1e-6)
    assert set(parts) == {"response_ce", "response_kl", "speaker_ce", "listener_bce", "speaker_kl"}


@pytest.mark.parametrize(
    "cfg,terms",
    [
        (LossConfig(multitask=False, kl_speaker=False, kl_response=False), {"response_ce"}),
        (
            LossConfig(kl_speaker=False),
            {"response_ce", "response_kl", "speaker_ce", "listener_bce"},
        ),
        (
            LossConfig(kl_response=False),
            {"response_ce", "speaker_ce", "listener_bce", "speaker_kl"},
        ),
    ],
)
def test_each_term_switches_off(cfg, terms):
    _, parts = total_loss(outputs(), batch(), cfg)
    assert set(parts) == terms


def test_ignored_positions_do_not_move_the_loss():
    x, out = batch(), outputs()
    loss, _ = total_loss(out, x, LossConfig())
    changed = {k: v.clone() for k, v in out.items()}
    changed["response_logits"][0, 1] += 50.0  # robot utterance
    changed["response_logits"][1, -1] -= 50.0  # padding
    changed["speaker_logits"][1, -1, :3] += 50.0  # padding
    changed["listener_logits"][1, -1, :3] += 50.0
    loss2, _ = total_loss(changed, x, LossConfig())
    assert loss2.item() == pytest.approx(loss.item(), rel=1e-6)
    changed["response_logits"][0, 0, 0] += 5.0  # a scored utterance does move it
    loss3, _ = total_loss(changed, x, LossConfig())
    assert loss3.item() != pytest.approx(loss.item(), rel=1e-6)


def test_negative_lambda_is_refused_with_what_to_do():
    with pytest.raises(ConfigError, match="kl_speaker"):
        LossConfig(lambda_s=-1.0)
