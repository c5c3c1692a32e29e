"""Draws both camera views with OpenCV primitives, through a pinhole projection.

The scene camera sees the whole group from about 3.5 m, 2.2 m high, behind the robot;
the robot-eye camera sits at the robot's eye level and faces the humans. Heads are
drawn from projected 3-D face points (face disk, hair, eyes, nose, mouth), so a head's
yaw shifts its features on screen; the speaking mouth opens and closes at 4-6 Hz; the
robot's light on top of its head (visible from every side) flashes while it speaks.

Everything that moves is projected for all frames at once with numpy; a frame is then
a copy of a cached background, a masked copy of the cached bodies, a dozen OpenCV
calls, cached pixel noise and one JPEG encode.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mhri_replay.core.constants import CAMERA_EYE, CAMERA_SCENE, ROBOT_ID
from mhri_replay.core.vocabulary import GAZE_NONE
from mhri_replay.recorders.synth.config import SimConfig
from mhri_replay.recorders.synth.gaze import MouthEvent, Timelines

HEAD_R = 0.13  # metres; heads are drawn a little large so that faces survive 160x120
ROBOT_HEAD_R = 0.11
SHIFT = 4  # OpenCV fixed-point bits: sub-pixel positions keep small yaw changes visible
ONE = 1 << SHIFT
UP = np.array([0.0, 0.0, 1.0])
NONE_YAW = np.deg2rad(55.0)  # looking at nobody: turned outward ...
NONE_PITCH = np.deg2rad(28.0)  # ... and down


@dataclass(frozen=True)
class CameraModel:
    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: np.ndarray  # (3,)
    look_at: np.ndarray  # (3,)

    @property
    def rotation(self) -> np.ndarray:
        f = self.look_at - self.position
        f = f / np.linalg.norm(f)
        r = np.cross(f, UP)
        r = r / np.linalg.norm(r)
        return np.stack([r, np.cross(f, r), f])  # (3, 3): rows right, down, forward

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) world points -> (..., 2) pixels and (...,) depth in metres."""
        pc = (points - self.position) @ self.rotation.T  # (..., 3)
        z = np.maximum(pc[..., 2], 1e-3)
        uv = np.stack(
            [self.fx * pc[..., 0] / z + self.cx, self.fy * pc[..., 1] / z + self.cy], axis=-1
        )
        return uv, z


def make_cameras(cfg: SimConfig) -> dict[str, CameraModel]:
    centre = np.array([0.55, 0.0, 1.1])
    rise = cfg.scene_camera_height - centre[2]
    flat = np.sqrt(max(cfg.scene_distance**2 - rise**2, 0.5))
    az = np.deg2rad(195.0)  # behind the robot, a little to its right
    scene_pos = centre + np.array([flat * np.cos(az), flat * np.sin(az), rise])
    cams = {}
    for name, (w, h), fov, pos, look in (
        (CAMERA_SCENE, cfg.scene_size, cfg.scene_fov_deg, scene_pos, centre),
        (
            CAMERA_EYE,
            cfg.eye_size,
            cfg.eye_fov_deg,
            np.array([0.08, 0.0, cfg.robot_height - 0.12]),
            np.array([1.1, 0.0, 1.45]),
        ),
    ):
        f = (w / 2) / np.tan(np.deg2rad(fov) / 2)
        cams[name] = CameraModel(
            name,
            w,
            h,
            float(f),
            float(f),
            w / 2,
            h / 2,
            np.asarray(pos, float),
            np.asarray(look, float),
        )
    return cams


@dataclass(frozen=True)
class Person:
    id: str
    head: np.ndarray  # (3,) head centre in metres
    skin: tuple[int, int, int]  # BGR
    hair: tuple[int, int, int]
    shirt: tuple[int, int, int]


def _direction(frm: np.ndarray, to: np.ndarray) -> tuple[float, float]:
    v = to - frm
    return float(np.arctan2(v[1], v[0])), float(-np.arctan2(v[2], np.hypot(v[0], v[1])))


