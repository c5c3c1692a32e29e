"""Face detections over a video -> tracks with stable identities -> participants.

The pass is offline (the whole video is known), so it detects on key frames at a
lower rate and fills the frames between by interpolating each track's box:

1. ``link``: detections of successive key frames are matched by box overlap (IoU,
   Hungarian assignment with scipy's ``linear_sum_assignment``); a track that finds no
   detection stays open for ``max_gap_s`` (a short occlusion, a turned head), so it
   keeps its identity when the face is found again; tracks seen on fewer than
   ``min_hits`` key frames are dropped as spurious.
2. ``assign``: tracks to participants. Each participant has a target in the image:
   where the camera's calibration projects their head, or, without calibration,
   evenly spaced from left to right in the participants' left-to-right order (by
   their positions, else as listed; ``--faces-assign`` overrides it). Tracks seen at
   the same time get distinct participants, matched to the targets by Hungarian
   assignment on distance (in x only without calibration: that keeps their order).
3. ``boxes_at``: each track's box and five landmarks at any frame time, interpolated
   between its key frames (held for half a key-frame period beyond its first and last).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mhri_replay.core.errors import InputError
from mhri_replay.logs.face_format import FaceBox
from mhri_replay.logs.format import Camera, Participant


@dataclass(frozen=True)
class TrackSettings:
    """``rate_hz``: key frames detected per second (every frame when the video is
    slower); ``max_gap_s``: how long a track waits for its face to come back;
    ``min_iou``: the least overlap that links a detection to a track; ``min_hits``:
    key frames a track needs to be kept."""

    rate_hz: float = 3.0
    max_gap_s: float = 1.0
    min_iou: float = 0.2
    min_hits: int = 2

    def __post_init__(self) -> None:
        if not 0.1 <= self.rate_hz <= 240:
            raise InputError(
                f"face detection rate {self.rate_hz} is out of range",
                "--faces-rate",
                "give key frames a second between 0.1 and 240",
            )
        if not 0 <= self.max_gap_s <= 60:
            raise InputError(
                f"track gap {self.max_gap_s} s is out of range",
                "--faces-gap",
                "give seconds between 0 and 60",
            )
        if not 0 < self.min_iou < 1 or self.min_hits < 1:
            raise InputError(
                "track linking settings out of range",
                "faces",
                "min_iou in (0, 1), min_hits at least 1",
            )


@dataclass
class Track:
    id: int
    times: list[int] = field(default_factory=list)  # key-frame times, ns, increasing
    boxes: list[np.ndarray] = field(default_factory=list)  # (4,) x, y, w, h each
    scores: list[float] = field(default_factory=list)
    landmarks: list[np.ndarray] = field(default_factory=list)  # (10,) each (LANDMARKS)
    participant: str | None = None

    @property
    def span(self) -> tuple[int, int]:
        return self.times[0], self.times[-1]

    def overlaps(self, other: Track) -> bool:
        return self.times[0] <= other.times[-1] and other.times[0] <= self.times[-1]

    @property
    def center(self) -> np.ndarray:
        b = np.stack(self.boxes)  # (K, 4)
        return (b[:, :2] + b[:, 2:] / 2).mean(axis=0)  # (2,)


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of boxes a (N, 4) against b (M, 4), x y w h -> (N, M)."""
    ax0, ay0, ax1, ay1 = a[:, 0:1], a[:, 1:2], a[:, 0:1] + a[:, 2:3], a[:, 1:2] + a[:, 3:4]
    bx0, by0, bx1, by1 = b[:, 0], b[:, 1], b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0, None)
    ih = np.clip(np.minimum(ay1, by1) - np.maximum(ay0, by0), 0, None)
    inter = iw * ih
    union = a[:, 2:3] * a[:, 3:4] + b[:, 2] * b[:, 3] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-9), 0.0)


def link(
    keyframes: Sequence[tuple[int, np.ndarray, np.ndarray, np.ndarray]], settings: TrackSettings
) -> list[Track]:
    """Tracks from (time ns, boxes (N, 4), scores (N,), landmarks (N, 10)) of each key
    frame, in time order. Track ids count from 1 in order of first appearance, left to
    right."""
    from scipy.optimize import linear_sum_assignment  # (0.3 s to import: on use)

    gap_ns = settings.max_gap_s * 1e9
    tracks: list[Track] = []
    for t, boxes, scores, points in keyframes:
        open_ = [tr for tr in tracks if t - tr.times[-1] <= gap_ns + 1]
        matched: set[int] = set()
        if open_ and len(boxes):
            overlap = iou(np.stack([tr.boxes[-1] for tr in open_]), boxes)  # (T, N)
            rows, cols = linear_sum_assignment(-overlap)
            for r, c in zip(rows, cols, strict=True):
                if overlap[r, c] >= settings.min_iou:
                    tr = open_[r]
                    tr.times.append(t)
                    tr.boxes.append(boxes[c])
                    tr.scores.append(float(scores[c]))
                    tr.landmarks.append(points[c])
                    matched.add(int(c))
        for c in sorted(set(range(len(boxes))) - matched, key=lambda c: boxes[c][0]):
            tracks.append(Track(0, [t], [boxes[c]], [float(scores[c])], [points[c]]))
    kept = [tr for tr in tracks if len(tr.times) >= settings.min_hits]
    for k, tr in enumerate(kept):
        tr.id = k + 1
    return kept


