"""The model's streaming step, folded: one utterance of one session at a time.

``WhomToRespond.step`` runs the modules of ``model.py`` as training does, batched,
through about 150 small torch ops; at d_model 64 nearly all of a decision's time is
per-op dispatch. ``StreamingStep`` computes the same outputs for B = 1, T = 1 (eval
mode: no dropout) from constants folded once from the trained weights:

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
- the backbone's keys and values go into buffers allocated once a session (no
  concatenation a step), and the attention scale is folded into the queries; the
  timing projection, the robot-turn embedding and the biases are summed once;
  every linear map that reads the same vector is one matrix
  (the state's robot head, slot-head half and narrow response state; the slot
  tokens' two heads); the masks are precomputed for the session, and so are the slot
  tokens past its humans (their crops are always empty).

The outputs equal ``forward`` over the whole session up to float rounding
(tests/test_model.py); ``bench/bench_model.py`` times both steps in the same run.
Shapes: S = 5 slots, P = 4 humans, R response classes, K frames a camera, Nv video
tokens, D = d_model, H heads, Q queries.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .errors import ModelError
from .features import patches, windows3x3
from .model import NEG, WhomToRespond
from .vocabulary import MAX_HUMANS


def _windows_weight(w: torch.Tensor) -> torch.Tensor:
    """A 3x3 convolution's weight (out, in, 3, 3) as (9*in, out) for ``windows3x3``."""
    return w.detach().permute(2, 3, 1, 0).reshape(-1, w.shape[0]).contiguous()


