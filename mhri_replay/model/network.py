"""The whom-to-respond model (Zhu, Miyoshi, Okafuji 2025, section III), top-down.

    utterance n: each human as the faces pass sees them in both cameras (the face
      features of inputs.face_features; or, in the frames variants, frames of both cameras and
      each human's head crops), text, timing, the
      transcript's speaker when it has one, text cues (a '?', the robot named, ...)
      and, in a model trained with audio cues, what the microphone heard (the speech
      fraction of the window, speech in its last 0.5 s, whether there is a microphone)
      -> slot tokens: one a human from its face features (or head crops) of both
         cameras, whether the transcript says h spoke and whether the turn names h
                                                                            (B, T, P, D)
      -> Fusion: text queries cross-attend over the frame and slot tokens (B, T, D)
      -> M_s: a GPT-2-style causal transformer over the utterances          (B, T, D)
              heads, one a slot: human h's speaker and listener logits from
              [slot token h, state]; the robot's from the state
      -> M_r: response decision from the state, the slot tokens and M_s's speaker and
              listener distributions (kept differentiable): "respond at all" from the
              state, the distributions and the text cues, and for each human an
              "address h" score from [slot token h, state, P(speaker = h), P(listener:
              robot), P(listener: h), the transcript says h spoke, the turn names h]; a
              set of humans scores the sum over its members' and non-members' terms

A log whose video is a placeholder (``video_absent``) adds nothing through the video
paths: the model then decides from the words, the timing and who spoke, and is told so.

A model trained with ``wide`` also has a linear path from the text features, the
cues and the turn context (``TURN_CONTEXT``: what the session says before the turn)
straight to the "respond at all" logit, beside the transformer: on a few hundred real
turns it learns what a logistic regression on the same inputs learns.

Causal: the outputs at utterance n depend on utterances 1..n only. ``forward`` over a
whole session is the oracle; streaming runs the folded numpy step of
``model/streaming.py``, which reads the layout constants of ``model/config.py``
(re-exported here: the cue columns, the per-human address cues and their flags, the
inputs of the wide path) and is tied to ``forward`` by tests/model/test_model.py and
tests/inputs/test_one_path.py. Shapes: B sessions, T utterances, S = 5 slots (robot +
4 humans), P = 4 humans,
R response classes, K frames a camera, Nv video tokens an utterance, D = d_model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS, response_classes
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.contract import ModelInputs, check_length
from mhri_replay.inputs.session import CAMERAS, N_CUES, N_PERSON_FEATURES, N_TIMING
from mhri_replay.model.config import (
    ADDRESS_CUES,
    ADDRESS_FLAGS,
    CUE_ENDS_WITH_QUESTION,
    N_ADDRESS_CUES,
    N_TURN_CONTEXT,
    NEG,
    TURN_CONTEXT,
    TURNS_SINCE_CLIP,
    ModelConfig,
    cnn_grid,
)

__all__ = [
    "ADDRESS_CUES",
    "ADDRESS_FLAGS",
    "CUE_ENDS_WITH_QUESTION",
    "N_ADDRESS_CUES",
    "N_TURN_CONTEXT",
    "NEG",
    "TURNS_SINCE_CLIP",
    "TURN_CONTEXT",
    "ModelConfig",
    "FaceEncoder",
    "HeadCropEncoder",
    "SmallCNN",
    "UtteranceContext",
    "WhomToRespond",
    "cnn_grid",
    "turn_context",
]


@dataclass
class UtteranceContext:
    """What a log says of its utterances beyond video, text and timing, from a batch's
    inputs (``contract.ModelInputs``): the transcript's speaker slot (B, T) int64, -1
    unknown; text cues (B, T, N_CUES) and the named human slots (B, T, P) float 0/1;
    whether the video is a placeholder (B,) bool; the inputs that join the cue vector
    (``contract.cue_inputs``: the audio cues, the mouth motion; absent: zeros)."""

    speaker: torch.Tensor
    cues: torch.Tensor
    named: torch.Tensor
    video_absent: torch.Tensor
    extra: dict[str, torch.Tensor] = field(default_factory=dict)

    @classmethod
    def of(cls, x: Mapping[str, torch.Tensor]) -> UtteranceContext:
        """The context of batched inputs; what they lack is unknown (the transcript's
        speaker -1, no cues, no names, video seen)."""
        b, t = x[C.TIMING].shape[:2]
        d = x[C.TIMING].device
        speaker = x.get(C.KNOWN_SPEAKER)
        cues, named, absent = x.get(C.CUES), x.get(C.NAMED), x.get(C.VIDEO_ABSENT)
        return cls(
            torch.full((b, t), -1, dtype=torch.long, device=d)
            if speaker is None
            else speaker.long(),
            torch.zeros(b, t, N_CUES, device=d) if cues is None else cues.float(),
            torch.zeros(b, t, MAX_HUMANS, device=d) if named is None else named.float(),
            torch.zeros(b, dtype=torch.bool, device=d) if absent is None else absent.bool(),
            {
                i.name: x[i.name].float()
                for i in C.INPUTS.values()
                if i.cue and x.get(i.name) is not None
            },
        )

    def model_cues(self, cfg: ModelConfig) -> torch.Tensor:
        """(B, T, cfg.n_cues): the text cues, then the cue inputs the model reads
        (``contract.cue_inputs``; none of what the cameras see from a placeholder video)."""
        parts = [self.cues]
        for item in C.cue_inputs(cfg):
            extra = self.extra.get(item.name)
            part = (
                extra
                if extra is not None
                else self.cues.new_zeros(*self.cues.shape[:-1], item.size)
            )
            if item.seen:
                part = part * (~self.video_absent).float()[:, None, None]
            parts.append(part)
        return torch.cat(parts, -1) if len(parts) > 1 else self.cues


# -- video tokens, slot tokens and fusion ------------------------------------------------------


class SmallCNN(nn.Module):
    """(N, 2, K, H, W) uint8 -> (N, 2*h*w, C) tokens; 64x48 frames give an 8x6 grid of
    tokens a camera (``cnn_grid``). The cameras' views differ, so each has its own
    filters: grouped convolutions run both in one call, which with ReLU and a patch stem
    keeps a streaming step near 0.3 ms on one CPU thread."""

    def __init__(self, frames_per_camera: int, channels: int = 32, n_cameras: int = len(CAMERAS)):
        super().__init__()
        c, g = n_cameras, n_cameras
        self.n_cameras = n_cameras
        self.net = nn.Sequential(
            nn.Conv2d(c * frames_per_camera, c * 24, 4, 4, groups=g),
            nn.ReLU(),
            nn.Conv2d(c * 24, c * channels, 3, 2, 1, groups=g),
            nn.ReLU(),
        )

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        n = frames.shape[0]
        x = frames.flatten(1, 2).float() / 127.5 - 1.0  # (N, 2K, H, W) in [-1, 1]
        y = self.net(x.contiguous(memory_format=torch.channels_last))  # (N, 2C, h, w)
        y = y.view(n, self.n_cameras, -1, y.shape[-2] * y.shape[-1])  # (N, 2, C, h*w)
        return y.transpose(2, 3).flatten(1, 2)  # (N, 2*h*w, C)


def turn_context(is_robot: torch.Tensor, cues: torch.Tensor) -> torch.Tensor:
    """(B, T, N_TURN_CONTEXT) ``TURN_CONTEXT`` of each utterance from is_robot (B, T) and
    the text cues (B, T, >= N_CUES) of the utterances before it; the streaming step keeps
    the same three numbers as it goes (``StreamingStep.turn_context``)."""
    b, t = is_robot.shape
    idx = torch.arange(t, device=is_robot.device).expand(b, t)
    robot_at = torch.where(is_robot.bool(), idx, torch.full_like(idx, -1))
    last = robot_at.cummax(1).values  # (B, T) the robot's last turn up to t
    before = torch.cat([last.new_full((b, 1), -1), last[:, :-1]], 1)  # strictly before t
    spoke = before >= 0
    since = torch.where(spoke, idx - before, torch.full_like(idx, TURNS_SINCE_CLIP))
    asked = cues[..., CUE_ENDS_WITH_QUESTION].gather(1, before.clamp_min(0)) * spoke
    return torch.stack(
        [
            ((before == idx - 1) & spoke).float(),
            since.clamp_max(TURNS_SINCE_CLIP).float() / TURNS_SINCE_CLIP,
            asked.float(),
        ],
        -1,
    )


# -- slot tokens and fusion ----------------------------------------------------------------


class HeadCropEncoder(nn.Module):
    """(N, 2, P, K, c, c) uint8 head crops -> (N, P, D) one token a human. Two stride-2
    convolutions over the K stacked frames keep the crop's layout (a head turned to the
    robot and one turned away differ in where the face is, which an average over the crop
    would lose); the two cameras' maps are flattened together into the token."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        ch, side = 16, (cfg.frames.head_crop + 3) // 4  # two stride-2 convolutions: ceil(c / 4)
        self.net = nn.Sequential(
            nn.Conv2d(cfg.frames.frames_per_camera, ch, 3, 2, 1),
            nn.ReLU(),
            nn.Conv2d(ch, ch, 3, 2, 1),
            nn.ReLU(),
        )
        self.proj = nn.Linear(2 * ch * side * side, cfg.d_model)

    def forward(self, heads: torch.Tensor) -> torch.Tensor:
        n, cams, people = heads.shape[:3]
        x = heads.transpose(1, 2).flatten(0, 2).float() / 127.5 - 1.0  # (N*P*2, K, c, c)
        y = self.net(x).view(n, people, -1)  # (N, P, 2*ch*c/4*c/4)
        return self.proj(y)  # (N, P, D)


