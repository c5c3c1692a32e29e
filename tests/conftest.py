"""Shared fixtures. Tests build their data in tmp_path with the project's own writers."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLE_LOGS = REPO / "mhri_replay" / "sample_logs"
REAL = REPO / "tests" / "data" / "real"  # real files made outside this project (README there)


@pytest.fixture
def repo() -> Path:
    return REPO


# --- a small synthetic session, written with the project's own writer ----------------------
T0_NS = 1_700_000_000_000_000_000  # 2023-11-14, so that times look like real capture times


@dataclass
class MadeLog:
    """A log written by ``make_log`` and everything that went into it."""

    path: Path
    info: Any
    frames: list[tuple[str, int, bytes]]  # (camera, capture time, jpeg), in write order
    utterances: list[Any]
    annotations: dict[str, Any]
    audio: list[tuple[int, bytes]] = field(default_factory=list)


def _jpeg(camera: str, i: int, size: tuple[int, int], rng: np.random.Generator) -> bytes:
    import cv2

    w, h = size
    img = np.full((h, w, 3), 40 if camera == "scene" else 90, np.uint8)  # (H, W, 3)
    x = int((i * 3) % w)
    cv2.circle(img, (x, h // 2), max(2, h // 6), (0, 200, 255), -1)
    img[rng.integers(0, h), :, 1] = 255  # a line that makes every frame differ
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 70])
    assert ok
    return buf.tobytes()


def write_log(path: Path, seconds: float = 4.0, fps: float = 10.0, size=(64, 48),
              humans: int = 2, annotate: bool = True, audio: bool = False,
              seed: int = 0, utterance_s: float = 1.2, chunk_seconds: float = 1.0) -> MadeLog:
    """Both cameras at ``fps``, one utterance every ``utterance_s`` s rotating over the
    humans and the robot, an annotation for each, written in log-time order."""
    from mhri_replay.core.constants import SOURCE_SIMULATED
    from mhri_replay.core.vocabulary import GAZE_CATEGORIES
    from mhri_replay.logs.format import Annotation, Camera, Participant, SessionInfo, Utterance
    from mhri_replay.logs.writer import SessionWriter

    rng = np.random.default_rng(seed)
    ids = [chr(ord("A") + k) for k in range(humans)]
    parts = tuple([Participant(p, "human", f"Person {p}", (1.5, 0.6 * (k - 0.5), 0.0))
                   for k, p in enumerate(ids)] + [Participant("robot", "robot", "Robot")])
    w, h = size
    cams = tuple(Camera(name, topic, w, h, fps, f"{name} camera", fx=w, fy=w, cx=w / 2,
                        cy=h / 2)
                 for name, topic in (("scene", "/camera/scene/compressed"),
                                     ("robot_eye", "/camera/robot_eye/compressed")))
    info = SessionInfo(f"test-{seed}", "task", parts, cams, source="simulated",
                       created="2023-11-14T22:13:20Z", extra={"seed": seed})
    period = int(1e9 / fps)
    n_frames = int(seconds * fps)
    speakers = [*ids, "robot"]
    utts, anns = [], {}
    t, k = T0_NS + period // 2, 0
    while t + int(utterance_s * 0.8e9) < T0_NS + (n_frames - 1) * period:
        spk = speakers[k % len(speakers)]
        u = Utterance(f"u{k:03d}", t, t + int(utterance_s * 0.8e9), spk, f"utterance {k} é",
                      SOURCE_SIMULATED, round(float(rng.uniform(0.5, 1)), 3))
        others = [p for p in speakers if p != spk]
        respond = spk != "robot" and bool(k % 2)
        anns[u.id] = Annotation(u.id, spk, tuple(others), others[0],
                                None if spk == "robot" else GAZE_CATEGORIES[k % 3], respond,
                                (spk,) if respond else ())
        utts.append(u)
        t += int(utterance_s * 1e9)
        k += 1
    frames = [(cam, T0_NS + i * period, _jpeg(cam, i, size, rng))
              for i in range(n_frames) for cam in ("scene", "robot_eye")]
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


@pytest.fixture
def make_log():
    """``make_log(tmp_path, name="s.mcap", **write_log options) -> MadeLog``."""

    def make(folder: Path, name: str = "session.mcap", **kw) -> MadeLog:
        return write_log(Path(folder) / name, **kw)

    return make
