"""People as the faces pass sees them -> each human's slot features for one utterance.

``face_features`` is the one function from a log's ``/camera/<camera>/faces`` topics
(``logs.face_format``: tracked boxes, five landmarks, a detection score, the
participant each track was assigned to) to what the model reads of each person: the
same for a simulated log (the simulator writes these topics from its 3-D heads, as the
faces pass would see them) and for a real camera (``record faces``, ``record import``),
for training (``dataset``) and for streaming (``SessionInputs``). No pixels: a real
camera's frames mean nothing to a model that learned from the simulator's renderings,
while a face box, its landmarks and the head pose they imply mean the same in both.

For each human and camera, over the frames of the utterance's window
(``FACE_FEATURES``, in this order):

- ``tracked``: the camera has face tracks in the window at all (0: the log has no
  faces pass for it, or no frame; everything else is 0 too);
- ``seen``: the share of the window's frames in which the human's face is tracked;
- ``x``, ``y``: the face's centre, -1 .. 1 across the image; ``score``: the
  detector's confidence; the means over the frames where it is seen (not the face's
  size: it depends on the lens and the distance, and a real camera's faces are
  several times the simulator's);
- ``yaw``, ``pitch``: the head-pose proxies of the landmarks (``face_format.head_pose``),
  their means; ``turned``: the mean of the yaw's size, whichever way (facing the
  camera or not);
- ``turning``: the mean frame-to-frame change of the yaw (a head turning);
- ``mouth``: the mean frame-to-frame change of the mouth proxy, scaled (speech moves
  the mouth; a still face keeps it);
- ``seen_end``, ``score_end``, ``yaw_end``, ``pitch_end``, ``turned_end``: the same over
  the window's last ``END_S`` seconds (the end-of-utterance glance).

Cameras in ``CAMERAS`` order, so a human's vector is ``2 * N_FACE_FEATURES`` long.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mhri_replay.core.vocabulary import MAX_HUMANS
from mhri_replay.logs.face_format import FaceBox

FACE_FEATURES = ("tracked", "seen", "x", "y", "score", "yaw", "pitch", "turned",
                 "turning", "mouth", "seen_end", "score_end", "yaw_end", "pitch_end",
                 "turned_end")
N_FACE_FEATURES = len(FACE_FEATURES)
MOUTH_SCALE = 10.0  # a mean change of the mouth proxy of 0.1 a frame makes a feature of 1
TURN_SCALE = 10.0
END_S = 1.0


def _rows(boxes: list[FaceBox], w: int, h: int) -> np.ndarray:
    """(n, 6) float32 x, y, score, yaw, pitch, mouth of faces, the pose as
    ``face_format.head_pose`` gives it (0 without landmarks), all faces at once."""
    box = np.array([(b.x, b.y, b.w, b.h, b.score) for b in boxes], np.float64)  # (n, 5)
    out = np.zeros((len(boxes), 6), np.float64)
    out[:, 0] = 2 * (box[:, 0] + box[:, 2] / 2) / w - 1
    out[:, 1] = 2 * (box[:, 1] + box[:, 3] / 2) / h - 1
    out[:, 2] = box[:, 4]
    marked = [k for k, b in enumerate(boxes) if b.landmarks is not None]
    if marked:
        lm = np.array([boxes[k].landmarks for k in marked], np.float64)  # (m, 10)
        ex0, ey0, ex1, ey1, nx, ny, mx0, my0, mx1, my1 = lm.T
        d0, d1 = np.hypot(nx - ex0, ny - ey0), np.hypot(nx - ex1, ny - ey1)
        eye_y, mouth_y = (ey0 + ey1) / 2, (my0 + my1) / 2
        span = np.maximum(mouth_y - eye_y, 1e-6)
        out[marked, 3] = (d0 - d1) / np.maximum(d0 + d1, 1e-6)
        out[marked, 4] = np.clip(2.0 * ((ny - eye_y) / span - 0.5), -1.0, 1.0)
        out[marked, 5] = np.clip((mouth_y - ny) / span, 0.0, 1.0)
    return out.astype(np.float32)


def camera_features(faces: dict[int, list[FaceBox]] | None, times: Sequence[int],
                    humans: Sequence[str], size: tuple[int, int]) -> np.ndarray:
    """(MAX_HUMANS, N_FACE_FEATURES) float32 of one camera over one window: ``faces`` the
    window's faces messages (frame time -> faces; None: none), ``times`` its frame times,
    ``humans`` the participant of each human slot, ``size`` the camera's (width, height)."""
    out = np.zeros((MAX_HUMANS, N_FACE_FEATURES), np.float32)
    if not faces:
        return out
    stamps = sorted(set(times) | set(faces)) if times else sorted(faces)
    w, h = max(size[0], 1), max(size[1], 1)
    end = stamps[-1] - END_S * 1e9
    n_end = sum(t >= end for t in stamps)
    slot_of = {pid: k for k, pid in enumerate(humans[:MAX_HUMANS])}
    chosen: list[FaceBox] = []
    slots: list[int] = []
    ends: list[bool] = []  # whether each is in the last END_S s
    for t in stamps:  # one pass over the window's faces
        taken = set()
        for box in faces.get(t, ()):
            slot = slot_of.get(box.participant)
            if slot is None or slot in taken:
                continue  # unassigned, another session's id, or the slot's second box
            taken.add(slot)
            chosen.append(box)
            slots.append(slot)
            ends.append(t >= end)
    for slot in range(len(slot_of)):
        out[slot, 0] = 1.0
    if not chosen:
        out[len(humans):] = 0.0
        return out
    # every slot at once: the faces grouped by slot, in time order within each
    order = np.argsort(np.array(slots), kind="stable")
    a = np.clip(_rows(chosen, w, h), -4, 4)[order]  # (n, 6): x, y, score, yaw, pitch, mouth
    s_of, at_end = np.array(slots)[order], np.array(ends)[order]
    p = MAX_HUMANS
    count = np.bincount(s_of, minlength=p).astype(np.float64)  # (P,)

    def mean(values: np.ndarray, where: np.ndarray, n: np.ndarray) -> np.ndarray:
        return np.bincount(s_of[where], values[where], minlength=p) / np.maximum(n, 1)

    every = np.ones(len(a), bool)
    seen = count > 0
    out[:, 1] = np.where(seen, count / len(stamps), 0.0)
    for k in range(5):
        out[:, 2 + k] = mean(a[:, k], every, count)
    out[:, 7] = mean(np.abs(a[:, 3]), every, count)
    same = s_of[1:] == s_of[:-1]  # consecutive faces of one slot
    pairs = np.bincount(s_of[1:][same], minlength=p).astype(np.float64)
    for col, k, scale in ((8, 3, TURN_SCALE), (9, 5, MOUTH_SCALE)):
        change = np.abs(np.diff(a[:, k]))[same]
        total = np.bincount(s_of[1:][same], change, minlength=p)
        out[:, col] = np.where(pairs > 0, np.minimum(1.0, scale * total / np.maximum(pairs, 1)),
                               0.0)
    n_at_end = np.bincount(s_of[at_end], minlength=p).astype(np.float64)
    out[:, 10] = n_at_end / max(n_end, 1)
    for j, k in enumerate((2, 3, 4)):
        out[:, 11 + j] = mean(a[:, k], at_end, n_at_end)
    out[:, 14] = mean(np.abs(a[:, 3]), at_end, n_at_end)
    out[len(humans):] = 0.0
    return out


def face_features(faces: dict[str, dict[int, list[FaceBox]]],
                  times: dict[str, Sequence[int]], cameras: Sequence[str],
                  humans: Sequence[str], sizes: dict[str, tuple[int, int]]) -> np.ndarray:
    """(MAX_HUMANS, len(cameras) * N_FACE_FEATURES) float32: each human's features of each
    camera (``camera_features``), cameras in the order given."""
    return np.concatenate([camera_features(faces.get(c), times.get(c, ()), humans,
                                           sizes.get(c, (1, 1))) for c in cameras], axis=1)
