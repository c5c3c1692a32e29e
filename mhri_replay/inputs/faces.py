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
    for slot, pid in enumerate(humans[:MAX_HUMANS]):
        rows = []  # (x, y, score, yaw, pitch, mouth) of each frame it is seen, in order
        at_end = []  # whether each of those frames is in the last END_S seconds
        for t in stamps:
            box = next((b for b in faces.get(t, ()) if b.participant == pid), None)
            if box is None:
                continue
            cx, cy = box.center
            pose = box.pose or (0.0, 0.0, 0.0)
            rows.append((2 * cx / w - 1, 2 * cy / h - 1, box.score, *pose))
            at_end.append(t >= end)
        f = out[slot]
        f[0] = 1.0
        if not rows:
            continue
        a = np.clip(np.array(rows, np.float32), -4, 4)  # (n, 6)
        f[1] = len(rows) / len(stamps)
        f[2:7] = a[:, :5].mean(0)
        f[7] = float(np.abs(a[:, 3]).mean())
        if len(a) > 1:
            f[8] = min(1.0, TURN_SCALE * float(np.abs(np.diff(a[:, 3])).mean()))
            f[9] = min(1.0, MOUTH_SCALE * float(np.abs(np.diff(a[:, 5])).mean()))
        e = a[np.array(at_end)]
        if len(e):
            f[10] = len(e) / max(n_end, 1)
            f[11:14] = e[:, 2:5].mean(0)
            f[14] = float(np.abs(e[:, 3]).mean())
    out[len(humans):] = 0.0
    return out


def face_features(faces: dict[str, dict[int, list[FaceBox]]],
                  times: dict[str, Sequence[int]], cameras: Sequence[str],
                  humans: Sequence[str], sizes: dict[str, tuple[int, int]]) -> np.ndarray:
    """(MAX_HUMANS, len(cameras) * N_FACE_FEATURES) float32: each human's features of each
    camera (``camera_features``), cameras in the order given."""
    return np.concatenate([camera_features(faces.get(c), times.get(c, ()), humans,
                                           sizes.get(c, (1, 1))) for c in cameras], axis=1)