def targets(
    camera: Camera, humans: Sequence[Participant], order: Sequence[str] | None
) -> tuple[dict[str, np.ndarray], bool]:
    """Each participant's target in the image and whether it comes from the calibration
    (a point (u, v)) rather than the left-to-right order (only u counts)."""
    if order is None and camera.fx > 0:
        proj = {p.id: camera.project(p.position) for p in humans}
        if all(uvd is not None and uvd[2] > 1e-3 for uvd in proj.values()):
            return {pid: np.array(uvd[:2]) for pid, uvd in proj.items()}, True
    if order is None:
        # Seen from the robot (x toward the humans, y to its left), a larger y is further
        # left in the image; without distinct positions, the list's order.
        ys = [p.position[1] for p in humans]
        ranked = (
            sorted(humans, key=lambda p: -p.position[1])
            if len(set(ys)) == len(ys)
            else list(humans)
        )
        order = [p.id for p in ranked]
    n = len(order)
    return {
        pid: np.array([camera.width * (k + 1) / (n + 1), camera.height / 3])
        for k, pid in enumerate(order)
    }, False


def assign(
    tracks: list[Track],
    camera: Camera,
    humans: Sequence[Participant],
    order: Sequence[str] | None = None,
) -> None:
    """Set each track's participant (None where every participant is taken by a track
    seen at the same time); ``order``: participant ids left to right, overriding."""
    from scipy.optimize import linear_sum_assignment

    goal, calibrated = targets(camera, humans, order)
    pids = list(goal)
    points = np.stack([goal[pid] for pid in pids])  # (F, 2)
    pending = sorted(tracks, key=lambda tr: -len(tr.times))
    done: list[Track] = []
    while pending:
        first = pending[0]
        group = [tr for tr in pending if tr.overlaps(first)]
        centers = np.stack([tr.center for tr in group])  # (G, 2)
        diff = centers[:, None, :] - points[None, :, :]  # (G, F, 2)
        cost = np.linalg.norm(diff, axis=2) if calibrated else np.abs(diff[..., 0])
        # a participant is taken for a track by a track already assigned at the same time
        taken = np.array(
            [
                [any(d.participant == pid and d.overlaps(tr) for d in done) for pid in pids]
                for tr in group
            ]
        )  # (G, F)
        cost = np.where(taken, np.inf, cost)
        if np.isfinite(cost).any():
            rows, cols = linear_sum_assignment(np.where(taken, 1e12, cost))
            for r, c in zip(rows, cols, strict=True):
                if not taken[r, c]:
                    group[r].participant = pids[c]
        resolved = [tr for tr in group if tr.participant is not None] or [first]
        for tr in resolved:
            pending.remove(tr)
            done.append(tr)


def boxes_at(tracks: Sequence[Track], t_ns: int, hold_ns: float) -> list[FaceBox]:
    """Every track's box at ``t_ns``: interpolated between its key frames no further
    apart than the gap it was linked over, held ``hold_ns`` beyond its ends."""
    out = []
    for tr in tracks:
        t0, t1 = tr.span
        if not t0 - hold_ns <= t_ns <= t1 + hold_ns:
            continue
        i = int(np.searchsorted(tr.times, t_ns, side="right"))  # times[i-1] <= t < times[i]
        if i == 0:
            box, score, points = tr.boxes[0], tr.scores[0], tr.landmarks[0]
        elif i == len(tr.times):
            box, score, points = tr.boxes[-1], tr.scores[-1], tr.landmarks[-1]
        else:
            ta, tb = tr.times[i - 1], tr.times[i]
            w = (t_ns - ta) / (tb - ta)
            box = (1 - w) * tr.boxes[i - 1] + w * tr.boxes[i]
            points = (1 - w) * tr.landmarks[i - 1] + w * tr.landmarks[i]
            score = tr.scores[i - 1] if w < 0.5 else tr.scores[i]
        out.append(
            FaceBox(
                tr.id,
                tr.participant,
                *(float(v) for v in box),
                min(1.0, score),
                tuple(round(float(v), 2) for v in points),
            )
        )
    return out