class FaceEncoder(nn.Module):
    """(N, P, N_PERSON_FEATURES) face features (``inputs.face_features``) -> (N, P, D) one token a
    human: what a face detector and tracker see of them in both cameras."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(N_PERSON_FEATURES, cfg.d_model),
            nn.GELU(),
            nn.Linear(cfg.d_model, cfg.d_model),
        )

    def forward(self, faces: torch.Tensor) -> torch.Tensor:
        return self.net(faces.float())


class Fusion(nn.Module):
    """One vector per utterance from its timing, the robot's own turn, the transcript's
    speaker, the cues and the text, plus what learned queries (with the text) cross-attend
    to in the video tokens and the humans' tokens; and one token a human: its slot, the
    transcript's flags (it spoke, the turn names it) and the people encoder (``people``:
    the face features of the faces pass, ``FaceEncoder``, or the head crops,
    ``HeadCropEncoder``)."""

    # the people encoder's name in the model files written before it was ``people``
    OLD_NAMES = {"faces.": "people."}

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        for key in [k for k in state_dict if k.startswith(prefix)]:
            for old, new in self.OLD_NAMES.items():
                if key.startswith(prefix + old):
                    state_dict[prefix + new + key[len(prefix + old) :]] = state_dict.pop(key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.cfg = cfg
        self.slot_emb = nn.Parameter(torch.randn(MAX_HUMANS, d) * 0.02)
        self.ln_s = nn.LayerNorm(d)
        self.people: nn.Module | None = None
        if cfg.use_video and cfg.people == "faces":
            self.people = FaceEncoder(cfg)
        elif cfg.use_video and cfg.frames.head_crop:
            self.people = HeadCropEncoder(cfg)
        if cfg.use_video:
            self.cnn = (
                SmallCNN(cfg.frames.frames_per_camera, cfg.video_dim)
                if cfg.video == "cnn"
                else None
            )
            if cfg.video != "none":
                self.video_proj = nn.Linear(cfg.video_dim, d)
                self.video_pos = nn.Parameter(torch.zeros(cfg.video_tokens, d))
            self.queries = nn.Parameter(torch.randn(cfg.n_queries, d) * 0.02)
            self.q_proj = nn.Linear(d, d)
            self.kv_proj = nn.Linear(d, 2 * d)
            self.out_proj = nn.Linear(d, d)
            self.ln_v = nn.LayerNorm(d)
        if cfg.use_text:
            self.text_proj = nn.Sequential(nn.Linear(cfg.text_dim, d), nn.GELU(), nn.Linear(d, d))
        self.timing_proj = nn.Linear(N_TIMING, d)
        self.robot_turn = nn.Embedding(2, d)  # the robot knows its own turns
        self.speaker_emb = nn.Embedding(N_SLOTS + 1, d)  # 0: unknown, 1 + slot: the transcript's
        self.cue_proj = nn.Linear(cfg.n_cues, d)
        self.video_absent_emb = nn.Embedding(2, d)
        self.slot_spoke = nn.Parameter(torch.randn(d) * 0.02)  # the transcript says h spoke
        self.slot_named = nn.Parameter(torch.randn(d) * 0.02)  # the turn names h
        self.ln = nn.LayerNorm(d)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(
        self, inputs: ModelInputs, c: UtteranceContext
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The utterance vectors (B, T, D) and the slot tokens (B, T, P, D) of batched
        inputs (``WhomToRespond.forward``) and their context."""
        timing, is_robot, text = inputs[C.TIMING], inputs[C.IS_ROBOT], inputs.get(C.TEXT)
        people = inputs.get(C.FACES if self.cfg.people == "faces" else C.HEADS)
        b, t = timing.shape[:2]
        seen = (~c.video_absent).float()[:, None, None]  # (B, 1, 1) 0: the video is a placeholder
        x = (
            self.timing_proj(timing)
            + self.robot_turn(is_robot.long())
            + self.speaker_emb(c.speaker + 1)
            + self.cue_proj(c.model_cues(self.cfg))
            + self.video_absent_emb(c.video_absent.long())[:, None]
        )  # (B, T, D)
        humans = torch.arange(1, MAX_HUMANS + 1, device=timing.device)
        spoke = (c.speaker[..., None] == humans).float()  # (B, T, P)
        flags = spoke[..., None] * self.slot_spoke + c.named[..., None] * self.slot_named
        slots = self.slot_emb.expand(b * t, -1, -1) + flags.flatten(0, 1)  # (B*T, P, D)
        if self.people is not None and people is not None:
            tokens = self.people(people.flatten(0, 1)).view(b, t, MAX_HUMANS, -1)  # (B, T, P, D)
            slots = slots + (tokens * seen[..., None]).flatten(0, 1)
        slots = self.ln_s(slots)
        q_text = self.text_proj(text) if self.cfg.use_text else None  # (B, T, D)
        if q_text is not None:
            x = x + q_text
        if self.cfg.use_video:
            kv = slots  # (B*T, P, D): the people alone without frame tokens
            if self.cfg.video != "none":
                flat = inputs[C.VIDEO].flatten(
                    0, 1
                )  # (B*T, 2, K, H, W) frames or (B*T, Nv, Dv) features
                tokens = self.cnn(flat) if self.cnn is not None else flat.float()  # (B*T, Nv, Cv)
                kv = self.ln_v(self.video_proj(tokens) + self.video_pos)  # (B*T, Nv, D)
                kv = torch.cat([kv, slots], 1)  # (B*T, Nv+P, D)
            q = self.queries.expand(b * t, -1, -1)  # (B*T, Q, D)
            if q_text is not None:
                q = q + q_text.reshape(b * t, 1, -1)
            x = x + self.cross_attend(q, kv).mean(1).view(b, t, -1) * seen
        slots = self.drop(slots).view(b, t, MAX_HUMANS, -1)  # (B, T, P, D)
        return self.drop(self.ln(x)), slots

    def cross_attend(self, q: torch.Tensor, kv: torch.Tensor) -> torch.Tensor:
        """Multi-head attention of queries (N, Q, D) over key/value tokens (N, Nk, D): the
        video tokens and the humans' tokens (the humans' alone without frame tokens)."""
        n, nq, d = q.shape
        h = self.cfg.n_head
        q = self.q_proj(q).view(n, nq, h, d // h).transpose(1, 2)  # (N, H, Q, D/H)
        k, v = self.kv_proj(kv).view(n, -1, 2, h, d // h).permute(2, 0, 3, 1, 4)  # (N, H, Nv, D/H)
        y = F.scaled_dot_product_attention(
            q, k, v, dropout_p=self.cfg.dropout if self.training else 0.0
        )  # (N, H, Q, D/H)
        return self.out_proj(y.transpose(1, 2).reshape(n, nq, d))  # (N, Q, D)


# -- M_s backbone: GPT-2-style causal blocks ----------------------------------------------------


class CausalSelfAttention(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.n_head = cfg.n_head
        self.qkv = nn.Linear(cfg.d_model, 3 * cfg.d_model)
        self.proj = nn.Linear(cfg.d_model, cfg.d_model)
        self.dropout = cfg.dropout
        self.resid_drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        q, k, v = self.qkv(x).split(d, dim=2)  # each (B, T, D)
        q, k, v = (
            z.view(b, t, self.n_head, d // self.n_head).transpose(1, 2) for z in (q, k, v)
        )  # (B, H, T, D/H)
        if t == 1:
            y = F.scaled_dot_product_attention(q, k, v)
        else:
            mask = torch.ones(t, t, dtype=torch.bool, device=x.device).tril(0)  # (T, T)
            y = F.scaled_dot_product_attention(
                q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0.0
            )
        y = y.transpose(1, 2).reshape(b, t, d)  # (B, T, D)
        return self.resid_drop(self.proj(y))


class Block(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.ln_1 = nn.LayerNorm(cfg.d_model)
        self.attn = CausalSelfAttention(cfg)
        self.ln_2 = nn.LayerNorm(cfg.d_model)
        self.mlp = nn.Sequential(
            nn.Linear(cfg.d_model, 4 * cfg.d_model),
            nn.GELU(),
            nn.Linear(4 * cfg.d_model, cfg.d_model),
            nn.Dropout(cfg.dropout),
        )

    def forward(self, x):
        x = x + self.attn(self.ln_1(x))
        return x + self.mlp(self.ln_2(x))


# -- the whole model ------------------------------------------------------------------------


class WhomToRespond(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.fusion = Fusion(cfg)
        self.wpe = nn.Embedding(cfg.n_positions, d)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.n_layer))
        self.ln_f = nn.LayerNorm(d)
        # M_s heads: the robot's from the state, human h's from [slot token h, state]
        self.robot_head = nn.Linear(d, 2)  # speaker logit | listener logit
        self.slot_head = nn.Sequential(nn.Linear(2 * d, d), nn.GELU(), nn.Linear(d, 2))
        # M_r: "respond at all" from the narrow state, the distributions and the text cues;
        # "address h" from [slot token h, narrow state, the N_ADDRESS_CUES of h]. The cues
        # go straight in: through the narrow state a few hundred turns do not teach them
        rs = cfg.response_state
        self.response_state = nn.Linear(d, rs)
        self.response_mlp = nn.Sequential(nn.Linear(rs + 2 * N_SLOTS + cfg.n_cues, d), nn.GELU())
        self.response_drop = nn.Dropout(cfg.dropout)
        self.respond_head = nn.Linear(d, 2)  # r0 ("none") | r1 (some set)
        self.address_mlp = nn.Sequential(
            nn.Linear(d + rs + N_ADDRESS_CUES, d), nn.GELU(), nn.Linear(d, 2)
        )
        # the wide path: [text features, cues, turn context] -> "respond at all"
        self.wide = nn.Linear(cfg.n_wide, 1) if cfg.wide else None
        humans = cfg.n_responses.bit_length() - 1
        member = torch.zeros(cfg.n_responses, MAX_HUMANS)  # (R, P) 1: human in the class
        for k, c in enumerate(response_classes(humans)):
            member[k, [s - 1 for s in c]] = 1.0
        self.register_buffer("member", member, persistent=False)
        self.apply(self._init)

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, std=0.02)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Embedding):
            nn.init.normal_(m.weight, std=0.02)
        elif isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            nn.init.zeros_(m.bias)

    def decide(
        self,
        h: torch.Tensor,
        slots: torch.Tensor,
        slot_mask: torch.Tensor,
        class_mask: torch.Tensor,
        context: UtteranceContext | None = None,
        wide_in: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """M_s heads and M_r on the backbone's states h (B, T, D) and the slot tokens
        (B, T, P, D); ``wide_in`` (B, T, n_wide) the wide path's inputs (``wide_inputs``)."""
        b, t, d = h.shape
        hs = h[:, :, None].expand(-1, -1, MAX_HUMANS, -1)  # (B, T, P, D)
        per_human = self.slot_head(torch.cat([slots, hs], -1))  # (B, T, P, 2)
        scene = torch.cat([self.robot_head(h)[:, :, None], per_human], 2)  # (B, T, S, 2)
        scene = scene.masked_fill(~slot_mask[:, None, :, None], NEG)
        speaker_logits, listener_logits = scene.unbind(-1)  # (B, T, S) each
        p_speaker = speaker_logits.softmax(-1)  # (B, T, S)
        p_listeners = torch.sigmoid(listener_logits)  # (B, T, S), 0 for absent slots
        state = self.response_state(self.response_drop(h))  # (B, T, rs)
        c = (
            context
            if context is not None
            else UtteranceContext.of({C.TIMING: h.new_zeros(b, t, N_TIMING)})
        )
        r = self.response_mlp(
            torch.cat([state, p_speaker, p_listeners, c.model_cues(self.cfg)], -1)
        )  # (B, T, D)
        r0, r1 = self.respond_head(self.response_drop(r)).unbind(-1)  # (B, T) each
        if self.wide is not None and wide_in is not None:
            r1 = r1 + self.wide(wide_in)[..., 0]
        humans = torch.arange(1, MAX_HUMANS + 1, device=h.device)
        cue = torch.stack(
            [
                p_speaker[..., 1:],
                p_listeners[..., :1].expand(-1, -1, MAX_HUMANS),
                p_listeners[..., 1:],
                (c.speaker[..., None] == humans).float(),
                c.named,
            ],
            -1,
        )  # (B, T, P, N_ADDRESS_CUES): ADDRESS_CUES
        rs = state[:, :, None].expand(-1, -1, MAX_HUMANS, -1)  # (B, T, P, rs)
        ab = self.address_mlp(torch.cat([slots, rs, cue], -1))  # (B, T, P, 2)
        ab = ab * slot_mask[:, None, 1:, None]  # absent humans add nothing
        a, not_a = ab.unbind(-1)  # (B, T, P): h addressed | h not addressed
        sets = r1[..., None] + a @ self.member.T + not_a @ (1 - self.member).T  # (B, T, R)
        response_logits = torch.cat([r0[..., None], sets[..., 1:]], -1)  # (B, T, R)
        response_logits = response_logits.masked_fill(~class_mask[:, None, :], NEG)
        return {
            "speaker_logits": speaker_logits,
            "listener_logits": listener_logits,
            "response_logits": response_logits,
            "scene_feature": h,
            "response_feature": r,
        }

    def backbone(self, x: torch.Tensor) -> torch.Tensor:
        t = x.shape[1]
        check_length(t, self.cfg.n_positions, None)
        x = x + self.wpe(torch.arange(t, device=x.device))  # (B, T, D)
        for block in self.blocks:
            x = block(x)
        return self.ln_f(x)  # (B, T, D)

    def forward(
        self,
        x: ModelInputs,
        slot_mask: torch.Tensor,
        class_mask: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """A whole batch of sessions, causally. ``x``: the inputs by name
        (``contract.INPUTS``, each (B, T, *its shape), the per-session ones (B,)): video
        (B, T, 2, K, H, W) uint8 or (B, T, Nv, Dv); text (B, T, Dt); timing (B, T, 4);
        is_robot (B, T); the people as head crops (B, T, 2, P, K, c, c) uint8
        (``people="crops"``) or face features (B, T, P, N_PERSON_FEATURES)
        (``people="faces"``); the context (``UtteranceContext.of``: what is absent is
        unknown). slot_mask (B, S) bool; class_mask (B, R) bool."""
        c = UtteranceContext.of(x)
        fused, slots = self.fusion(x, c)
        h = self.backbone(fused)
        return self.decide(h, slots, slot_mask, class_mask, c, self.wide_inputs(x, c))

    def wide_inputs(
        self,
        x: ModelInputs,
        context: UtteranceContext | None = None,
    ) -> torch.Tensor | None:
        """(B, T, n_wide) [text features (with ``wide_text``), cues, turn context] of
        batched inputs, or None without the wide path. The turn context comes from the
        whole session so far (the streaming step keeps it as it goes:
        ``StreamingStep.turn_context``)."""
        if self.wide is None:
            return None
        c = context if context is not None else UtteranceContext.of(x)
        cues = c.model_cues(self.cfg)
        parts = [x[C.TEXT].float()] if self.cfg.use_text and self.cfg.wide_text else []
        return torch.cat([*parts, cues, turn_context(x[C.IS_ROBOT], cues)], -1)
