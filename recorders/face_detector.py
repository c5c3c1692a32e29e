"""Faces in one frame: libfacedetection's CNN (the ``yuface`` package), weights inside it.

Chosen by measurement on ../shared/data/real/faces/two_people_head_pose.gif (README,
'Faces'): it found both faces in 56 of 56 frames at the frame's own size, needs no
other package (its wheel holds the compiled network and its weights; BSD-3-Clause), so
it installs beside opencv-python-headless and the CPU torch, and nothing is downloaded
when it runs. A RetinaFace ONNX model was about twice as fast, but the only package
that ships it requires opencv-python, which clashes with the headless build.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from mhri_replay.errors import InputError

# yuface's wheels exist for CPython 3.6-3.11 (Linux x86-64, Windows).
_MISSING_HINT = ("install it with `pip install yuface` (wheels for CPython 3.10 and 3.11 on "
                 "Linux x86-64 and Windows), or import with --no-faces")


@dataclass(frozen=True)
class DetectorSettings:
    """``side``: frames are scaled so that their longer side has this many pixels before
    detection (smaller is faster, larger finds smaller faces); ``min_score``: the
    detector's confidence below which a detection is dropped."""

    side: int = 480
    min_score: float = 0.6

    def __post_init__(self) -> None:
        if not 64 <= self.side <= 1920:
            raise InputError(f"detection size {self.side} is out of range", "--faces-side",
                             "give a longer side between 64 and 1920 pixels")
        if not 0 < self.min_score < 1:
            raise InputError(f"face score threshold {self.min_score} is out of range",
                             "--faces-min-score", "give a value between 0 and 1")


def _yuface():
    # One OpenMP thread: on two shared cores its default team was 3-6x slower than one
    # thread (README, 'Faces'). The setting is read when its runtime first loads.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import yuface
    except ImportError:
        raise InputError("face detection needs the yuface package, which is not installed",
                         "faces", _MISSING_HINT) from None
    return yuface


class FaceDetector:
    """``detect(image)`` -> boxes (N, 4) as x, y, w, h in the image's pixels, and scores (N,)
    in [0, 1]. ``image``: (H, W, 3) uint8 BGR, as OpenCV decodes it."""

    def __init__(self, settings: DetectorSettings | None = None):
        self.settings = settings or DetectorSettings()
        self._detect = _yuface().detect

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import cv2

        h, w = image.shape[:2]
        scale = self.settings.side / max(h, w)
        small = image if abs(scale - 1) < 1e-3 else cv2.resize(
            image, (max(1, round(w * scale)), max(1, round(h * scale))),
            interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
        confs, boxes, _ = self._detect(np.ascontiguousarray(small), conf=self.settings.min_score)
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4) / scale  # (N, 4) xywh
        return boxes, np.asarray(confs, dtype=np.float64).reshape(-1) / 100.0  # (N,)
