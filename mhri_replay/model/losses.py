"""The paper's losses: L = L_s + L_r.

    L_s = CE(speaker) + BCE(listeners) + lambda_s * KL(P(speaker) || speaker prior)
    L_r = CE(response) + lambda_r * KL(P(response) || response prior)

Every term is a mean over the utterances it applies to (the multi-ignore rule):
padding never counts; robot utterances have no response target and are left out of
the response CE and KL; unlabelled utterances are left out of every supervised term.
Absent slots (a session with fewer humans) and response classes that name them have
logits of -1e9 and are dropped from the priors, which are renormalised.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from mhri_replay.core.errors import ConfigError
from mhri_replay.inputs.dataset import IGNORE


@dataclass
class LossConfig:
    """Which terms are on (the ablation switches them) and their weights."""

    multitask: bool = True  # train M_s's speaker and listener heads (L_s)
    kl_speaker: bool = True  # the speaker-transition KL term (part of L_s)
    kl_response: bool = True  # the response-statistics KL term (part of L_r)
    lambda_s: float = 0.01  # paper
    lambda_r: float = 0.01  # paper

    def __post_init__(self) -> None:
        if self.lambda_s < 0 or self.lambda_r < 0:
            raise ConfigError(
                f"lambda_s={self.lambda_s}, lambda_r={self.lambda_r}: weights of the "
                "KL terms must be >= 0",
                "loss configuration",
                "switch a term off with kl_speaker/kl_response",
            )


def masked_ce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy over targets != IGNORE; 0 when there are none.
    logits (B, T, C), target (B, T)."""
    valid = target != IGNORE  # (B, T)
    if not valid.any():
        return logits.sum() * 0.0
    return F.cross_entropy(logits[valid], target[valid])


def listener_bce(
    logits: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, slot_mask: torch.Tensor
) -> torch.Tensor:
    """Mean binary cross-entropy over (labelled utterance, present slot) pairs.
    logits, target (B, T, S); valid (B, T) bool; slot_mask (B, S) bool."""
    m = valid[:, :, None] & slot_mask[:, None, :]  # (B, T, S)
    if not m.any():
        return logits.sum() * 0.0
    return F.binary_cross_entropy_with_logits(logits[m], target[m])


def masked_kl(
    logits: torch.Tensor, prior: torch.Tensor, valid: torch.Tensor, support: torch.Tensor
) -> torch.Tensor:
    """Mean over valid utterances of KL(P || Q), P = softmax(logits), Q = the prior
    restricted to ``support`` and renormalised. logits, prior (B, T, C); valid (B, T);
    support (B, C) bool."""
    if not valid.any():
        return logits.sum() * 0.0
    q = prior * support[:, None, :]  # (B, T, C)
    log_q = torch.log((q / q.sum(-1, keepdim=True).clamp_min(1e-12)).clamp_min(1e-12))
    log_p = logits.log_softmax(-1)  # (B, T, C)
    kl = (log_p.exp() * (log_p - log_q)).sum(-1)  # (B, T); 0 where P is 0
    return kl[valid].mean()


def total_loss(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], cfg: LossConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """L and its parts (as floats, for logging). ``batch`` as built by train.collate."""
    parts: dict[str, torch.Tensor] = {}
    parts["response_ce"] = masked_ce(out["response_logits"], batch["response"])
    loss = parts["response_ce"]
    if cfg.kl_response:
        parts["response_kl"] = masked_kl(
            out["response_logits"],
            batch["response_prior"],
            batch["response"] != IGNORE,
            batch["class_mask"],
        )
        loss = loss + cfg.lambda_r * parts["response_kl"]
    if cfg.multitask:
        labelled = batch["speaker"] != IGNORE  # (B, T)
        parts["speaker_ce"] = masked_ce(out["speaker_logits"], batch["speaker"])
        parts["listener_bce"] = listener_bce(
            out["listener_logits"], batch["listeners"], labelled, batch["slot_mask"]
        )
        loss = loss + parts["speaker_ce"] + parts["listener_bce"]
    if cfg.kl_speaker:
        parts["speaker_kl"] = masked_kl(
            out["speaker_logits"],
            batch["speaker_prior"],
            batch["speaker"] != IGNORE,
            batch["slot_mask"],
        )
        loss = loss + cfg.lambda_s * parts["speaker_kl"]
    return loss, {k: float(v.detach()) for k, v in parts.items()}
