"""The synthetic logs of the tests, written with the project's own writer: one factory.

- ``write_log``: both cameras, one utterance every ``utterance_s`` s rotating over the
  humans and the robot, an annotation for each, optional microphone (``MadeLog`` keeps
  everything that went in); ``conftest.make_log`` is its fixture.
- ``write_session`` / ``write_corpus``: tiny sessions a short training run can learn
  from (the model's tests). The speaker of a human utterance has a bright mouth in their
  part of both cameras' frames; "robot can you ..." utterances are addressed to the robot
  and get a response to the speaker (the robot answers next), the others do not.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mhri_replay.core.constants import CAMERA_EYE, CAMERA_SCENE
from mhri_replay.core.vocabulary import GAZE_CONSISTENCY, GAZE_NONE
from mhri_replay.logs.format import Annotation, Camera, Participant, SessionInfo, Utterance
from mhri_replay.logs.writer import SessionWriter

T0_NS = 1_700_000_000_000_000_000  # 2023-11-14, so that times look like real capture times


@dataclass
class MadeLog:
    """A log written by ``make_log`` and everything that went into it."""

    path: Path
    info: SessionInfo
    frames: list[tuple[str, int, bytes]]  # (camera, capture time, jpeg), in write order
    utterances: list[Utterance]
    annotations: dict[str, Annotation]  # by utterance id
    audio: list[tuple[int, bytes]] = field(default_factory=list)


def _jpeg(camera: str, i: int, size: tuple[int, int], rng: np.random.Generator) -> bytes:
    w, h = size
    img = np.full((h, w, 3), 40 if camera == "scene" else 90, np.uint8)  # (H, W, 3)
    x = int((i * 3) % w)
    cv2.circle(img, (x, h // 2), max(2, h // 6), (0, 200, 255), -1)
    img[rng.integers(0, h), :, 1] = 255  # a line that makes every frame differ
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 70])
    assert ok
    return buf.tobytes()


def write_log(
    path: Path,
    seconds: float = 4.0,
    fps: float = 10.0,
    size=(64, 48),
    humans: int = 2,
    annotate: bool = True,
    audio: bool = False,
    seed: int = 0,
    utterance_s: float = 1.2,
    chunk_seconds: float = 1.0,
) -> MadeLog:
    """Both cameras at ``fps``, one utterance every ``utterance_s`` s rotating over the
    humans and the robot, an annotation for each, written in log-time order."""
    from mhri_replay.core.constants import SOURCE_SIMULATED
    from mhri_replay.core.vocabulary import GAZE_CATEGORIES
    from mhri_replay.logs.format import Annotation, Camera, Participant, SessionInfo, Utterance
    from mhri_replay.logs.writer import SessionWriter

    rng = np.random.default_rng(seed)
    ids = [chr(ord("A") + k) for k in range(humans)]
    parts = tuple(
        [
            Participant(p, "human", f"Person {p}", (1.5, 0.6 * (k - 0.5), 0.0))
            for k, p in enumerate(ids)
        ]
        + [Participant("robot", "robot", "Robot")]
    )
    w, h = size
    cams = tuple(
        Camera(name, topic, w, h, fps, f"{name} camera", fx=w, fy=w, cx=w / 2, cy=h / 2)
        for name, topic in (
            ("scene", "/camera/scene/compressed"),
            ("robot_eye", "/camera/robot_eye/compressed"),
        )
    )
    info = SessionInfo(
        f"test-{seed}",
        "task",
        parts,
        cams,
        source="simulated",
        created="2023-11-14T22:13:20Z",
        extra={"seed": seed},
    )
    period = int(1e9 / fps)
    n_frames = int(seconds * fps)
    speakers = [*ids, "robot"]
    utts, anns = [], {}
    t, k = T0_NS + period // 2, 0
    while t + int(utterance_s * 0.8e9) < T0_NS + (n_frames - 1) * period:
        spk = speakers[k % len(speakers)]
        u = Utterance(
            f"u{k:03d}",
            t,
            t + int(utterance_s * 0.8e9),
            spk,
            f"utterance {k} é",
            SOURCE_SIMULATED,
            round(float(rng.uniform(0.5, 1)), 3),
        )
        others = [p for p in speakers if p != spk]
        respond = spk != "robot" and bool(k % 2)
        anns[u.id] = Annotation(
            u.id,
            spk,
            tuple(others),
            others[0],
            None if spk == "robot" else GAZE_CATEGORIES[k % 3],
            respond,
            (spk,) if respond else (),
        )
        utts.append(u)
        t += int(utterance_s * 1e9)
        k += 1
    frames = [
        (cam, T0_NS + i * period, _jpeg(cam, i, size, rng))
        for i in range(n_frames)
        for cam in ("scene", "robot_eye")
    ]
    events: list[tuple[int, int, str, Any]] = [(ft, 0, "frame", (c, ft, j)) for c, ft, j in frames]
    blocks: list[tuple[int, bytes]] = []
    if audio:
        block = 1600  # 0.1 s at 16 kHz
        for b in range(int(seconds * 10)):
            pcm = (rng.normal(0, 800, block)).astype("<i2").tobytes()
            blocks.append((T0_NS + b * 100_000_000, pcm))
        events += [(bt, 1, "audio", (bt, pcm)) for bt, pcm in blocks]
    events += [(u.end_ns, 2, "utt", u) for u in utts]
    events.sort(key=lambda e: (e[0], e[1]))
    with SessionWriter(path, info, chunk_seconds=chunk_seconds) as wr:
        for _, _, kind, x in events:
            if kind == "frame":
                wr.write_image(*x)
            elif kind == "audio":
                wr.write_audio(x[0], x[1], 16000)
            else:
                wr.write_utterance(x)
                if annotate:
                    wr.write_annotation(anns[x.id], x.end_ns)
    return MadeLog(path, info, frames, utts, anns if annotate else {}, blocks)


# --- tiny sessions the model can learn from ------------------------------------------------
FPS = 5  # the learnable sessions' cameras


def learnable_info(session_id: str, humans: int = 2) -> SessionInfo:
    people = [Participant("robot", "robot", "Robot")]
    people += [
        Participant(h, "human", h, (1.1, 0.5 - i, 1.6)) for i, h in enumerate("ABCD"[:humans])
    ]
    cams = (
        Camera(
            CAMERA_SCENE,
            "/camera/scene/compressed",
            80,
            60,
            FPS,
            fx=40.0,
            fy=40.0,
            cx=40.0,
            cy=30.0,
            position=(-1.0, 0.0, 1.6),
            look_at=(1.0, 0.0, 1.6),
        ),
        Camera(
            CAMERA_EYE,
            "/camera/robot_eye/compressed",
            64,
            48,
            FPS,
            fx=30.0,
            fy=30.0,
            cx=32.0,
            cy=24.0,
            position=(0.1, 0.0, 0.9),
            look_at=(1.1, 0.0, 1.4),
        ),
    )
    return SessionInfo(session_id, "task", tuple(people), cams, source="simulated")


def frame(w: int, h: int, speaker: int | None, n_humans: int, rng: np.random.Generator) -> bytes:
    img = rng.integers(0, 40, (h, w), dtype=np.uint8)
    for i in range(n_humans):
        cx = int((i + 0.5) * w / n_humans)
        cv2.circle(img, (cx, h // 3), h // 6, 120, -1)
        if speaker == i:
            cv2.rectangle(img, (cx - 3, h // 3 + 2), (cx + 3, h // 3 + 5), 255, -1)
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    assert ok
    return buf.tobytes()


def write_session(path: Path, seed: int, n_utts: int = 8, humans: int = 2) -> Path:
    rng = np.random.default_rng(seed)
    inf = learnable_info(path.stem, humans)
    ids = [p.id for p in inf.humans]
    plan: list[tuple[str, str, bool]] = []  # (speaker, text, addressed to the robot)
    while len(plan) < n_utts:
        who = ids[int(rng.integers(len(ids)))]
        if rng.random() < 0.5:
            plan += [
                (who, "robot can you tell me where the shop is", True),
                ("robot", "the shop is on the second floor", False),
            ]
        else:
            other = ids[(ids.index(who) + 1) % len(ids)]
            plan.append((who, f"hey {other} what do you think", False))
    utts, anns, t = [], {}, T0_NS + 500_000_000
    for k, (who, text, to_robot) in enumerate(plan[:n_utts]):
        dur = int(rng.uniform(1.0, 2.0) * 1e9)
        u = Utterance(f"u{k:03d}", t, t + dur, who, text, "simulated")
        others = [p for p in ids if p != who] or ["robot"]
        if who == "robot":
            ann = Annotation(u.id, who, tuple(ids), GAZE_NONE, None, False, ())
        elif to_robot:
            ann = Annotation(u.id, who, ("robot",), "robot", GAZE_CONSISTENCY, True, (who,))
        else:
            ann = Annotation(u.id, who, tuple(others), others[0], GAZE_CONSISTENCY, False, ())
        utts.append(u)
        anns[u.id] = ann
        t += dur + 300_000_000
    events: list[tuple[int, int, object]] = []
    for ft in range(T0_NS, t + 500_000_000, 1_000_000_000 // FPS):
        speaking = next(
            (
                ids.index(u.speaker)
                for u in utts
                if u.start_ns <= ft <= u.end_ns and u.speaker != "robot"
            ),
            None,
        )
        events.append((ft, 0, speaking))
    events += [(u.end_ns, 1, u) for u in utts]
    events.sort(key=lambda e: (e[0], e[1]))
    with SessionWriter(path, inf) as w:
        for ft, kind, obj in events:
            if kind == 0:
                w.write_image(CAMERA_SCENE, ft, frame(80, 60, obj, humans, rng))
                w.write_image(CAMERA_EYE, ft, frame(64, 48, obj, humans, rng))
            else:
                w.write_utterance(obj)
                w.write_annotation(anns[obj.id], obj.end_ns)
    return path


def write_corpus(folder: Path, n: int = 3, n_utts: int = 8, humans: int = 2) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    return [write_session(folder / f"tiny_{i:02d}.mcap", i, n_utts, humans) for i in range(n)]
