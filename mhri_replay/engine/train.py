"""Training: one model on a corpus of logs, and the t-SNE reference map it ships with.

Defaults are the paper's (AdamW, batch 8 sessions, dropout 0.1, lambda_s = lambda_r =
0.01) but for the learning rate, 1e-3 (--lr 1e-4 is the paper's), and 10 epochs
(--epochs 30 is the paper's); see docs/model.md. Runs are seeded and reproducible on a
CPU. ``fit`` gives a ``checkpoint.LoadedModel``; the ``train`` command (``commands``)
cross-validates (``crossval``) and saves it.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from mhri_replay.core.errors import ConfigError, InputError, ModelError, printable
from mhri_replay.core.limits import finite_in
from mhri_replay.core.threads import compute_threads
from mhri_replay.core.vocabulary import ROBOT_SLOT, response_classes
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.dataset import IGNORE, SessionData, load_session, response_targets
from mhri_replay.inputs.encoders import HFFrozenVideo, TextEncoder
from mhri_replay.inputs.session import FrameConfig
from mhri_replay.logs.reader import SessionLog, find_logs
from mhri_replay.model.checkpoint import LoadedModel, load_checkpoint, model_file
from mhri_replay.model.losses import LossConfig, total_loss
from mhri_replay.model.network import ModelConfig, WhomToRespond
from mhri_replay.model.predict import masks, predict_session, session_inputs
from mhri_replay.model.priors import Priors, fit_priors, prior_rows
from mhri_replay.model.tsne import MIN_REFERENCE_POINTS, fit_reference

MAX_WEIGHT_ABS = 1e4  # no weight of a trained model comes near; 1e30 overflows float32 at once


@dataclass
class TrainConfig:
    """Optimisation; the defaults are the shipped model's recipe (with ``ModelConfig``'s).
    Paper values: AdamW, lr 1e-4, batch 8, 30 epochs; here lr is 1e-3:
    a batch is 8 sessions, so an epoch of a 50-session fold is only 7 steps, and at 1e-4
    the model measured no better than the majority class; and 10 epochs: at 1e-3 the
    per-slot M_r over-fits the training sessions after that (6-fold CV: 65.0 % AC at 10
    epochs, 61.8 % at 15; docs/model.md)."""

    lr: float = 1e-3
    batch_size: int = 8  # sessions a batch
    epochs: int = 10  # the paper's 30 over-fit the per-slot M_r here (docs/model.md)
    weight_decay: float = 0.01  # AdamW's usual default
    grad_clip: float = 1.0
    seed: int = 0
    threads: int = 2  # this project's CPUs; torch's default would oversubscribe shared cores
    hide_speaker: float = 0.5  # chance a session is seen without the transcript's speaker, so
    # that one model serves transcripts that name the speaker and those that do not
    blank_video: float = 0.25  # chance a session is seen as if its video were a placeholder
    # (a transcript imported with --blank-video): the model must not need the video
    drop_mic: float = 0.25  # chance a session with a microphone is seen without it, so that
    # a model with audio cues also knows logs that have none
    shuffle_faces: float = 0.5  # chance a session is seen with another session's face
    # features (people who say nothing about who is addressed, as a real camera placed
    # unlike the simulator's may show): the model must not answer from faces alone
    shuffle_placeholder_only: bool = False  # draw that shuffle only for the sessions whose
    # video is a placeholder (real transcripts then seen as filmed by people who say
    # nothing about who is addressed); the filmed sessions keep their own faces
    init: str = ""  # a model file whose weights training starts from ("": fresh weights):
    # fine-tuning on a small real corpus a model pretrained on the simulator
    linear_start: bool = True  # a model with the wide path starts it from a logistic
    # regression on the training set (``linear_start``); off: from random weights
    validation: float = 0.2  # share of the training sessions held out for early stopping
    # (``early_stopping_split``): the weights of the epoch (0: the start) that scores them
    # best are kept; 0: none held out, the last epoch's weights

    def __post_init__(self) -> None:
        if not 0.0 <= self.validation < 1.0:
            raise ConfigError(
                f"validation={self.validation}",
                "train",
                "a share of the training sessions: use 0 (off) .. below 1",
            )
        if not all(
            0.0 <= v <= 1.0
            for v in (self.hide_speaker, self.blank_video, self.drop_mic, self.shuffle_faces)
        ):
            raise ConfigError(
                f"hide_speaker={self.hide_speaker}, blank_video={self.blank_video}, "
                f"drop_mic={self.drop_mic}, shuffle_faces={self.shuffle_faces}",
                "train",
                "all are chances: use 0..1",
            )
        if not (
            finite_in(self.lr, 1e-12, 10.0)
            and 1 <= self.epochs <= 100_000
            and 1 <= self.batch_size <= 100_000
            and 1 <= self.threads <= 256
        ):
            raise ConfigError(
                f"lr={self.lr}, epochs={self.epochs}, batch_size={self.batch_size}, "
                f"threads={self.threads}",
                "train",
                "need lr in (0, 10], epochs and batch_size 1..100000, threads 1..256",
            )


def load_corpus(
    paths: list[str | Path],
    frames: FrameConfig,
    progress: bool = True,
) -> list[SessionData]:
    from tqdm import tqdm

    logs = find_logs(paths)
    if not logs:
        raise InputError("no session logs given", " ".join(map(str, paths)))
    sessions, empty = [], []
    for p in tqdm(logs, desc="logs", unit="log", leave=False, disable=not progress):
        data = load_session(p, frames)
        # A log without utterances has nothing to learn from (and nothing to pad to).
        (sessions if len(data) else empty).append(data)
    if not sessions:
        raise InputError(
            "none of the logs has an utterance",
            " ".join(map(str, paths))[:400],
            "train on logs with transcripts",
        )
    for data in empty:
        print(f"skipped {printable(data.path, 400)}: the log has no utterances", file=sys.stderr)
    return sessions


def check_weights(model: torch.nn.Module, where: str) -> None:
    """Refuse weights that are not finite or past ``MAX_WEIGHT_ABS`` (a trained model's
    are under 100): training from them gives NaN losses, not a model."""
    for name, p in model.state_dict().items():
        if (
            p.is_floating_point()
            and p.numel()
            and not (torch.isfinite(p).all() and float(p.abs().max()) <= MAX_WEIGHT_ABS)
        ):
            raise ModelError(
                f"weight '{name}' holds values that are not finite or over {MAX_WEIGHT_ABS:g}",
                where,
                "start from a model written by mhri-replay train",
            )


def check_features(items: list[dict[str, torch.Tensor]], sessions: list[SessionData]) -> None:
    """Refuse a session whose model inputs are not of their dtype and shape
    (``contract.Input.check``) or hold a value that is not finite."""
    for item, data in zip(items, sessions, strict=True):
        for key, x in item.items():
            schema = C.INPUTS.get(key)
            if schema is not None:
                schema.check(x, 0 if schema.per_session else 1, None, data.path)
            elif x.is_floating_point() and not torch.isfinite(x).all():
                raise ModelError(
                    f"the model input '{key}' holds a value that is not finite",
                    data.path,
                    "the log or its cache entry is damaged; check it with mhri-replay info",
                )


def training_item(
    data: SessionData,
    text: TextEncoder,
    video: HFFrozenVideo | None,
    classes: list[tuple[int, ...]],
    priors: Priors,
) -> dict[str, torch.Tensor]:
    """A session's model inputs (``predict.session_inputs``), masks and targets."""
    spk_prior, rsp_prior = prior_rows(priors, data)
    slot_mask, class_mask = masks(data.n_humans, classes)
    return {
        **session_inputs(data, text, video),
        C.SLOT_MASK: slot_mask,
        C.CLASS_MASK: class_mask,
        C.SPEAKER: torch.from_numpy(data.speaker),
        C.LISTENERS: torch.from_numpy(data.listeners),
        C.RESPONSE: torch.from_numpy(response_targets(data, classes)),
        C.SPEAKER_PRIOR: torch.from_numpy(spk_prior),
        C.RESPONSE_PRIOR: torch.from_numpy(rsp_prior),
    }


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Pad sessions to the longest (at the end, so causal attention never sees padding),
    each input and target with its ``fill``; the per-session ones are stacked."""
    t_max = max(len(it[C.TIMING]) for it in items)
    once = C.per_session()
    out = {}
    for key in items[0]:
        if key in once:
            out[key] = torch.stack([it[key] for it in items])
            continue
        rows = []
        for it in items:
            x = it[key]
            pad = torch.full((t_max - len(x), *x.shape[1:]), C.fill(key), dtype=x.dtype)
            rows.append(torch.cat([x, pad]))
        out[key] = torch.stack(rows)
    return out


def run_model(model: WhomToRespond, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The network on a batch (``collate``): its inputs and masks by name."""
    return model(batch, batch[C.SLOT_MASK], batch[C.CLASS_MASK])


