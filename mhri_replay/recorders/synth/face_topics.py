"""The faces topics of a simulated session: what the faces pass would see of the 3-D heads.

For each camera, on the faces pass's key frames (``TrackSettings.rate_hz`` a second),
each human's face is "detected" where the renderer draws it: the five landmarks
(``face_format.LANDMARKS``: the eyes, the nose tip, the mouth corners, which drop as
the mouth opens) projected from the head's 3-D face points, and a box around them with
the proportions libfacedetection's boxes have on the real clip
(tests/data/real/faces/two_people_head_pose.gif: 2.2 times the eye-to-mouth height,
0.72 as wide as tall). A face turned more than about 80 degrees from the camera, or
smaller than ``faces_min_px``, is not found. Then the faults of a real pass: jitter of
the box and of the landmarks, missed detections, stray detections that become a track,
and identity switches (two people's tracks swapped for 1-3 s), at the rates of the
``faces_*`` knobs of ``SimConfig`` (docs/simulator.md gives the figures measured on
the real clip). The detections then go through the faces pass's own tracker
(``face_tracks.link``, ``assign`` through the calibration, ``boxes_at`` between key
frames), so a simulated log's faces topics are made the way a real log's are.
"""

from __future__ import annotations

import numpy as np

from mhri_replay.logs.face_format import FaceBox
from mhri_replay.logs.format import SessionInfo
from mhri_replay.recorders.face_tracks import TrackSettings, assign, boxes_at, link
from mhri_replay.recorders.synth.config import SimConfig
from mhri_replay.recorders.synth.render import HEAD_R, UP, CameraModel, Renderer

FACING_MIN = 0.2  # cos of the largest angle from the camera at which a face is found
# Box proportions of libfacedetection on the real clip, in eye-to-mouth heights
BOX_HEIGHT, BOX_ABOVE_EYES, BOX_ASPECT = 2.2, 1.05, 0.72
MOUTH_DROP = 0.08  # how far (head radii) the mouth corners drop with the mouth fully open


def _landmarks(
    cam: CameraModel, head: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, level: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 10) projected landmarks, (N,) facing (1: towards the camera) and (N,) the face's
    eye-to-mouth height in pixels, at N frames."""
    d = np.stack(
        [np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)], axis=-1
    )  # (N, 3)
    right = np.cross(d, UP)
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    up = np.cross(right, d)

    def at(a: float, b: float, c: np.ndarray | float) -> np.ndarray:
        c = np.asarray(c, float)[..., None] if np.ndim(c) else c
        return head + HEAD_R * (a * d + b * right + c * up)  # (N, 3)

    drop = -0.5 - MOUTH_DROP * level
    # the subject's right eye and mouth corner first: on the image's left facing the camera
    points = [
        at(0.8, 0.4, 0.2),
        at(0.8, -0.4, 0.2),
        at(1.05, 0.0, -0.1),
        at(0.85, 0.3, drop),
        at(0.85, -0.3, drop),
    ]
    uv = np.concatenate([cam.project(pt)[0] for pt in points], axis=-1)  # (N, 10)
    to_cam = cam.position - head
    facing = d @ (to_cam / np.linalg.norm(to_cam))
    _, z = cam.project(head)
    return uv, facing, np.full(len(yaw), 0.7 * HEAD_R * cam.fx / float(z))


def _box(points: np.ndarray, span: float) -> np.ndarray:
    """(4,) x, y, w, h of the box a detector puts around landmarks (10,)."""
    eye_y = (points[1] + points[3]) / 2
    h = BOX_HEIGHT * span
    cx = (points[0] + points[2] + points[6] + points[8]) / 4
    return np.array([cx - BOX_ASPECT * h / 2, eye_y - BOX_ABOVE_EYES * span, BOX_ASPECT * h, h])


def _stray(cam: CameraModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A spurious face: its box (4,) and frontal landmarks (10,) in it."""
    h = float(rng.uniform(0.06, 0.15)) * cam.height
    w = BOX_ASPECT * h
    x, y = rng.uniform(0, cam.width - w), rng.uniform(0, cam.height - h)
    span = h / BOX_HEIGHT
    ey = y + BOX_ABOVE_EYES * span
    pts = np.array(
        [
            x + 0.3 * w,
            ey,
            x + 0.7 * w,
            ey,
            x + 0.5 * w,
            ey + 0.5 * span,
            x + 0.35 * w,
            ey + span,
            x + 0.65 * w,
            ey + span,
        ]
    )
    return np.array([x, y, w, h]), pts


