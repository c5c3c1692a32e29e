"""The model's streaming step, folded: one utterance of one session at a time, in numpy.

``WhomToRespond.forward`` (model/network.py) runs the modules as training does,
batched, through about 150 small torch ops; at d_model 64 nearly all of a decision's time is
per-op dispatch (5-25 us a torch op on a (64,) vector, about 1 us a numpy op).
``StreamingStep`` computes the same outputs for B = 1, T = 1 (eval mode: no dropout)
in numpy, from constants folded once from the trained weights:

- the SmallCNN's 4x4 stride-4 stem is a product over pixel patches, with the [-1, 1]
  pixel scaling folded into its weights; the 3x3 stride-2 convolutions (the CNN's
  second layer, the head-crop encoder) are products over gathered channels-last
  windows: small convolutions cost more in dispatch and layout changes than in
  arithmetic;
- the text MLP's last layer also gives the text's share of the fusion's attention
  queries, already projected onto the keys: each query of head h scores a token by
  (W_k,h^T q_h) . token, so the 220 tokens are never projected to keys (the key
  bias adds the same to every score and drops out of the softmax); the attention
  is averaged over the queries before the values are taken, and the value and output
  projections are one matrix;
- a layer norm that feeds a linear map has its scale and shift folded into the map
  (the backbone's ln_1 and ln_2); the timing and text-cue projections are one matrix,
  the robot-turn embedding, the placeholder-video embedding and the biases are summed
  once, and so are the positions and the fusion norm's shift;
- the backbone's keys and values go into buffers allocated once a session (no
  concatenation a step), and the attention scale is folded into the queries;
  every linear map that reads the same vector is one matrix
  (the state's robot head, slot-head half and narrow response state; the slot
  tokens' two heads); the masks are precomputed for the session, and so are the slot
  tokens past its humans (their crops and face features are always empty);
- the face-feature encoder (``people="faces"``) is its two-layer MLP, with the slot
  embeddings in its last bias; a model without frame tokens (``video="none"``)
  attends over the slot tokens alone.

- the wide path's share of the text features is one more column of the text MLP's
  first layer; the turn context it reads (``config.TURN_CONTEXT``) is kept as the
  session goes: the robot's last turn and whether it ended with '?'.

``Folded`` holds the constants, folded from a network (torch, imported there only) or
read back from a weights-only file (``model.weights``), the same for every session;
``StreamingStep`` adds a session's masks, buffers, cache and turn context to them and
needs no torch. The layout of the vectors (the cue columns, the per-human address cues
with the flags last, the wide path's inputs) is ``model/config.py``'s, through the
constants it names there (re-exported by ``model/network.py``). The sizes come from the
weights and the config (text cues, response state, heads, layers), so a model with other
sizes runs unchanged. The outputs equal ``forward``
over the whole session up to float rounding (tests/model/test_model.py);
``bench/bench_model.py`` times both steps in the same run. Shapes: S = 5 slots,
P = 4 humans, R response classes, K frames a camera, Nv video tokens, D = d_model,
H heads, Q queries.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from mhri_replay.core.vocabulary import MAX_HUMANS
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.contract import ModelInputs, check_length
from mhri_replay.inputs.encoders import patches, windows3x3
from mhri_replay.model.config import (
    ADDRESS_CUES,
    ADDRESS_FLAGS,
    CUE_ENDS_WITH_QUESTION,
    N_TURN_CONTEXT,
    NEG,
    TURNS_SINCE_CLIP,
    ModelConfig,
)

if TYPE_CHECKING:
    import torch

    from mhri_replay.model.network import WhomToRespond

F32 = np.float32


def _np(t: torch.Tensor) -> np.ndarray:
    """A float32 copy (never a view: folding changes it in place, the model stays as it is)."""
    return np.array(t.detach().float().numpy(), dtype=F32, order="C")


def _lin(layer: torch.nn.Linear) -> tuple[np.ndarray, np.ndarray]:
    """(in, out) weight, ready for ``x @ w``, and the bias."""
    return _np(layer.weight.T), _np(layer.bias)


def _folded_norm(
    ln: torch.nn.LayerNorm, w: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``ln`` then ``x @ w + b`` as ``normed(x) @ w' + b'``: the norm's scale and shift
    folded into the map."""
    g, beta = _np(ln.weight), _np(ln.bias)
    return np.ascontiguousarray(g[:, None] * w), beta @ w + b


def _windows_weight(w: torch.Tensor) -> np.ndarray:
    """A 3x3 convolution's weight (out, in, 3, 3) as (9*in, out) for ``windows3x3``."""
    return _np(w.permute(2, 3, 1, 0).reshape(-1, w.shape[0]))