def augment(
    batch: dict[str, torch.Tensor], tc: TrainConfig, rng: np.random.Generator, audio: bool = False
) -> dict[str, torch.Tensor]:
    """Hide the transcript's speaker, blank the video and, for a model that reads the
    audio cues (``audio``), drop the microphone of random sessions of a batch."""
    b = len(batch[C.TIMING])
    hide = torch.from_numpy(rng.random(b) < tc.hide_speaker)  # (B,)
    blank = torch.from_numpy(rng.random(b) < tc.blank_video)  # (B,)
    out = {
        **batch,
        C.KNOWN_SPEAKER: batch[C.KNOWN_SPEAKER].masked_fill(hide[:, None], -1),
        C.VIDEO_ABSENT: batch[C.VIDEO_ABSENT] | blank,
    }
    if C.FACES in batch and b > 1 and tc.shuffle_faces > 0:
        swap = torch.from_numpy(rng.random(b) < tc.shuffle_faces)  # (B,)
        if tc.shuffle_placeholder_only:
            swap = swap & batch[C.VIDEO_ABSENT]
        other = (torch.arange(b) + 1 + torch.from_numpy(rng.integers(0, b - 1, b))) % b
        out[C.FACES] = torch.where(swap[:, None, None, None], batch[C.FACES][other], batch[C.FACES])
        # A real transcript (its video a placeholder) given the faces of a session with
        # video is seen as if filmed: people who say nothing about who is addressed,
        # beside real words
        absent = batch[C.VIDEO_ABSENT]
        filmed = swap & absent & ~absent[other] & ~blank
        out[C.VIDEO_ABSENT] = out[C.VIDEO_ABSENT] & ~filmed
    if audio and batch[C.AUDIO].any():  # drawn only then: the other models train as before
        mute = torch.from_numpy(rng.random(b) < tc.drop_mic)  # (B,)
        out[C.AUDIO] = batch[C.AUDIO].masked_fill(mute[:, None, None], 0.0)
    return out


