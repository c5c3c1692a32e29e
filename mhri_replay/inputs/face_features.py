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

import bisect
from collections.abc import Sequence
from itertools import chain
from operator import attrgetter

import numpy as np

from mhri_replay.core.vocabulary import MAX_HUMANS
from mhri_replay.logs.face_format import FaceBox

FACE_FEATURES = (
    "tracked",
    "seen",
    "x",
    "y",
    "score",
    "yaw",
    "pitch",
    "turned",
    "turning",
    "mouth",
    "seen_end",
    "score_end",
    "yaw_end",
    "pitch_end",
    "turned_end",
)
N_FACE_FEATURES = len(FACE_FEATURES)
MOUTH_SCALE = 10.0  # a mean change of the mouth proxy of 0.1 a frame makes a feature of 1
TURN_SCALE = 10.0
END_S = 1.0


_BOX = attrgetter("x", "y", "w", "h", "score")
_NO_MARKS = (0.0,) * 10
# the aggregated columns of a face: x, y, score, yaw, pitch, |yaw| (means over the
# window), then score, yaw, pitch, |yaw| again at the window's end, the end flag, a 1
_X, _Y, _SCORE, _YAW, _PITCH, _MOUTH = range(6)


def _rows(boxes: list[FaceBox], w: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(n, 6) float64 x, y, score, yaw, pitch, mouth of faces (``w``, ``h``: each face's
    image size), the pose as ``face_format.head_pose`` gives it (0 without landmarks), all
    faces at once, rounded to float32 and clipped to [-4, 4] as the model reads them."""
    n = len(boxes)
    box = np.fromiter(chain.from_iterable(map(_BOX, boxes)), np.float64, 5 * n).reshape(n, 5)
    out = np.zeros((n, 6), np.float64)
    out[:, _X] = 2 * (box[:, 0] + box[:, 2] / 2) / w - 1
    out[:, _Y] = 2 * (box[:, 1] + box[:, 3] / 2) / h - 1
    out[:, _SCORE] = box[:, 4]
    marks = [b.landmarks for b in boxes]
    if any(m is not None for m in marks):
        landmarks = np.fromiter(
            chain.from_iterable(m or _NO_MARKS for m in marks), np.float64, 10 * n
        ).reshape(n, 10)
        ex0, ey0, ex1, ey1, nx, ny, mx0, my0, mx1, my1 = landmarks.T
        d0, d1 = np.hypot(nx - ex0, ny - ey0), np.hypot(nx - ex1, ny - ey1)
        eye_y, mouth_y = (ey0 + ey1) / 2, (my0 + my1) / 2
        span = np.maximum(mouth_y - eye_y, 1e-6)
        out[:, _YAW] = (d0 - d1) / np.maximum(d0 + d1, 1e-6)
        out[:, _PITCH] = np.clip(2.0 * ((ny - eye_y) / span - 0.5), -1.0, 1.0)
        out[:, _MOUTH] = np.clip((mouth_y - ny) / span, 0.0, 1.0)
        out[:, _YAW:] *= np.fromiter((m is not None for m in marks), bool, n)[:, None]
    return np.clip(out.astype(np.float32), -4, 4).astype(np.float64)


def face_features(
    faces: dict[str, dict[int, list[FaceBox]]],
    times: dict[str, Sequence[int]],
    cameras: Sequence[str],
    humans: Sequence[str],
    sizes: dict[str, tuple[int, int]],
) -> np.ndarray:
    """(MAX_HUMANS, len(cameras) * N_FACE_FEATURES) float32: each human's features of each
    camera, cameras in the order given, over one window: ``faces`` the window's faces
    messages of each camera (frame time -> faces), ``times`` its frame times, ``humans``
    the participant of each human slot, ``sizes`` each camera's (width, height).

    One pass of Python over the window's boxes (the first box of each slot in a frame:
    unassigned boxes, another session's ids and a slot's second box are left out), then
    every camera and slot at once on arrays: a group a (camera, slot), the sums as one
    product with the faces' one-hot groups."""
    p, n_cam = MAX_HUMANS, len(cameras)
    out = np.zeros((n_cam, p, N_FACE_FEATURES), np.float32)
    slot_of = {pid: k for k, pid in enumerate(humans[:MAX_HUMANS])}
    n_stamps, n_end = np.ones(n_cam), np.ones(n_cam)
    chosen: list[FaceBox] = []
    group: list[int] = []  # camera * P + slot of each chosen face
    ends: list[bool] = []  # whether it is in the window's last END_S s
    for c, cam in enumerate(cameras):
        frames = faces.get(cam)
        if not frames:
            continue  # no faces pass for it, or no frame: all 0
        out[c, : len(slot_of), 0] = 1.0
        at = sorted(frames)
        stamps = sorted(set(times.get(cam, ())).union(at))
        end = stamps[-1] - END_S * 1e9
        n_stamps[c], n_end[c] = len(stamps), max(len(stamps) - bisect.bisect_left(stamps, end), 1)
        for t in at:
            taken = 0
            for box in frames[t]:
                slot = slot_of.get(box.participant)
                if slot is None or taken >> slot & 1:
                    continue
                taken |= 1 << slot
                chosen.append(box)
                group.append(c * p + slot)
                ends.append(t >= end)
    if chosen:
        g = np.array(group)
        size = np.array([sizes.get(cam, (1, 1)) for cam in cameras], np.float64)
        size = np.maximum(size, 1)[g // p]  # (n, 2): each face's image size
        a = _rows(chosen, size[:, 0], size[:, 1])
        at_end = np.array(ends, np.float64)
        turned = np.abs(a[:, _YAW])
        cols = np.column_stack(
            [
                a[:, :_MOUTH],
                turned,
                (a[:, [_SCORE, _YAW, _PITCH]] * at_end[:, None]),
                turned * at_end,
                at_end,
                np.ones(len(a)),
            ]
        )
        one = np.eye(n_cam * p)[g]  # (n, G)
        sums = one.T @ cols  # (G, 12)
        count, count_end = sums[:, 11], sums[:, 10]
        # frame-to-frame changes of yaw and mouth: consecutive faces of one group in time
        order = np.argsort(g, kind="stable")
        same = g[order][1:] == g[order][:-1]
        change = np.abs(np.diff(a[order][:, [_YAW, _MOUTH]], axis=0))[same]
        moved = one[order][1:][same].T @ np.column_stack([change, np.ones(len(change))])
        per = sums.reshape(n_cam, p, 12)
        cnt, cnt_end = count.reshape(n_cam, p, 1), count_end.reshape(n_cam, p, 1)
        out[:, :, 1] = cnt[..., 0] / n_stamps[:, None]
        out[:, :, 2:8] = per[..., :6] / np.maximum(cnt, 1)
        pairs = moved[:, 2:].reshape(n_cam, p, 1)
        out[:, :, 8:10] = np.minimum(
            1.0,
            np.array([TURN_SCALE, MOUTH_SCALE])
            * moved[:, :2].reshape(n_cam, p, 2)
            / np.maximum(pairs, 1),
        )
        out[:, :, 10] = cnt_end[..., 0] / n_end[:, None]
        out[:, :, 11:15] = per[..., 6:10] / np.maximum(cnt_end, 1)
    out[:, len(humans) :] = 0.0
    return out.transpose(1, 0, 2).reshape(p, n_cam * N_FACE_FEATURES)