def normed(x: np.ndarray, eps: float) -> np.ndarray:
    """Layer norm over the last axis without its scale and shift. Row sums as products
    with a constant vector: numpy's ``mean`` costs more than the arithmetic at D = 64."""
    d = x.shape[-1]
    if x.ndim == 1:  # the scalars as Python floats: a numpy scalar op costs about 1 us
        x = x - float(x.sum()) / d
        return x * (1.0 / math.sqrt(float(np.dot(x, x)) / d + eps))
    mean = np.full(d, 1 / d, F32)
    x = x - (x @ mean)[..., None]
    return x / np.sqrt((x * x) @ mean + eps)[..., None]


class _Norm:
    """A LayerNorm's scale, shift and eps, applied in numpy."""

    def __init__(self, g: np.ndarray, b: np.ndarray, eps: float):
        self.g, self.b, self.eps = g, b, eps

    @classmethod
    def of(cls, ln: torch.nn.LayerNorm) -> _Norm:
        return cls(_np(ln.weight), _np(ln.bias), ln.eps)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        y = normed(x, self.eps)
        y *= self.g
        y += self.b
        return y


def gelu(x: np.ndarray) -> np.ndarray:
    """torch's exact (erf) GELU: x times the normal distribution function at x."""
    from scipy.special import ndtr  # imported on first use: a command that runs no step
    # (its --help, a log's info) does not pay for scipy

    return x * ndtr(x)


def softmax(x: np.ndarray) -> np.ndarray:
    """Softmax over the last axis."""
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def sigmoid(x: np.ndarray) -> np.ndarray:
    from scipy.special import expit

    return expit(x)  # no overflow warning at NEG


def model_cues(
    cfg: ModelConfig, x: Mapping[str, np.ndarray], video_absent: bool = False
) -> np.ndarray:
    """(n_cues,) the cue vector a model reads of one utterance's inputs ``x`` (by name),
    as ``network.UtteranceContext.model_cues`` makes it in training: the text cues
    (N_CUES,), then the cue inputs where the model reads them (``contract.cue_inputs``:
    the audio cues, the mouth motion; none of what the cameras see from a placeholder
    video), zeros where ``x`` has none."""
    cues = np.asarray(x[C.CUES], F32)
    items = C.cue_inputs(cfg)
    if not items:
        return cues
    parts = [cues]
    for item in items:
        v = x.get(item.name)
        part = np.asarray(v, F32) if v is not None else np.zeros(item.size, F32)
        parts.append(part * F32(not video_absent) if item.seen else part)
    return np.concatenate(parts)


def relu_(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0, out=x)