def model_config(
    base: ModelConfig,
    frames: FrameConfig,
    text: TextEncoder,
    encoder: HFFrozenVideo | None,
    n_classes: int,
) -> ModelConfig:
    """``base`` with what the corpus and the encoders set: the response classes, the text
    features' size, the frame sampling and, for a frozen video encoder, its tokens."""
    cfg = replace(base, n_responses=n_classes, text_dim=text.dim, frames=frames)
    if encoder is not None:
        cfg = replace(
            cfg,
            video="features",
            video_dim=encoder.dim,
            video_tokens=2 * frames.frames_per_camera if not encoder.clip_mode else 2,
        )
    return cfg


def train_model(
    items: list[dict[str, torch.Tensor]],
    cfg: ModelConfig,
    tc: TrainConfig,
    lc: LossConfig,
    desc: str = "train",
    progress: bool = True,
) -> tuple[WhomToRespond, list[dict[str, float]]]:
    """Train a fresh model on prepared sessions; returns it (eval mode) and the history
    (mean loss parts an epoch; with ``tc.validation``, the held-out accuracy too, and the
    weights of the best epoch)."""
    import copy

    from tqdm import tqdm

    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    rng_augment = np.random.default_rng([tc.seed, 1])  # its own stream: the order stays put
    held: list[dict[str, torch.Tensor]] = []
    if tc.validation:
        items, held = early_stopping_split(items, tc.validation, tc.seed)
    model = WhomToRespond(cfg)
    if tc.init:
        start_from(model, tc.init)
    elif model.wide is not None and tc.linear_start:
        linear_start(model, items, tc.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    history: list[dict[str, float]] = []
    best = (held_out_accuracy(model, held), 0, copy.deepcopy(model.state_dict())) if held else None
    bar = tqdm(range(tc.epochs), desc=desc, unit="epoch", disable=not progress, leave=False)
    for epoch in bar:
        model.train()
        sums: dict[str, float] = {}
        order = rng.permutation(len(items))
        n_batches = 0
        for i in range(0, len(order), tc.batch_size):
            batch = augment(
                collate([items[j] for j in order[i : i + tc.batch_size]]),
                tc,
                rng_augment,
                cfg.audio_cues,
            )
            loss, parts = total_loss(run_model(model, batch), batch, lc)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            opt.step()
            n_batches += 1
            for k, v in {"loss": float(loss.detach()), **parts}.items():
                sums[k] = sums.get(k, 0.0) + v
        history.append({k: v / n_batches for k, v in sums.items()})
        if not np.isfinite(history[-1]["loss"]):
            raise ModelError(
                f"training diverged: the loss is {history[-1]['loss']} at epoch {len(history)}",
                desc,
                "lower --lr, or start from other weights",
            )
        if best is not None:
            acc = held_out_accuracy(model, held)
            history[-1]["held_out_accuracy"] = acc
            if acc > best[0]:
                best = (acc, epoch + 1, copy.deepcopy(model.state_dict()))
        bar.set_postfix(loss=f"{history[-1]['loss']:.3f}")
    if best is not None:
        model.load_state_dict(best[2])
        history[-1] = {**history[-1], "best_epoch": best[1], "best_held_out_accuracy": best[0]}
    return model.eval(), history


def early_stopping_split(
    items: list[dict[str, torch.Tensor]],
    share: float,
    seed: int,
) -> tuple[list[dict[str, torch.Tensor]], list[dict[str, torch.Tensor]]]:
    """The training sessions and the ``share`` held out, drawn from (seed), as many of
    each kind (logs with video, logs whose video is a placeholder) in proportion, at
    least one of a kind that has two or more."""
    rng = np.random.default_rng([seed, 2])
    train, held = [], []
    for kind in (False, True):
        idx = [i for i, it in enumerate(items) if bool(it[C.VIDEO_ABSENT]) == kind]
        n = min(len(idx) - 1, max(1, round(share * len(idx)))) if len(idx) > 1 else 0
        picked = set(rng.choice(idx, n, replace=False).tolist()) if n else set()
        train += [items[i] for i in idx if i not in picked]
        held += [items[i] for i in idx if i in picked]
    return train, held


@torch.no_grad()
def held_out_accuracy(model: WhomToRespond, items: list[dict[str, torch.Tensor]]) -> float:
    """Exact response accuracy on the scored human turns of ``items``, with the
    transcript's speaker and with it hidden, each kind of log (video or placeholder)
    weighing the same."""
    was_training = model.training
    model.eval()
    by_kind: dict[bool, list[float]] = {}
    for it in items:
        batch = collate([it])
        for hide in (False, True):
            b = {
                **batch,
                C.KNOWN_SPEAKER: batch[C.KNOWN_SPEAKER].masked_fill(torch.tensor(hide), -1),
            }
            pred = run_model(model, b)["response_logits"][0].argmax(-1)
            scored = (it[C.RESPONSE] != IGNORE) & ~it[C.IS_ROBOT].bool()
            if scored.any():
                hits = (pred[scored] == it[C.RESPONSE][scored]).float()
                by_kind.setdefault(bool(it[C.VIDEO_ABSENT]), []).extend(hits.tolist())
    model.train(was_training)
    return float(np.mean([np.mean(v) for v in by_kind.values()])) if by_kind else 0.0


LINEAR_CS = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0)  # inverse L2 strengths tried by the inner CV


