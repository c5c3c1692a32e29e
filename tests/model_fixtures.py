"""Tiny annotated sessions for the model's tests, written with the project's own writer.

Each session has the robot and two humans (or as many as asked). The speaker of a
human utterance has a bright mouth in their part of both cameras' frames;
"robot can you ..." utterances are addressed to the robot and get a response to the
speaker (the robot answers next), the others do not. Cues live in video and text,
so a short training run has something to learn.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mhri_replay.core.constants import CAMERA_EYE, CAMERA_SCENE
from mhri_replay.core.vocabulary import GAZE_CONSISTENCY, GAZE_NONE
from mhri_replay.logs.format import Annotation, Camera, Participant, SessionInfo, Utterance
from mhri_replay.logs.writer import SessionWriter

T0 = 1_700_000_000_000_000_000
FPS = 5


def info(session_id: str, humans: int = 2) -> SessionInfo:
    people = [Participant("robot", "robot", "Robot")]
    people += [Participant(h, "human", h, (1.1, 0.5 - i, 1.6)) for i, h in
               enumerate("ABCD"[:humans])]
    cams = (Camera(CAMERA_SCENE, "/camera/scene/compressed", 80, 60, FPS, fx=40.0, fy=40.0,
                   cx=40.0, cy=30.0, position=(-1.0, 0.0, 1.6), look_at=(1.0, 0.0, 1.6)),
            Camera(CAMERA_EYE, "/camera/robot_eye/compressed", 64, 48, FPS, fx=30.0, fy=30.0,
                   cx=32.0, cy=24.0, position=(0.1, 0.0, 0.9), look_at=(1.1, 0.0, 1.4)))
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
    inf = info(path.stem, humans)
    ids = [p.id for p in inf.humans]
    plan: list[tuple[str, str, bool]] = []  # (speaker, text, addressed to the robot)
    while len(plan) < n_utts:
        who = ids[int(rng.integers(len(ids)))]
        if rng.random() < 0.5:
            plan += [(who, "robot can you tell me where the shop is", True),
                     ("robot", "the shop is on the second floor", False)]
        else:
            other = ids[(ids.index(who) + 1) % len(ids)]
            plan.append((who, f"hey {other} what do you think", False))
    utts, anns, t = [], {}, T0 + 500_000_000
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
    for ft in range(T0, t + 500_000_000, 1_000_000_000 // FPS):
        speaking = next((ids.index(u.speaker) for u in utts
                         if u.start_ns <= ft <= u.end_ns and u.speaker != "robot"), None)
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