def _lin(layer: torch.nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
    """(in, out) weight, ready for ``x @ w``, and the bias."""
    return layer.weight.detach().T.contiguous(), layer.bias.detach().clone()


class StreamingStep:
    """A session's decisions, one utterance a call; holds the session's key/value cache."""

    @torch.no_grad()
    def __init__(self, model: WhomToRespond, slot_mask: torch.Tensor, class_mask: torch.Tensor,
                 video_absent: bool = False):
        cfg = model.cfg
        f = model.fusion
        d, h = cfg.d_model, cfg.n_head
        self.cfg, self.d, self.h, self.dh = cfg, d, h, d // h
        self.position = 0
        # -- fusion: timing, robot turn, text ------------------------------------------
        self.w_timing, b_timing = _lin(f.timing_proj)  # (4, D), (D,)
        # (2, D): robot spoke or not, with the session's constant placeholder-video embedding
        self.turn = (f.robot_turn.weight.detach() + b_timing
                     + f.video_absent_emb.weight.detach()[int(video_absent)])
        self.speaker_emb = f.speaker_emb.weight.detach()  # (S + 1, D): 0 unknown, 1 + slot
        self.w_cue, b_cue = _lin(f.cue_proj)  # (N_CUES, D)
        self.speaker_emb = self.speaker_emb + b_cue
        self.slot_spoke, self.slot_named = f.slot_spoke.detach(), f.slot_named.detach()  # (D,)
        self.ln = f.ln
        # A placeholder video adds nothing through the frames and the head crops.
        self.video = cfg.use_video and not video_absent
        self.text = cfg.use_text
        if cfg.use_text:
            self.w_text1, self.b_text1 = _lin(f.text_proj[0])  # (Dt, D), (D,)
            w2, b2 = _lin(f.text_proj[2])  # (D, D), (D,)
        if cfg.use_video:
            self._fold_video(model, w2 if cfg.use_text else None, b2 if cfg.use_text else None)
        elif cfg.use_text:
            self.w_text2, self.b_text2 = w2, b2
        # -- slot tokens: embeddings, and the head-crop encoder -----------------------
        self.faces = f.faces if not video_absent else None
        if self.faces is not None:
            c1, c2 = f.faces.net[0], f.faces.net[2]
            # conv(x / 127.5 - 1, zero padding) = conv_{w / 127.5}(x, padding 127.5) - sum(w)
            w1 = c1.weight.detach()
            self.w_face1 = _windows_weight(w1 / 127.5)  # (9K, ch)
            self.b_face1 = c1.bias.detach() - w1.sum((1, 2, 3))
            self.w_face2, self.b_face2 = _windows_weight(c2.weight), c2.bias.detach()  # (9ch, ch)
            self.w_face, self.b_face = _lin(f.faces.proj)  # (2*ch*s*s, D)
            crop, k, ch = cfg.frames.head_crop, cfg.frames.frames_per_camera, c1.out_channels
            self.half, self.quarter = (crop + 1) // 2, (crop + 3) // 4  # after each convolution
            n = 2 * MAX_HUMANS
            # Padded channels-last inputs of the two convolutions, borders set once.
            self.face_in = torch.full((n, crop + 2, crop + 2, k), 127.5)
            self.face_mid = torch.zeros(n, self.half + 2, self.half + 2, ch)
        self.slot_emb = f.slot_emb.detach()  # (P, D)
        self.ln_s = f.ln_s
        self.const_slots = f.ln_s(self.slot_emb) if self.faces is None else None  # (P, D)
        # The slots past the session's humans always see empty (zero) crops.
        self.humans = int(slot_mask[1:].sum())
        if self.faces is not None:
            crop, k = cfg.frames.head_crop, cfg.frames.frames_per_camera
            zeros = torch.zeros(1, 2, MAX_HUMANS, k, crop, crop, dtype=torch.uint8)
            self.empty_slots = f.ln_s(f.faces(zeros)[0] + self.slot_emb)  # (P, D)
        # -- backbone ----------------------------------------------------------------
        self.wpe = model.wpe.weight.detach()  # (n_positions, D)
        self.blocks = []
        for b in model.blocks:
            w_qkv, b_qkv = _lin(b.attn.qkv)  # (D, 3D): the attention scale folded into q
            w_qkv[:, :d] /= math.sqrt(self.dh)
            b_qkv[:d] /= math.sqrt(self.dh)
            self.blocks.append((b.ln_1, w_qkv, b_qkv, *_lin(b.attn.proj), b.ln_2,
                                *_lin(b.mlp[0]), *_lin(b.mlp[2])))
        n = cfg.n_positions
        self.keys = torch.zeros(cfg.n_layer, h, n, self.dh)  # (L, H, n_positions, D/H)
        self.values = torch.zeros_like(self.keys)
        self.ln_f = model.ln_f
        # -- heads -------------------------------------------------------------------
        rs = cfg.response_state
        w_robot, b_robot = _lin(model.robot_head)  # (D, 2)
        w_slot1, b_slot1 = _lin(model.slot_head[0])  # (2D, D): [slot token, state]
        w_state, b_state = _lin(model.response_state)  # (D, rs)
        # Everything that reads the state h: robot head | slot head's state half | state.
        self.w_h = torch.cat([w_robot, w_slot1[d:], w_state], 1)  # (D, 2 + D + rs)
        self.b_h = torch.cat([b_robot, b_slot1, b_state])
        self.split_h = (2, d, rs)
        w_addr1, b_addr1 = _lin(model.address_mlp[0])  # (D + rs + 3, D): [slot, state, cue]
        # Everything that reads a slot token: slot head's slot half | address MLP's.
        self.w_slots = torch.cat([w_slot1[:d], w_addr1[:d]], 1)  # (D, 2D)
        self.w_addr_state, self.w_addr_cue = w_addr1[d:d + rs], w_addr1[d + rs:]  # (rs, D), (3, D)
        self.b_addr1 = b_addr1
        self.w_slot2, self.b_slot2 = _lin(model.slot_head[2])  # (D, 2)
        self.w_addr2, self.b_addr2 = _lin(model.address_mlp[2])  # (D, 2)
        self.w_resp, self.b_resp = _lin(model.response_mlp[0])  # (rs + 2S, D)
        self.w_respond, self.b_respond = _lin(model.respond_head)  # (D, 2)
        member = model.member  # (R, P)
        # sets = a @ member.T + not_a @ (1 - member).T, with [a, not_a] interleaved (P, 2)
        self.w_sets = torch.stack([member.T, (1 - member).T], 1).reshape(2 * MAX_HUMANS, -1)
        self.absent_slots = ~slot_mask  # (S,)
        self.present_humans = slot_mask[1:, None].float()  # (P, 1)
        self.impossible = ~class_mask  # (R,)

    def _fold_video(self, model: WhomToRespond, w_text2: torch.Tensor | None,
                    b_text2: torch.Tensor | None) -> None:
        f = model.fusion
        d, h, dh = self.d, self.h, self.dh
        self.cnn = f.cnn
        if f.cnn is not None:
            stem, conv2 = f.cnn.net[0], f.cnn.net[2]
            cams = f.cnn.n_cameras
            w = stem.weight.detach()  # (cams*ch, K, 4, 4), one group a camera
            # conv(x / 127.5 - 1) = conv_{w / 127.5}(x) - sum(w): the stem has no padding
            self.w_stem = (w / 127.5).reshape(cams, -1, w[0].numel()).transpose(1, 2)  # (2, 16K, ch)
            self.b_stem = (stem.bias.detach() - w.sum((1, 2, 3))).reshape(cams, 1, -1)
            w2 = conv2.weight.detach()  # (cams*C, ch, 3, 3)
            self.w_mix = _windows_weight(w2).reshape(-1, cams, w2.shape[0] // cams
                                                     ).transpose(0, 1).contiguous()  # (2, 9ch, C)
            self.b_mix = conv2.bias.detach().reshape(cams, 1, -1)
            self.grid = (model.cfg.frames.height // 4, model.cfg.frames.width // 4)
            self.mix_in = torch.zeros(cams, self.grid[0] + 2, self.grid[1] + 2,
                                      stem.out_channels // cams)  # padded, channels last
        self.w_video, b_video = _lin(f.video_proj)  # (Cv, D)
        self.b_video = b_video + f.video_pos.detach()  # (Nv, D)
        self.ln_v = f.ln_v
        scale = 1.0 / math.sqrt(dh)
        wq, bq = f.q_proj.weight.detach(), f.q_proj.bias.detach()  # (D, D): out x in
        wk = f.kv_proj.weight.detach()[:d].reshape(h, dh, d)  # (H, D/H, D)
        wv, bv = f.kv_proj.weight.detach()[d:], f.kv_proj.bias.detach()[d:]
        wo, bo = f.out_proj.weight.detach(), f.out_proj.bias.detach()
        # Query q (D) of head h scores token t by q_h . (W_k,h t): the query, projected
        # onto the keys, is q_h @ W_k,h = (W_q x + b_q)_h @ W_k,h.
        onto_keys = torch.einsum("hie,hid->hed", wq.reshape(h, dh, d), wk) * scale  # (H, D, D)
        q0 = f.queries.detach() @ wq.T + bq  # (Q, D)
        self.q_keys = torch.einsum("qhi,hid->hqd", q0.reshape(-1, h, dh), wk) * scale  # (H, Q, D)
        # The text's share, the same for every query: (W_q q_text)_h @ W_k,h.
        text_keys = onto_keys.permute(1, 0, 2).reshape(d, h * d)  # (D, H*D)
        # The output of head h is W_o[:, h] (W_v,h ctx_h + b_v,h): one (H*D, D) matrix.
        self.w_ctx = torch.einsum("ehi,hid->hde", wo.reshape(d, h, dh),
                                  wv.reshape(h, dh, d)).reshape(h * d, d)  # (H*D, D)
        self.b_ctx = wo @ bv + bo  # (D,)
        if w_text2 is not None:
            # The text MLP's last layer gives q_text (D) and its query share (H*D) at once.
            self.w_text2 = torch.cat([w_text2, w_text2 @ text_keys], 1)  # (D, D + H*D)
            self.b_text2 = torch.cat([b_text2, b_text2 @ text_keys])

    def video_tokens(self, video: torch.Tensor) -> torch.Tensor:
        """(2, K, H, W) uint8 frames -> (Nv, C) tokens, as SmallCNN: its 4x4 stride-4 stem
        on pixel patches, its 3x3 stride-2 convolution on gathered windows."""
        cams = video.shape[0]
        (h1, w1), mix_in = self.grid, self.mix_in
        x = patches(video, 4).float().view(cams, h1 * w1, -1)  # (2, h1*w1, 16K) pixel values
        y = torch.baddbmm(self.b_stem, x, self.w_stem).relu_()  # (2, h1*w1, ch)
        mix_in[:, 1:-1, 1:-1] = y.view(cams, h1, w1, -1)
        cols = windows3x3(mix_in)  # (2, h, w, 9ch)
        z = torch.baddbmm(self.b_mix, cols.view(cams, -1, cols.shape[-1]), self.w_mix).relu_()
        return z.view(-1, z.shape[-1])  # (2*h*w, C)

    def slot_tokens(self, heads: torch.Tensor, flags: torch.Tensor | None) -> torch.Tensor:
        """(2, P, K, c, c) uint8 head crops -> (P, D) tokens, as SlotEncoder + slot
        embedding (+ the spoke / named flags (P, D), zero past the session's humans) +
        layer norm."""
        cams, people = heads.shape[0], self.humans  # the session's humans only
        face_in, face_mid = self.face_in[:cams * people], self.face_mid[:cams * people]
        # crops in (person, camera) order, channels last: one strided, converting copy
        face_in.view(people, cams, *face_in.shape[1:])[:, :, 1:-1, 1:-1] = \
            heads[:, :people].permute(1, 0, 3, 4, 2)
        y = torch.addmm(self.b_face1, windows3x3(face_in).flatten(0, 2), self.w_face1).relu_()
        face_mid[:, 1:-1, 1:-1] = y.view(people * cams, self.half, self.half, -1)
        y = torch.addmm(self.b_face2, windows3x3(face_mid).flatten(0, 2), self.w_face2).relu_()
        q = self.quarter
        y = y.view(people, cams, q, q, -1).permute(0, 1, 4, 2, 3)  # (P, 2, ch, s, s)
        tokens = torch.addmm(self.b_face, y.reshape(people, -1), self.w_face)  # (humans, D)
        tokens = tokens + self.slot_emb[:people]
        if flags is not None:
            tokens = tokens + flags[:people]
        return torch.cat([self.ln_s(tokens), self.empty_slots[people:]])

    @torch.inference_mode()
    def __call__(self, video: torch.Tensor, text: torch.Tensor, timing: torch.Tensor,
                 is_robot: bool, heads: torch.Tensor | None, speaker: int = -1,
                 cues: torch.Tensor | None = None, named: torch.Tensor | None = None,
                 ) -> dict[str, torch.Tensor]:
        """One utterance: video (2, K, H, W) uint8 or (Nv, Dv); text (Dt,) float; timing
        (4,) float; heads (2, P, K, c, c) uint8, zero past the session's humans (as
        ``inputs.decode_frames`` makes them); the transcript's speaker slot (-1 unknown),
        text cues (N_CUES,) and named humans (P,) (``model.UtteranceContext``). Outputs
        as ``WhomToRespond.step``'s, without the batch and time axes: logits (S,), (S,),
        (R,); features (D,)."""
        t = self.position
        if t >= self.cfg.n_positions:
            raise ModelError(f"the session has more than {self.cfg.n_positions} utterances, "
                             "the most this model holds (n_positions)", None,
                             "split the session into shorter logs")
        d = self.d
        cues = torch.zeros(self.w_cue.shape[0]) if cues is None else cues
        named = torch.zeros(MAX_HUMANS) if named is None else named
        x = torch.addmm(self.turn[int(is_robot)] + self.speaker_emb[speaker + 1], timing[None],
                        self.w_timing)[0] + cues @ self.w_cue  # (D,)
        spoke = torch.zeros(MAX_HUMANS)
        if 1 <= speaker <= MAX_HUMANS:
            spoke[speaker - 1] = 1.0
        flags = spoke[:, None] * self.slot_spoke + named[:, None] * self.slot_named  # (P, D)
        flagged = bool(spoke.any() or named.any())
        # slot tokens (P, D)
        if self.faces is not None and heads is not None:
            slots = self.slot_tokens(heads, flags if flagged else None)
        elif flagged:
            slots = self.ln_s(self.slot_emb + flags)
        else:
            slots = self.const_slots if self.const_slots is not None else self.ln_s(self.slot_emb)
        text_keys = None
        if self.text:
            a = F.gelu(torch.addmm(self.b_text1, text[None], self.w_text1))  # (1, D)
            out = torch.addmm(self.b_text2, a, self.w_text2)[0]  # (D [+ H*D])
            x = x + out[:d]
            text_keys = out[d:]
        if self.video:
            tokens = video.float() if self.cnn is None else self.video_tokens(video)  # (Nv, Cv)
            kv = torch.cat([self.ln_v(torch.addmm(self.b_video, tokens, self.w_video)), slots])
            q = self.q_keys if text_keys is None else self.q_keys + text_keys.view(self.h, 1, d)
            att = torch.softmax(q @ kv.T, -1).mean(1)  # (H, Nv+P), averaged over the queries
            x = x + torch.addmm(self.b_ctx, (att @ kv).view(1, -1), self.w_ctx)[0]
        x = self.ln(x) + self.wpe[t]  # (D,)
        # backbone: GPT-2 blocks over the cached keys and values
        x = x[None]  # (1, D)
        for i, (ln_1, w_qkv, b_qkv, w_proj, b_proj, ln_2, w_fc, b_fc, w_out, b_out) in \
                enumerate(self.blocks):
            q, k, v = torch.addmm(b_qkv, ln_1(x), w_qkv).view(3, self.h, 1, self.dh)
            keys, values = self.keys[i, :, :t + 1], self.values[i, :, :t + 1]  # (H, t+1, D/H)
            keys[:, t:] = k
            values[:, t:] = v
            # one query: softmax(q K^T) V, the scale already in q
            y = torch.softmax(q @ keys.transpose(1, 2), -1) @ values  # (H, 1, D/H)
            x = x + torch.addmm(b_proj, y.view(1, d), w_proj)
            x = x + torch.addmm(b_out, F.gelu(torch.addmm(b_fc, ln_2(x), w_fc)), w_out)
        h = self.ln_f(x)  # (1, D)
        self.position = t + 1
        return self.heads(h, slots, cues, spoke, named)

    def heads(self, h: torch.Tensor, slots: torch.Tensor, cues: torch.Tensor,
              spoke: torch.Tensor, named: torch.Tensor) -> dict[str, torch.Tensor]:
        """M_s heads and M_r, as ``WhomToRespond.heads``, on the state h (1, D), the
        slot tokens (P, D), the text cues (N_CUES,) and the spoke / named flags (P,)."""
        robot, slot_state, state = torch.addmm(self.b_h, h, self.w_h).split(self.split_h, 1)
        by_slot = slots @ self.w_slots  # (P, 2D): slot head's | address MLP's share
        d = self.d
        per_human = torch.addmm(self.b_slot2, F.gelu(by_slot[:, :d] + slot_state), self.w_slot2)
        scene = torch.cat([robot, per_human]).masked_fill_(self.absent_slots[:, None], NEG)
        speaker_logits, listener_logits = scene.unbind(1)  # (S,) each
        p_speaker = speaker_logits.softmax(0)
        p_listeners = torch.sigmoid(listener_logits)
        r = F.gelu(torch.addmm(self.b_resp,
                               torch.cat([state[0], p_speaker, p_listeners, cues])[None],
                               self.w_resp))  # (1, D)
        r0, r1 = torch.addmm(self.b_respond, r, self.w_respond)[0].unbind()
        cue = torch.stack([p_speaker[1:], p_listeners[:1].expand(MAX_HUMANS),
                           p_listeners[1:], spoke, named], 1)  # (P, N_ADDRESS_CUES)
        pre = torch.addmm(by_slot[:, d:] + state @ self.w_addr_state + self.b_addr1, cue,
                          self.w_addr_cue)  # (P, D)
        ab = torch.addmm(self.b_addr2, F.gelu(pre), self.w_addr2) * self.present_humans  # (P, 2)
        sets = ab.view(1, -1) @ self.w_sets + r1  # (1, R)
        response_logits = torch.cat([r0[None], sets[0, 1:]]).masked_fill_(self.impossible, NEG)
        return {"speaker_logits": speaker_logits, "listener_logits": listener_logits,
                "response_logits": response_logits, "scene_feature": h[0],
                "response_feature": r[0]}