@torch.no_grad()
def linear_start(
    model: WhomToRespond,
    items: list[dict[str, torch.Tensor]],
    seed: int,
) -> float | None:
    """Start the wide path from a logistic regression of "respond at all" on its inputs
    over the training set's scored human turns, its L2 strength chosen by an inner 5-fold
    CV grouped by session (scikit-learn): the network begins where a linear model of its
    own inputs ends, and learns what that misses. Logs with a placeholder video (imported
    transcripts) and logs with video weigh the same in the fit, so that a few real
    conversations count beside a large simulated corpus. Returns the C chosen (None: too
    few turns or one class only; the path keeps its random start)."""
    import warnings

    from sklearn.linear_model import LogisticRegressionCV
    from sklearn.model_selection import GroupKFold

    xs, ys, groups, kinds = [], [], [], []
    for g, it in enumerate(items):
        batch = collate([it])
        x = model.wide_inputs(batch)[0]
        scored = (it[C.RESPONSE] != IGNORE) & ~it[C.IS_ROBOT].bool()
        xs.append(x[scored].numpy())
        ys.append((it[C.RESPONSE][scored] != 0).numpy())
        groups += [g] * int(scored.sum())
        kinds += [bool(it[C.VIDEO_ABSENT])] * int(scored.sum())
    x, y, groups, kinds = np.concatenate(xs), np.concatenate(ys), np.array(groups), np.array(kinds)
    n_groups = len(set(groups.tolist()))
    if len(y) < 20 or y.all() or not y.any() or n_groups < 2:
        return None
    weight = np.ones(len(y))
    for kind in (False, True):  # each kind of log weighs half when both are there
        share = (kinds == kind).mean()
        if 0 < share < 1:
            weight[kinds == kind] = 0.5 / share
    inner = list(GroupKFold(min(5, n_groups)).split(x, y, groups))
    lr = LogisticRegressionCV(
        Cs=list(LINEAR_CS), cv=inner, max_iter=2000, scoring="accuracy", random_state=seed
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence and API notices
        lr.fit(x, y, sample_weight=weight)
    model.wide.weight.copy_(torch.from_numpy(lr.coef_.astype(np.float32)))
    model.wide.bias.copy_(torch.from_numpy(lr.intercept_.astype(np.float32)))
    return float(lr.C_[0])


def start_from(model: WhomToRespond, path: str) -> None:
    """Load the weights of the model file ``path`` into ``model`` (same architecture; the
    response classes are not weights, so a 4-human model fine-tunes on 2-human logs)."""
    base = load_checkpoint(model_file(path, torch_checkpoint=True)).model
    check_weights(base, path)
    try:
        model.load_state_dict(base.state_dict())
    except RuntimeError as e:
        first = str(e).splitlines()[1].strip() if len(str(e).splitlines()) > 1 else str(e)
        raise ModelError(
            f"its weights do not fit the model being trained ({first})",
            path,
            "train with --init and no --size/--frames/--head-crop/--*-encoder/"
            "--*-cues: they come from the model file",
        ) from None


def fit(
    sessions: list[SessionData],
    frames: FrameConfig,
    text: TextEncoder,
    video: HFFrozenVideo | None,
    tc: TrainConfig,
    lc: LossConfig,
    base: ModelConfig | None = None,
    name: str = "model",
    desc: str = "train",
    progress: bool = True,
) -> LoadedModel:
    """A model of configuration ``base`` (default: ``ModelConfig()``, the shipped recipe's;
    ``model_config`` sets its classes, text size, frames and frozen video tokens) trained
    on ``sessions``; ``metrics["train"]`` holds the last epoch's loss parts and the
    training time, ``metrics["history"]`` every epoch's."""
    max_humans = max(s.n_humans for s in sessions)
    classes = response_classes(max_humans)
    cfg = model_config(base or ModelConfig(), frames, text, video, len(classes))
    longest = max(sessions, key=len)
    C.check_length(len(longest), cfg.n_positions, longest.path)
    priors = fit_priors(sessions, classes)
    items = [training_item(s, text, video, classes, priors) for s in sessions]
    check_features(items, sessions)
    t0 = time.perf_counter()
    with compute_threads(tc.threads):
        model, history = train_model(items, cfg, tc, lc, desc, progress)
    seconds = time.perf_counter() - t0
    return LoadedModel(
        name,
        model,
        text,
        video,
        max_humans,
        priors,
        metrics={"train": {**history[-1], "train_seconds": seconds}, "history": history},
    )


def reference_map(
    loaded: LoadedModel,
    sessions: list[SessionData],
    seed: int,
) -> dict[str, torch.Tensor] | None:
    """The t-SNE reference map of the training corpus over its scored utterances: the
    fused features (N, D), their 2-D embedding (N, 2) and their true classes (N,), for
    the scene (speaker slots) and the response (response classes); None when fewer
    than MIN_REFERENCE_POINTS utterances are scored."""
    scene, resp, spk, rsp = [], [], [], []
    for data in sessions:
        targets = response_targets(data, loaded.classes)
        for t, p in enumerate(predict_session(loaded, data, SessionLog(data.path).info)):
            if targets[t] < 0 or data.speaker[t] == ROBOT_SLOT:
                continue
            scene.append(p.scene_feature)
            resp.append(p.response_feature)
            spk.append(int(data.speaker[t]))
            rsp.append(int(targets[t]))
    if len(scene) < MIN_REFERENCE_POINTS:
        return None
    sf, rf = np.stack(scene), np.stack(resp)
    return {
        "scene_features": torch.from_numpy(sf),
        "response_features": torch.from_numpy(rf),
        "scene_embedding": torch.from_numpy(fit_reference(sf, seed)),
        "response_embedding": torch.from_numpy(fit_reference(rf, seed)),
        "scene_labels": torch.tensor(spk),
        "response_labels": torch.tensor(rsp),
    }


__all__ = [
    "TrainConfig",
    "collate",
    "fit",
    "load_corpus",
    "reference_map",
    "train_model",
    "training_item",
]
