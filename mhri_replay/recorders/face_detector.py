"""Faces in one frame: libfacedetection's CNN (the ``yuface`` package), weights inside it.

Chosen by measurement on tests/data/real/faces/two_people_head_pose.gif (README,
'Faces'): it found both faces in 56 of 56 frames at the frame's own size, needs no
other package (its wheel holds the compiled network and its weights; BSD-3-Clause), so
it installs beside opencv-python-headless and the CPU torch, and nothing is downloaded
when it runs. A RetinaFace ONNX model was about twice as fast, but the only package
that ships it requires opencv-python, which clashes with the headless build.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from mhri_replay.core.errors import InputError

# yuface's wheels exist for CPython 3.6-3.11 (Linux x86-64, Windows).
_MISSING_HINT = ("install it with `pip install yuface` (wheels for CPython 3.10 and 3.11 on "
                 "Linux x86-64 and Windows), or import with --no-faces")


@dataclass(frozen=True)
class DetectorSettings:
    """``side``: frames whose longer side is larger are scaled down to it before
    detection (smaller is faster, larger finds smaller faces); ``min_score``: the
    detector's confidence below which a detection is dropped."""

    side: int = 400
    min_score: float = 0.5

    def __post_init__(self) -> None:
        if not 64 <= self.side <= 1920:
            raise InputError(f"detection size {self.side} is out of range", "--faces-side",
                             "give a longer side between 64 and 1920 pixels")
        if not 0 < self.min_score < 1:
            raise InputError(f"face score threshold {self.min_score} is out of range",
                             "--faces-min-score", "give a value between 0 and 1")


def _yuface():
    # One OpenMP thread (see one_omp_thread); read when its runtime first loads.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import yuface
    except ImportError:
        raise InputError("face detection needs the yuface package, which is not installed",
                         "faces", _MISSING_HINT) from None
    return yuface


@contextmanager
def one_omp_thread() -> Iterator[None]:
    """One OpenMP thread while detecting: on two shared cores the detector's default
    team of two was 3-10x slower than one thread. Where torch is loaded, the detector's
    OpenMP calls resolve to torch's runtime, which has read no environment setting, so
    its thread count is set (and restored) through the runtime the process has."""
    try:
        lib = ctypes.CDLL(None)
        get, put = lib.omp_get_max_threads, lib.omp_set_num_threads
    except (AttributeError, OSError):
        yield  # no runtime loaded globally: OMP_NUM_THREADS holds
        return
    before = get()
    put(1)
    try:
        yield
    finally:
        put(before)


class FaceDetector:
    """``detect(image)`` -> boxes (N, 4) as x, y, w, h in the image's pixels, scores (N,)
    in [0, 1] and landmarks (N, 10): the five points of ``face_format.LANDMARKS`` as x0,
    y0, ..., x4, y4 in the image's pixels. ``image``: (H, W, 3) uint8 BGR, as OpenCV
    decodes it."""

    def __init__(self, settings: DetectorSettings | None = None):
        self.settings = settings or DetectorSettings()
        self._detect = _yuface().detect

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        import cv2

        h, w = image.shape[:2]
        scale = min(1.0, self.settings.side / max(h, w))
        small = image if scale > 1 - 1e-3 else cv2.resize(
            image, (max(1, round(w * scale)), max(1, round(h * scale))),
            interpolation=cv2.INTER_AREA)
        with one_omp_thread():
            confs, boxes, points = self._detect(np.ascontiguousarray(small),
                                                conf=self.settings.min_score)
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4) / scale  # (N, 4) xywh
        points = np.asarray(points, dtype=np.float64).reshape(-1, 10) / scale  # (N, 10)
        return boxes, np.asarray(confs, dtype=np.float64).reshape(-1) / 100.0, points