class Folded:
    """The constants of the step, folded once from a trained network: arrays, numbers
    and norms, the same for every session (``StreamingStep`` adds a session's masks
    and buffers). ``FIELDS`` are its attributes, each one, and what ``model.weights``
    writes and reads back: a new constant is a new field there, and a renamed one a new
    weights format (``weights.FORMAT_VERSION``, with its old name in ``weights.RENAMED``)."""

    FIELDS = (
        # fusion: timing and cues, robot turn, speaker, the flags, the text MLP
        "d",
        "h",
        "dh",
        "n_timing",
        "w_in",
        "turn",
        "absent_emb",
        "speaker_emb",
        "w_flags",
        "ln",
        "text",
        "w_text1",
        "b_text1",
        "w_text2",
        "b_text2",
        # the wide path
        "wide",
        "b_wide",
        "w_wide_cue",
        "w_wide_turn",
        # frames: the SmallCNN, the frame tokens, the attention of the text's queries
        "cnn",
        "w_stem",
        "b_stem",
        "w_mix",
        "b_mix",
        "grid",
        "w_video",
        "b_video",
        "ln_v",
        "q_keys",
        "w_ctx",
        "b_ctx",
        # slot tokens: the embeddings, the people encoder (head crops or face features)
        "slot_emb",
        "ln_s",
        "people_encoder",
        "const_slots",
        "empty_people",
        "w_crop1",
        "b_crop1",
        "w_crop2",
        "b_crop2",
        "crop_half",
        "crop_quarter",
        "w_crop",
        "b_crop",
        "w_feat1",
        "b_feat1",
        "w_feat2",
        "b_feat2",
        # the backbone and the heads
        "wpe_b",
        "blocks",
        "ln_f",
        "w_h",
        "b_h",
        "split_h",
        "w_slots",
        "w_addr_cue",
        "w_slot2",
        "b_slot2",
        "w_addr2",
        "b_addr2",
        "w_resp",
        "b_resp",
        "w_respond",
        "b_respond",
        "w_sets",
    )

    def __init__(self, model: WhomToRespond):
        import torch

        with torch.no_grad():
            self._fold(model)
        unlisted = set(vars(self)) - set(self.FIELDS)
        if unlisted:  # a constant the weights file would leave out
            raise TypeError(f"Folded.FIELDS lacks {sorted(unlisted)}")

    @classmethod
    def of(cls, constants: dict) -> Folded:
        """Folded constants as read back from a weights-only file (``model.weights``):
        fields of ``FIELDS`` only."""
        unknown = set(constants) - set(cls.FIELDS)
        if unknown:
            raise KeyError(f"not fields of a folded step: {sorted(unknown)[:5]}")
        folded = cls.__new__(cls)
        vars(folded).update(constants)
        return folded

    def fields(self) -> dict:
        """The fields this step holds (a model's parts decide which), by name."""
        return {k: getattr(self, k) for k in self.FIELDS if k in vars(self)}

    def _fold(self, model: WhomToRespond) -> None:
        cfg = model.cfg
        f = model.fusion
        d, h = cfg.d_model, cfg.n_head
        self.d, self.h, self.dh = d, h, d // h
        # -- fusion: timing and text cues, robot turn, speaker, text ---------------------
        w_timing, b_timing = _lin(f.timing_proj)  # (4, D), (D,)
        w_cue, b_cue = _lin(f.cue_proj)  # (N_CUES, D)
        self.n_timing = w_timing.shape[0]  # the cues follow: as many as cue_proj reads
        self.w_in = np.concatenate([w_timing, w_cue])  # (4 + N_CUES, D): [timing, cues]
        # (2, S + 1, D): robot spoke or not, by the transcript's speaker (0 unknown,
        # 1 + slot), with the session's constant placeholder-video embedding and the biases
        self.turn = _np(f.robot_turn.weight) + b_timing + b_cue  # (2, D)
        self.absent_emb = _np(f.video_absent_emb.weight)  # (2, D)
        self.speaker_emb = _np(f.speaker_emb.weight)  # (S + 1, D)
        # the transcript says h spoke | the turn names h, as a (2, D) map of the flags (P, 2)
        self.w_flags = np.stack([_np(f.slot_spoke), _np(f.slot_named)])
        self.ln = _Norm.of(f.ln)
        self.text = cfg.use_text
        if cfg.use_text:
            self.w_text1, self.b_text1 = _lin(f.text_proj[0])  # (Dt, D), (D,)
            w2, b2 = _lin(f.text_proj[2])  # (D, D), (D,)
        self._fold_wide(model)
        if cfg.use_video:
            self._fold_video(model, w2 if cfg.use_text else None, b2 if cfg.use_text else None)
        elif cfg.use_text:
            self.w_text2, self.b_text2 = w2, b2
        # -- slot tokens: embeddings, and the head-crop encoder -----------------------
        self.slot_emb = _np(f.slot_emb)  # (P, D)
        self.ln_s = _Norm.of(f.ln_s)
        self.people_encoder = f.people is not None
        self.const_slots = self.ln_s(self.slot_emb)  # (P, D): no crops, no flags
        if self.people_encoder and cfg.people == "faces":
            self._fold_face_features(model)
        elif self.people_encoder:
            self._fold_head_crops(model)
        # -- backbone ----------------------------------------------------------------
        # the positions with the fusion norm's shift: x = normed(x) * g + wpe_b[t]
        self.wpe_b = _np(model.wpe.weight) + self.ln.b  # (n_positions, D)
        self.blocks = []
        for b in model.blocks:
            w_qkv, b_qkv = _lin(b.attn.qkv)  # (D, 3D): the attention scale folded into q
            w_qkv[:, :d] /= math.sqrt(self.dh)
            b_qkv[:d] /= math.sqrt(self.dh)
            w_fc, b_fc = _lin(b.mlp[0])
            self.blocks.append(
                (
                    b.ln_1.eps,
                    *_folded_norm(b.ln_1, w_qkv, b_qkv),
                    *_lin(b.attn.proj),
                    b.ln_2.eps,
                    *_folded_norm(b.ln_2, w_fc, b_fc),
                    *_lin(b.mlp[2]),
                )
            )
        self.ln_f = _Norm.of(model.ln_f)
        # -- heads -------------------------------------------------------------------
        w_robot, b_robot = _lin(model.robot_head)  # (D, 2)
        w_slot1, b_slot1 = _lin(model.slot_head[0])  # (2D, D): [slot token, state]
        w_state, b_state = _lin(model.response_state)  # (D, rs)
        rs = w_state.shape[1]
        w_addr1, b_addr1 = _lin(model.address_mlp[0])  # (D + rs + cues, D): [slot, state, cue]
        w_addr_state = w_addr1[d : d + rs]  # (rs, D)
        # Everything that reads the state h: robot head | slot head's state half | state |
        # the address MLP's share of the state, through the state.
        self.w_h = np.concatenate([w_robot, w_slot1[d:], w_state, w_state @ w_addr_state], 1)
        self.b_h = np.concatenate([b_robot, b_slot1, b_state, b_state @ w_addr_state + b_addr1])
        self.split_h = (2, 2 + d, 2 + d + rs)  # where the columns of w_h change meaning
        # Everything that reads a slot token: slot head's slot half | address MLP's.
        self.w_slots = np.concatenate([w_slot1[:d], w_addr1[:d]], 1)  # (D, 2D)
        self.w_addr_cue = w_addr1[d + rs :]  # (N_ADDRESS_CUES, D)
        self.w_slot2, self.b_slot2 = _lin(model.slot_head[2])  # (D, 2)
        self.w_addr2, self.b_addr2 = _lin(model.address_mlp[2])  # (D, 2)
        self.w_resp, self.b_resp = _lin(model.response_mlp[0])  # (rs + 2S + N_CUES, D)
        self.w_respond, self.b_respond = _lin(model.respond_head)  # (D, 2)
        member = _np(model.member)  # (R, P)
        # sets = a @ member.T + not_a @ (1 - member).T, with [a, not_a] interleaved (P, 2)
        self.w_sets = np.stack([member.T, (1 - member).T], 1).reshape(2 * MAX_HUMANS, -1)

    def _fold_wide(self, model: WhomToRespond) -> None:
        """The wide path [text features, cues, turn context] -> "respond at all": its text
        share as a last column of the text MLP's first layer (one product for both)."""
        self.wide = model.wide is not None
        if not self.wide:
            return
        w, self.b_wide = _lin(model.wide)  # (n_wide, 1)
        w = w[:, 0]
        dt = model.cfg.text_dim if model.cfg.use_text and model.cfg.wide_text else 0
        if dt:
            self.w_text1 = np.ascontiguousarray(np.concatenate([self.w_text1, w[:dt, None]], 1))
            self.b_text1 = np.concatenate([self.b_text1, np.zeros(1, F32)])
        self.w_wide_cue = w[dt : len(w) - N_TURN_CONTEXT]  # (n_cues,)
        self.w_wide_turn = w[len(w) - N_TURN_CONTEXT :]  # (N_TURN_CONTEXT,)

    def _fold_video(
        self, model: WhomToRespond, w_text2: np.ndarray | None, b_text2: np.ndarray | None
    ) -> None:
        import torch

        f = model.fusion
        d, h, dh = self.d, self.h, self.dh
        self.cnn = f.cnn is not None
        if f.cnn is not None:
            stem, conv2 = f.cnn.net[0], f.cnn.net[2]
            cams = f.cnn.n_cameras
            w = stem.weight.detach()  # (cams*ch, K, 4, 4), one group a camera
            # conv(x / 127.5 - 1) = conv_{w / 127.5}(x) - sum(w): the stem has no padding
            self.w_stem = _np((w / 127.5).reshape(cams, -1, w[0].numel()).transpose(1, 2))
            self.b_stem = _np((stem.bias.detach() - w.sum((1, 2, 3))).reshape(cams, 1, -1))
            w2 = conv2.weight.detach()  # (cams*C, ch, 3, 3)
            self.w_mix = np.ascontiguousarray(
                _windows_weight(w2).reshape(-1, cams, w2.shape[0] // cams).transpose(1, 0, 2)
            )  # (2, 9ch, C)
            self.b_mix = _np(conv2.bias.reshape(cams, 1, -1))
            self.grid = (model.cfg.frames.height // 4, model.cfg.frames.width // 4)
        if model.cfg.video != "none":  # frame tokens
            self.w_video, b_video = _lin(f.video_proj)  # (Cv, D)
            self.b_video = b_video + _np(f.video_pos)  # (Nv, D)
        self.ln_v = _Norm.of(f.ln_v)
        scale = 1.0 / math.sqrt(dh)
        wq, bq = f.q_proj.weight.detach(), f.q_proj.bias.detach()  # (D, D): out x in
        wk = f.kv_proj.weight.detach()[:d].reshape(h, dh, d)  # (H, D/H, D)
        wv, bv = f.kv_proj.weight.detach()[d:], f.kv_proj.bias.detach()[d:]
        wo, bo = f.out_proj.weight.detach(), f.out_proj.bias.detach()
        # Query q (D) of head h scores token t by q_h . (W_k,h t): the query, projected
        # onto the keys, is q_h @ W_k,h = (W_q x + b_q)_h @ W_k,h.
        onto_keys = torch.einsum("hie,hid->hed", wq.reshape(h, dh, d), wk) * scale  # (H, D, D)
        q0 = f.queries.detach() @ wq.T + bq  # (Q, D)
        self.q_keys = _np(torch.einsum("qhi,hid->hqd", q0.reshape(-1, h, dh), wk) * scale)
        # (H, Q, D); the text's share, the same for every query: (W_q q_text)_h @ W_k,h
        text_keys = onto_keys.permute(1, 0, 2).reshape(d, h * d)  # (D, H*D)
        # The output of head h is W_o[:, h] (W_v,h ctx_h + b_v,h): one (H*D, D) matrix,
        # divided by the number of queries, whose outputs are averaged: the step sums
        # the attention over the queries instead.
        self.w_ctx = _np(
            torch.einsum("ehi,hid->hde", wo.reshape(d, h, dh), wv.reshape(h, dh, d)).reshape(
                h * d, d
            )
            / f.queries.shape[0]
        )  # (H*D, D)
        self.b_ctx = _np(wo @ bv + bo)  # (D,)
        if w_text2 is not None:
            # The text MLP's last layer gives q_text (D) and its query share (H*D) at once.
            keys = _np(text_keys)
            self.w_text2 = np.concatenate([w_text2, w_text2 @ keys], 1)  # (D, D + H*D)
            self.b_text2 = np.concatenate([b_text2, b_text2 @ keys])

    def _fold_head_crops(self, model: WhomToRespond) -> None:
        import torch

        cfg, f = model.cfg, model.fusion
        c1, c2 = f.people.net[0], f.people.net[2]
        # conv(x / 127.5 - 1, zero padding) = conv_{w / 127.5}(x, padding 127.5) - sum(w)
        w1 = c1.weight.detach()
        self.w_crop1 = _windows_weight(w1 / 127.5)  # (9K, ch)
        self.b_crop1 = _np(c1.bias.detach() - w1.sum((1, 2, 3)))
        self.w_crop2, self.b_crop2 = _windows_weight(c2.weight), _np(c2.bias)  # (9ch, ch)
        crop, k, ch = cfg.frames.head_crop, cfg.frames.frames_per_camera, c1.out_channels
        self.crop_half, self.crop_quarter = (
            (crop + 1) // 2,
            (crop + 3) // 4,
        )  # after each convolution
        q, cams = self.crop_quarter, 2
        # The projection's rows, (camera, channel, row, column), reordered to the
        # channels-last maps' (camera, row, column, channel).
        w_crop, self.b_crop = _lin(f.people.proj)  # (2*ch*s*s, D)
        self.w_crop = np.ascontiguousarray(
            w_crop.reshape(cams, ch, q, q, -1).transpose(0, 2, 3, 1, 4).reshape(w_crop.shape)
        )
        zeros = torch.zeros(1, cams, MAX_HUMANS, k, crop, crop, dtype=torch.uint8)
        self.empty_people = _np(f.people(zeros)[0]) + self.slot_emb  # (P, D)

    def _fold_face_features(self, model: WhomToRespond) -> None:
        net = model.fusion.people.net
        self.w_feat1, self.b_feat1 = _lin(net[0])  # (F, D)
        self.w_feat2, b_feat2 = _lin(net[2])  # (D, D)
        self.b_feat2 = b_feat2 + self.slot_emb  # (P, D): with each slot's embedding
        # the slots past the session's humans see zero features
        self.empty_people = gelu(self.b_feat1) @ self.w_feat2 + self.b_feat2  # (P, D)


class StreamingStep:
    """A session's decisions, one utterance a call; holds the session's key/value cache.
    ``folded``: the network's constants (``Folded``, or a network to fold); ``cfg`` its
    configuration (default: the network's); masks (S,) and (R,) bool."""

    def __init__(
        self,
        folded: Folded | WhomToRespond,
        slot_mask,
        class_mask,
        video_absent: bool = False,
        cfg: ModelConfig | None = None,
    ):
        if not isinstance(folded, Folded):
            cfg = cfg or folded.cfg
            folded = Folded(folded)
        if cfg is None:
            raise TypeError("the configuration of folded constants is not known: pass cfg")
        vars(self).update(folded.fields())  # shared read-only constants
        slot_mask, class_mask = np.asarray(slot_mask, bool), np.asarray(class_mask, bool)
        self.cfg, self.position, self.video_absent = cfg, 0, bool(video_absent)
        self.x_in = np.zeros(self.w_in.shape[0], F32)
        # (2, S + 1, D): robot spoke or not, by the transcript's speaker (0 unknown,
        # 1 + slot), with the session's constant placeholder-video embedding and the biases
        turn = self.turn + self.absent_emb[int(video_absent)]
        self.x_base = turn[:, None] + self.speaker_emb[None]
        # A placeholder video adds nothing through the frames and the head crops.
        self.video = cfg.use_video and not video_absent
        # The slots past the session's humans always see empty (zero) crops.
        self.humans = int(slot_mask[1:].sum())
        self.has_people = self.people_encoder and not video_absent
        # the people as face features (FaceEncoder) or head crops (SlotEncoder); frame
        # tokens unless the model has none (cfg.video "none": the people are the video)
        self.reads_faces = cfg.people == "faces"
        self.frame_tokens = cfg.video != "none"
        if self.video and self.cnn:
            cams = self.w_stem.shape[0]
            self.mix_in = np.zeros(
                (cams, self.grid[0] + 2, self.grid[1] + 2, self.w_stem.shape[2]), F32
            )  # padded, channels last
            self.mix_windows = windows3x3(self.mix_in)  # a view: read when reshaped
        if self.has_people and not self.reads_faces:
            n, crop = 2 * self.humans, cfg.frames.head_crop
            # Padded channels-last inputs of the two convolutions, borders set once.
            self.crop_in = np.full(
                (n, crop + 2, crop + 2, cfg.frames.frames_per_camera), 127.5, F32
            )
            self.crop_mid = np.zeros(
                (n, self.crop_half + 2, self.crop_half + 2, self.w_crop1.shape[1]), F32
            )
            self.crop_windows = windows3x3(self.crop_in), windows3x3(self.crop_mid)  # views
        self.keys = np.zeros((cfg.n_layer, self.h, cfg.n_positions, self.dh), F32)  # (L, H, n, D/H)
        self.values = np.zeros_like(self.keys)
        # M_r's per-human cues (P, N_ADDRESS_CUES) in config.ADDRESS_CUES order: M_s's
        # three distributions, then the flags (spoke, named) at ADDRESS_FLAGS
        self.cue = np.zeros((MAX_HUMANS, len(ADDRESS_CUES)), F32)
        # the wide path (absent from files folded before it existed) and its turn context
        self.wide = bool(getattr(self, "wide", False))
        self.last_robot, self.robot_asked = -1, 0.0  # the robot's last turn, its '?'
        self.resp_in = np.zeros(self.w_resp.shape[0], F32)  # [state, P(speaker), P(lis), cues]
        self.absent_slots = ~slot_mask  # (S,)
        self.present_humans = slot_mask[1:, None].astype(F32)  # (P, 1)
        self.impossible = ~class_mask  # (R,)

    def turn_context(self, t: int) -> tuple[float, float, float]:
        """``config.TURN_CONTEXT`` of utterance t, as ``network.turn_context`` gives it."""
        if self.last_robot < 0:
            return 0.0, 1.0, 0.0
        since = min(t - self.last_robot, TURNS_SINCE_CLIP) / TURNS_SINCE_CLIP
        return float(self.last_robot == t - 1), since, self.robot_asked

    def wide_logit(self, cues: np.ndarray, t: int) -> float:
        """The wide path's share of the respond logit from the cue vector (n_cues,) and
        the turn context of utterance t (the text features' share, with ``wide_text``,
        comes with the text MLP's first layer)."""
        return float(
            self.b_wide[0] + cues @ self.w_wide_cue + np.dot(self.turn_context(t), self.w_wide_turn)
        )

    def video_tokens(self, video: np.ndarray) -> np.ndarray:
        """(2, K, H, W) uint8 frames -> (Nv, C) tokens, as SmallCNN: its 4x4 stride-4 stem
        on pixel patches, its 3x3 stride-2 convolution on gathered windows."""
        cams = video.shape[0]
        (h1, w1), mix_in = self.grid, self.mix_in
        x = patches(video, 4).reshape(cams, h1 * w1, -1).astype(F32)  # (2, h1*w1, 16K) pixels
        y = np.matmul(x, self.w_stem)  # (2, h1*w1, ch)
        y += self.b_stem
        relu_(y)
        mix_in[:, 1:-1, 1:-1] = y.reshape(cams, h1, w1, -1)
        cols = self.mix_windows.reshape(cams, -1, self.w_mix.shape[1])  # (2, h*w, 9ch)
        z = np.matmul(cols, self.w_mix)  # (2, h*w, C)
        z += self.b_mix
        relu_(z)
        return z.reshape(-1, z.shape[-1])  # (2*h*w, C)

    def head_crop_tokens(self, heads: np.ndarray) -> np.ndarray:
        """(2, P, K, c, c) uint8 head crops -> (humans, D), as SlotEncoder, of the session's
        humans only, with their slot embeddings."""
        cams, people = heads.shape[0], self.humans
        crop_in, crop_mid = self.crop_in, self.crop_mid
        # crops in (person, camera) order, channels last: one strided, converting copy
        crop_in.reshape(people, cams, *crop_in.shape[1:])[:, :, 1:-1, 1:-1] = heads[
            :, :people
        ].transpose(1, 0, 3, 4, 2)
        first, second = self.crop_windows
        y = first.reshape(-1, self.w_crop1.shape[0]) @ self.w_crop1
        y += self.b_crop1
        crop_mid[:, 1:-1, 1:-1] = relu_(y).reshape(
            people * cams, self.crop_half, self.crop_half, -1
        )
        y = second.reshape(-1, self.w_crop2.shape[0]) @ self.w_crop2
        y += self.b_crop2
        relu_(y)
        tokens = y.reshape(people, -1) @ self.w_crop  # (humans, D): (camera, row, col, ch)
        tokens += self.b_crop
        tokens += self.slot_emb[:people]
        return tokens

    def face_feature_tokens(self, faces: np.ndarray) -> np.ndarray:
        """(P, F) face features -> (humans, D), as FaceEncoder, of the session's humans
        only, with their slot embeddings."""
        people = self.humans
        return (
            gelu(faces[:people] @ self.w_feat1 + self.b_feat1) @ self.w_feat2
            + self.b_feat2[:people]
        )

    def __call__(self, x: ModelInputs) -> dict[str, np.ndarray]:
        """One utterance from its inputs by name (``contract.INPUTS``, one row each, as
        ``StreamingPredictor.inputs`` makes them; what the model does not read is
        unread): video (2, K, H, W) uint8 or (Nv, Dv) (read with frame tokens); text
        (Dt,) float32; timing (4,) float32; the people as head crops (2, P, K, c, c)
        uint8, zero past the session's humans (as ``inputs.decode_frames`` makes them),
        or face features (P, F) (``inputs.face_features``); the transcript's speaker slot
        (absent: -1, unknown), text cues (N_CUES,), named humans (P,) and the cue inputs
        (``model_cues``). Outputs as ``WhomToRespond.forward``'s for this utterance,
        without the batch and time axes, float32: logits (S,), (S,), (R,); features (D,)."""
        video, text, timing = x.get(C.VIDEO), x.get(C.TEXT), x[C.TIMING]
        is_robot, named = bool(x[C.IS_ROBOT]), x.get(C.NAMED)
        speaker = int(x.get(C.KNOWN_SPEAKER, -1))
        people = x.get(C.FACES if self.reads_faces else C.HEADS)
        cues = model_cues(self.cfg, x, self.video_absent) if C.CUES in x else None
        t = self.position
        check_length(t + 1, self.cfg.n_positions, None)
        d = self.d
        x_in = self.x_in  # [timing, cues]
        x_in[: self.n_timing] = timing
        x_in[self.n_timing :] = 0.0 if cues is None else cues
        cues = x_in[self.n_timing :]
        x = x_in @ self.w_in + self.x_base[int(is_robot), speaker + 1]  # (D,)
        flags = self.cue[:, ADDRESS_FLAGS]  # (P, 2): the transcript says h spoke, the turn names h
        flags[:, 0] = 0.0
        if 1 <= speaker <= MAX_HUMANS:
            flags[speaker - 1, 0] = 1.0
        flags[:, 1] = 0.0 if named is None else named
        flagged = bool(flags.any())
        # slot tokens (P, D): from the crops, else the embeddings; with the flags
        if self.has_people and people is not None and self.humans:
            tokens = self.empty_people.copy()
            tokens[: self.humans] = (
                self.face_feature_tokens(people)
                if self.reads_faces
                else self.head_crop_tokens(people)
            )
        elif flagged:
            tokens = self.slot_emb.copy()
        else:
            tokens = None  # the constant slots
        if flagged:
            tokens += flags @ self.w_flags
        slots = self.const_slots if tokens is None else self.ln_s(tokens)
        text_keys = None
        wide = 0.0
        if self.wide:
            wide = self.wide_logit(cues, t)
            if is_robot:
                self.last_robot, self.robot_asked = t, float(cues[CUE_ENDS_WITH_QUESTION])
        if self.text:
            pre = text @ self.w_text1 + self.b_text1
            if self.wide and self.w_text1.shape[1] > d:
                wide += float(pre[d])
                pre = pre[:d]
            out = gelu(pre) @ self.w_text2 + self.b_text2
            x += out[:d]
            text_keys = out[d:]  # (H*D,) when the model has video
        if self.video:
            if self.frame_tokens:
                tokens = video.astype(F32) if not self.cnn else self.video_tokens(video)
                kv = np.concatenate([self.ln_v(tokens @ self.w_video + self.b_video), slots])
            else:
                kv = slots  # (P, D): the people are the video
            q = self.q_keys if text_keys is None else self.q_keys + text_keys.reshape(self.h, 1, d)
            scores = q.reshape(-1, d) @ kv.T  # (H*Q, Nv+P): one product for all heads
            att = softmax(scores).reshape(self.h, -1, kv.shape[0]).sum(1)  # (H, Nv+P)
            x += (att @ kv).reshape(-1) @ self.w_ctx + self.b_ctx
        x = normed(x, self.ln.eps) * self.ln.g + self.wpe_b[t]  # (D,)
        # backbone: GPT-2 blocks over the cached keys and values
        h, dh = self.h, self.dh
        for i, (eps_1, w_qkv, b_qkv, w_proj, b_proj, eps_2, w_fc, b_fc, w_out, b_out) in enumerate(
            self.blocks
        ):
            q, k, v = (normed(x, eps_1) @ w_qkv + b_qkv).reshape(3, h, 1, dh)
            keys, values = self.keys[i, :, : t + 1], self.values[i, :, : t + 1]  # (H, t+1, D/H)
            keys[:, t:] = k
            values[:, t:] = v
            # one query: softmax(q K^T) V, the scale already in q
            y = softmax(q @ keys.transpose(0, 2, 1)) @ values  # (H, 1, D/H)
            x = x + y.reshape(d) @ w_proj + b_proj
            x = x + gelu(normed(x, eps_2) @ w_fc + b_fc) @ w_out + b_out
        self.position = t + 1
        return self.decide(self.ln_f(x), slots, cues, wide)

    def decide(
        self, h: np.ndarray, slots: np.ndarray, cues: np.ndarray, wide: float = 0.0
    ) -> dict[str, np.ndarray]:
        """M_s heads and M_r, as ``WhomToRespond.decide``, on the state h (D,), the
        slot tokens (P, D), the text cues (N_CUES,) and the wide path's logit; the
        spoke / named flags are already in ``self.cue``."""
        d = self.d
        by_h = h @ self.w_h + self.b_h
        i, j, k = self.split_h
        robot, slot_state, state, addr_state = by_h[:i], by_h[i:j], by_h[j:k], by_h[k:]
        by_slot = slots @ self.w_slots  # (P, 2D): slot head's | address MLP's share
        per_human = gelu(by_slot[:, :d] + slot_state) @ self.w_slot2 + self.b_slot2  # (P, 2)
        scene = np.concatenate([robot[None], per_human])  # (S, 2), a new array each step
        scene[self.absent_slots] = NEG
        speaker_logits, listener_logits = scene[:, 0], scene[:, 1]  # (S,) each
        p_speaker = softmax(speaker_logits)
        p_listeners = sigmoid(listener_logits)
        rs, s = state.shape[0], p_speaker.shape[0]
        resp_in = self.resp_in
        resp_in[:rs], resp_in[rs : rs + s], resp_in[rs + s : rs + 2 * s] = (
            state,
            p_speaker,
            p_listeners,
        )
        resp_in[rs + 2 * s :] = cues
        r = gelu(resp_in @ self.w_resp + self.b_resp)  # (D,)
        r0, r1 = r @ self.w_respond + self.b_respond
        r1 += wide
        cue = self.cue  # (P, N_ADDRESS_CUES)
        cue[:, 0], cue[:, 1], cue[:, 2] = p_speaker[1:], p_listeners[0], p_listeners[1:]
        pre = by_slot[:, d:] + addr_state + cue @ self.w_addr_cue
        ab = (gelu(pre) @ self.w_addr2 + self.b_addr2) * self.present_humans  # (P, 2)
        response_logits = ab.reshape(-1) @ self.w_sets + r1  # (R,)
        response_logits[0] = r0
        response_logits[self.impossible] = NEG
        return {
            "speaker_logits": speaker_logits,
            "listener_logits": listener_logits,
            "response_logits": response_logits,
            "scene_feature": h,
            "response_feature": r,
        }