def simulated_faces(
    renderer: Renderer,
    info: SessionInfo,
    cfg: SimConfig,
    n_frames: int,
    epoch_ns: int,
    rng: np.random.Generator,
) -> dict[str, list[list[FaceBox]]]:
    """Camera -> the tracked faces of each frame (``n_frames`` of them)."""
    settings = TrackSettings(rate_hz=cfg.faces_rate_hz) if cfg.faces_rate_hz else TrackSettings()
    period = 1.0 / settings.rate_hz
    times = np.arange(n_frames) / cfg.fps
    keys, due = [], 0.0
    for k, t in enumerate(times):  # the faces pass's key frames
        if t + 1e-9 >= due:
            keys.append(k)
            due += period * (1 + np.floor((t + 1e-9 - due) / period))
    key_ns = [epoch_ns + int(round(k * 1e9 / cfg.fps)) for k in keys]
    frame_ns = [epoch_ns + int(round(k * 1e9 / cfg.fps)) for k in range(n_frames)]
    minutes = n_frames / cfg.fps / 60
    humans = list(info.humans)  # the robot's head is no face the pass assigns
    calibrated = {c.name: c for c in info.cameras}
    out: dict[str, list[list[FaceBox]]] = {}
    for name, cam in renderer.cams.items():
        dets: list[list[tuple[np.ndarray, float, np.ndarray]]] = [[] for _ in keys]
        for p in humans:
            person = renderer.people[p.id]
            yaw, pitch = renderer.angles[p.id]
            uv, facing, span = _landmarks(
                cam, person.head, yaw[keys], pitch[keys], renderer.levels[p.id][keys]
            )
            for j in range(len(keys)):
                h = BOX_HEIGHT * span[j]
                if facing[j] < FACING_MIN or h < cfg.faces_min_px or rng.random() < cfg.faces_miss:
                    continue
                box = _box(uv[j], span[j]) + rng.normal(0, cfg.faces_jitter * h, 4)
                pts = uv[j] + rng.normal(0, cfg.faces_landmark_jitter * h, 10)
                score = float(np.clip(0.55 + 0.35 * facing[j] + rng.normal(0, 0.03), 0.5, 0.99))
                dets[j].append((box, score, pts))
        for _ in range(rng.poisson(cfg.faces_stray_per_min * minutes)):
            box, pts = _stray(cam, rng)
            j0 = int(rng.integers(0, len(keys)))
            for j in range(j0, min(len(keys), j0 + int(rng.uniform(1, 3) / period) + 1)):
                h = box[3]
                dets[j].append(
                    (
                        box + rng.normal(0, cfg.faces_jitter * h, 4),
                        float(rng.uniform(0.5, 0.7)),
                        pts + rng.normal(0, cfg.faces_landmark_jitter * h, 10),
                    )
                )
        frames = [
            (
                t,
                np.array([d[0] for d in ds]).reshape(-1, 4),
                np.array([d[1] for d in ds]),
                np.array([d[2] for d in ds]).reshape(-1, 10),
            )
            for t, ds in zip(key_ns, dets, strict=True)
        ]
        tracks = link(frames, settings)
        assign(tracks, calibrated[name], humans)
        per_frame = [boxes_at(tracks, t, period * 1e9 / 2) for t in frame_ns]
        ids = [p.id for p in humans]
        if len(ids) >= 2:
            for _ in range(rng.poisson(cfg.faces_switch_per_min * minutes)):
                a, b = rng.choice(ids, 2, replace=False)
                k0 = int(rng.integers(0, n_frames))
                swap = {a: b, b: a}
                for k in range(k0, min(n_frames, k0 + int(rng.uniform(1, 3) * cfg.fps))):
                    per_frame[k] = [
                        FaceBox(
                            f.track,
                            swap.get(f.participant, f.participant),
                            f.x,
                            f.y,
                            f.w,
                            f.h,
                            f.score,
                            f.landmarks,
                        )
                        for f in per_frame[k]
                    ]
        out[name] = per_frame
    return out