def head_angles(
    person: Person,
    people: dict[str, Person],
    timelines: Timelines,
    times: np.ndarray,
    cfg: SimConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Yaw and pitch (radians, pitch down positive) of a head at each frame, (N,) each;
    a gaze shift follows a first-order lag that settles in about ``gaze_shift_s``."""
    segs = timelines.gaze[person.id]
    robot = people[ROBOT_ID].head

    def aim(target: str) -> np.ndarray:
        if target == GAZE_NONE:
            if person.id == ROBOT_ID:
                return np.array([0.0, 0.0])
            to_robot, _ = _direction(person.head, robot)
            side = 1.0 if person.head[1] >= 0 else -1.0  # turn outward, away from the group
            return np.array([to_robot + side * NONE_YAW, NONE_PITCH])
        return np.array(_direction(person.head, people[target].head))

    wanted = np.empty((len(segs), 2))
    for j, s in enumerate(segs):
        a = aim(s.target)
        if s.blend > 0:
            a = (1 - s.blend) * a + s.blend * aim(s.alt)
        wanted[j] = a
    idx = np.searchsorted([s.t0 for s in segs], times, side="right") - 1
    target = wanted[np.clip(idx, 0, None)]  # (N, 2)
    tau = float(np.mean(cfg.gaze_shift_s)) / 3.0
    alpha = 1.0 - np.exp(-(1.0 / cfg.fps) / tau)
    out = np.empty_like(target)
    out[0] = target[0]
    for k in range(1, len(target)):
        out[k] = out[k - 1] + alpha * (target[k] - out[k - 1])
    return out[:, 0], out[:, 1]


def mouth_levels(
    pid: str, events: list[MouthEvent], times: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Mouth opening (or the robot's light) in [0, 1] at each frame, (N,)."""
    level = np.zeros(len(times))
    for m in events:
        if m.who != pid:
            continue
        sel = (times >= m.t0) & (times <= m.t1)
        if m.hz == 0.0:
            level[sel] = np.maximum(level[sel], 0.35)
            continue
        wave = 0.5 + 0.5 * np.sin(2 * np.pi * m.hz * times[sel] + m.phase)
        level[sel] = np.clip(wave + rng.normal(0, 0.2, int(sel.sum())), 0.0, 1.0)
    return level


class _HeadTracks:
    """Everything drawn for one head in one camera, for all frames, in fixed-point pixels."""

    def __init__(
        self,
        cam: CameraModel,
        p: Person,
        yaw: np.ndarray,
        pitch: np.ndarray,
        level: np.ndarray,
        robot: bool,
    ):
        n = len(yaw)
        d = np.stack(
            [np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)], axis=-1
        )  # (N, 3) facing direction
        right = np.cross(d, UP)
        right /= np.linalg.norm(right, axis=-1, keepdims=True)  # (N, 3)
        up = np.cross(right, d)  # (N, 3)
        rad = ROBOT_HEAD_R if robot else HEAD_R

        def at(a: float, b: float, c: float) -> np.ndarray:
            return p.head + rad * (a * d + b * right + c * up)  # (N, 3)

        to_cam = cam.position - p.head
        to_cam = to_cam / np.linalg.norm(to_cam)
        uv, z = cam.project(p.head)
        self.r = max(1, int(round(cam.fx * rad / float(z) * ONE)))
        self.centre = tuple(int(round(c * ONE)) for c in uv)
        self.depth = float(z)
        self.level = level
        self.robot = robot
        facing = d @ to_cam  # (N,) 1 = faces the camera

        def fixed(points: np.ndarray) -> np.ndarray:
            return np.round(cam.project(points)[0] * ONE).astype(np.int64)  # (N, 2)

        self.hair = fixed(at(-0.35, 0.0, 0.3))
        self.face = fixed(at(0.4, 0.0, -0.05))
        self.face_vis = facing > -0.35
        self.eyes = [fixed(at(0.8, s * 0.4, 0.2)) for s in (-1.0, 1.0)]
        self.eyes_vis = [
            (np.cos(0.45) * d + s * np.sin(0.45) * right) @ to_cam > 0.15 for s in (-1.0, 1.0)
        ]
        self.nose = fixed(at(1.05, 0.0, -0.1))
        self.mouth = fixed(at(0.85, 0.0, -0.5))
        self.mouth_vis = facing > 0.2
        self.light = fixed(p.head + np.array([0.0, 0.0, rad * 0.95])[None, :].repeat(n, 0))
        self.colors = p

    def draw(self, img: np.ndarray, k: int) -> None:
        r, c = self.r, self.colors
        if self.robot:
            cv2.circle(img, self.centre, r, c.skin, -1, cv2.LINE_AA, SHIFT)
            if self.face_vis[k]:
                cv2.circle(img, tuple(self.face[k]), int(r * 0.7), c.hair, -1, cv2.LINE_AA, SHIFT)
                for e, vis in zip(self.eyes, self.eyes_vis, strict=True):
                    if vis[k]:
                        cv2.circle(
                            img,
                            tuple(e[k]),
                            max(ONE, r // 5),
                            (255, 230, 120),
                            -1,
                            cv2.LINE_AA,
                            SHIFT,
                        )
            lit = self.level[k]
            glow = (int(40 + 40 * lit), int(60 + 160 * lit), int(70 + 185 * lit))  # BGR orange
            axes = (max(ONE, int(r * 0.55)), max(ONE, int(r * 0.32)))
            cv2.ellipse(img, tuple(self.light[k]), axes, 0, 0, 360, glow, -1, cv2.LINE_AA, SHIFT)
            return
        cv2.circle(img, tuple(self.hair[k]), r, c.hair, -1, cv2.LINE_AA, SHIFT)
        if self.face_vis[k]:
            cv2.circle(img, tuple(self.face[k]), int(r * 0.82), c.skin, -1, cv2.LINE_AA, SHIFT)
        er = max(ONE // 2, r // 6)
        for e, vis in zip(self.eyes, self.eyes_vis, strict=True):
            if vis[k]:
                cv2.circle(img, tuple(e[k]), er, (30, 25, 20), -1, cv2.LINE_AA, SHIFT)
        if self.mouth_vis[k]:
            cv2.circle(img, tuple(self.nose[k]), er, (90, 120, 170), -1, cv2.LINE_AA, SHIFT)
            open_ = self.level[k]
            axes = (max(ONE, int(r * 0.32)), max(ONE // 2, int(r * (0.07 + 0.38 * open_))))
            colour = (40, 30, 120) if open_ > 0.05 else (80, 90, 160)
            cv2.ellipse(img, tuple(self.mouth[k]), axes, 0, 0, 360, colour, -1, cv2.LINE_AA, SHIFT)


def _box(
    cam: CameraModel,
    img: np.ndarray,
    mask: np.ndarray,
    corners: list[np.ndarray],
    colour: tuple[int, int, int],
) -> None:
    """Fill the convex hull of projected 3-D points (a body part) into image and mask."""
    uv, _ = cam.project(np.array(corners))
    hull = cv2.convexHull(np.round(uv * ONE).astype(np.int32))
    cv2.fillConvexPoly(img, hull, colour, cv2.LINE_AA, SHIFT)
    cv2.fillConvexPoly(mask, hull, 255, cv2.LINE_8, SHIFT)


def _body_corners(
    centre: np.ndarray, facing: float, half_w: float, half_d: float, z0: float, z1: float
) -> list[np.ndarray]:
    f = np.array([np.cos(facing), np.sin(facing), 0.0])
    s = np.array([-f[1], f[0], 0.0])
    return [
        centre + a * half_d * f + b * half_w * s + np.array([0, 0, z])
        for a in (-1, 1)
        for b in (-1, 1)
        for z in (z0, z1)
    ]


class Renderer:
    """Renders frame ``k`` of either camera to JPEG bytes."""

    def __init__(
        self,
        cfg: SimConfig,
        people: dict[str, Person],
        timelines: Timelines,
        n_frames: int,
        rng: np.random.Generator,
    ):
        self.cfg = cfg
        self.cams = make_cameras(cfg)
        times = np.arange(n_frames) / cfg.fps
        self.gain = 1.0 + float(rng.uniform(-cfg.lighting_jitter, cfg.lighting_jitter))
        self.params = [int(cv2.IMWRITE_JPEG_QUALITY), cfg.jpeg_quality]
        angles = {pid: head_angles(p, people, timelines, times, cfg) for pid, p in people.items()}
        levels = {pid: mouth_levels(pid, timelines.mouths, times, rng) for pid in people}
        self.people, self.angles, self.levels = people, angles, levels  # for the faces topics
        self.tracks: dict[str, list[_HeadTracks]] = {}
        self.backgrounds: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for name, cam in self.cams.items():
            tracks = [
                _HeadTracks(cam, p, *angles[pid], levels[pid], pid == ROBOT_ID)
                for pid, p in people.items()
                if not (name == CAMERA_EYE and pid == ROBOT_ID)
            ]
            self.tracks[name] = sorted(tracks, key=lambda t: -t.depth)  # far heads first
            self.backgrounds[name] = self._background(cam, people)
        self.noise = [self._noise(cam, rng) for cam in self.cams.values()]
        self.noise_pick = rng.integers(0, len(self.noise[0][0]), size=(n_frames, 2))
        self.passers = self._passers(n_frames, rng)

    def _background(
        self, cam: CameraModel, people: dict[str, Person]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h, w = cam.height, cam.width
        bg = np.empty((h, w, 3), np.uint8)
        bg[:] = (150, 160, 170)  # wall
        horizon = cam.project(np.array([12.0, 0.0, 0.0]))[0][1]
        bg[int(np.clip(horizon, 0, h)) :] = (95, 110, 120)  # floor
        bodies = np.zeros_like(bg)
        mask = np.zeros((h, w), np.uint8)
        order = sorted((p for p in people.values()), key=lambda p: -float(cam.project(p.head)[1]))
        for p in order:
            x, y, zh = p.head
            if p.id == ROBOT_ID:
                base = np.array([x, y, 0.0])
                _box(
                    cam, bodies, mask, _body_corners(base, 0.0, 0.18, 0.18, 0.0, 0.45), (70, 70, 80)
                )  # stand
                _box(
                    cam,
                    bodies,
                    mask,
                    _body_corners(base, 0.0, 0.13, 0.1, 0.45, zh - 0.1),
                    (235, 235, 240),
                )
                continue
            facing = float(np.arctan2(-y, -x))
            base = np.array([x, y, 0.0])
            _box(
                cam,
                bodies,
                mask,
                _body_corners(base, facing, 0.12, 0.08, 0.0, zh - 0.75),
                (60, 50, 45),
            )  # legs
            _box(
                cam,
                bodies,
                mask,
                _body_corners(base, facing, 0.2, 0.11, zh - 0.78, zh - 0.14),
                p.shirt,
            )
        return bg, bodies, mask.astype(bool)

    def _noise(self, cam: CameraModel, rng: np.random.Generator) -> tuple[list, list]:
        pos, neg = [], []
        for _ in range(8):
            n = rng.normal(0, self.cfg.pixel_noise, (cam.height, cam.width, 3))
            pos.append(np.clip(n, 0, 255).astype(np.uint8))
            neg.append(np.clip(-n, 0, 255).astype(np.uint8))
        return pos, neg

    def _passers(self, n_frames: int, rng: np.random.Generator) -> list[tuple[int, int, float]]:
        """(first frame, frames, direction) of passers-by behind the group."""
        out = []
        p_frame = self.cfg.passer_by_rate / self.cfg.fps
        k = 0
        while k < n_frames:
            if rng.random() < p_frame:
                frames = int(self.cfg.fps * rng.uniform(3, 6))
                out.append((k, frames, float(rng.choice([-1.0, 1.0]))))
                k += frames
            k += 1
        return out

    def _draw_passer(self, img: np.ndarray, cam: CameraModel, k: int) -> None:
        for k0, frames, direction in self.passers:
            if k0 <= k < k0 + frames:
                s = (k - k0) / frames
                pos = np.array([3.8, direction * (3.0 - 6.0 * s), 0.0])
                uv, z = cam.project(np.stack([pos + [0, 0, 1.6], pos + [0, 0, 0.9]]))
                r = max(2, int(cam.fx * 0.13 / z[0]))
                pts = np.round(uv).astype(int)
                cv2.line(img, tuple(pts[0]), tuple(pts[1]), (110, 115, 125), 2 * r)
                cv2.circle(img, tuple(pts[0]), r, (120, 130, 150), -1)

    def render(self, camera: str, k: int) -> bytes:
        bg, bodies, mask = self.backgrounds[camera]
        img = bg.copy()
        if camera == CAMERA_SCENE:
            self._draw_passer(img, self.cams[camera], k)
        np.copyto(img, bodies, where=mask[..., None])
        for t in self.tracks[camera]:
            t.draw(img, k)
        pos, neg = self.noise[0 if camera == CAMERA_SCENE else 1]
        j = int(self.noise_pick[k, 0 if camera == CAMERA_SCENE else 1])
        img = cv2.subtract(cv2.add(img, pos[j]), neg[j])
        if self.gain != 1.0:
            img = cv2.convertScaleAbs(img, alpha=self.gain)
        ok, buf = cv2.imencode(".jpg", img, self.params)
        if not ok:
            raise RuntimeError("OpenCV could not encode a JPEG frame")
        return buf.tobytes()

    def render_raw(self, camera: str, k: int) -> np.ndarray:
        """The decoded frame (for checks and previews)."""
        return cv2.imdecode(np.frombuffer(self.render(camera, k), np.uint8), cv2.IMREAD_COLOR)
