"""Camera calibration for ``record import --calibration FILE``: intrinsics and pose.

One file, OpenCV's YAML (as ``cv2.FileStorage`` writes it) or JSON, with a map per
camera (``scene``, ``robot_eye``)::

    scene:
      camera_matrix: !!opencv-matrix {rows: 3, cols: 3, dt: d,
                                      data: [600, 0, 320, 0, 600, 240, 0, 0, 1]}
      image_width: 640          # optional: the size the intrinsics are for
      image_height: 480
      position: [0.0, -1.5, 1.4]   # metres, in the participants' frame
      look_at: [1.2, 0.0, 1.1]

``fx, fy, cx, cy`` may be given instead of ``camera_matrix``. Lens distortion is not
modelled: give undistorted video. Every value is checked (finite, in range) and each
problem is one line naming the camera and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from mhri_replay.core.constants import CAMERA_TOPICS
from mhri_replay.core.errors import InputError
from mhri_replay.core.files import read_input
from mhri_replay.core.limits import MAX_CALIBRATION_BYTES
from mhri_replay.logs.format import Camera

HINT = "see docs/import.md, 'Camera calibration'"
MAX_FOCAL_PX = 100_000.0
MAX_DISTANCE_M = 1_000.0


@dataclass(frozen=True)
class Calibration:
    """One camera's pinhole intrinsics (pixels, for ``size``) and pose (metres)."""

    fx: float
    fy: float
    cx: float
    cy: float
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    size: tuple[int, int] | None = None  # (width, height) the intrinsics are for

    def applied(self, camera: Camera, where: str) -> Camera:
        """``camera`` with this calibration, the intrinsics scaled to its frame size."""
        sx = sy = 1.0
        if self.size is not None:
            sx, sy = camera.width / self.size[0], camera.height / self.size[1]
        out = replace(
            camera,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=self.cx * sx,
            cy=self.cy * sy,
            position=self.position,
            look_at=self.look_at,
        )
        if not (0 <= out.cx <= out.width and 0 <= out.cy <= out.height):
            raise InputError(
                f"camera '{camera.name}': principal point ({out.cx:.1f}, "
                f"{out.cy:.1f}) lies outside its {out.width}x{out.height} frames",
                where,
                "give image_width and image_height the intrinsics are for",
            )
        if out.project(self.look_at) is None:
            raise InputError(
                f"camera '{camera.name}' looks straight up or down",
                where,
                "the pose needs a horizon: move look_at off the vertical",
            )
        return out


def _number(node, key: str, where: str) -> float:
    if not (node.isInt() or node.isReal()):
        raise InputError(f"'{key}' holds something that is not a number", where, HINT)
    return float(node.real())


def _numbers(node, key: str, n: int, where: str) -> list[float]:
    """``n`` numbers from a sequence, an ``!!opencv-matrix`` map or (``n`` = 1) a scalar.
    A matrix's rows, cols and data are read as nodes and checked against ``n`` before
    anything is built (OpenCV's own ``mat()`` would allocate what rows x cols claim)."""
    if node.isNone():
        raise InputError(f"'{key}' is missing", where, HINT)
    if node.isMap():  # !!opencv-matrix {rows, cols, dt, data}, !!opencv-nd-matrix {sizes, ...}
        sizes = node.getNode("sizes")
        if sizes.isSeq():
            if sizes.size() > 8:
                raise InputError(f"'{key}' has {sizes.size()} dimensions", where, HINT)
            dims = [_number(sizes.at(i), f"{key}.sizes", where) for i in range(sizes.size())]
        else:
            dims = [_number(node.getNode(k), f"{key}.{k}", where) for k in ("rows", "cols")]
        node = node.getNode("data")
        if math.prod(dims) != n or not node.isSeq():
            raise InputError(
                f"'{key}' must be a matrix of {n} numbers, not {'x'.join(f'{d:g}' for d in dims)}",
                where,
                HINT,
            )
    if node.isSeq():
        if node.size() != n:
            raise InputError(f"'{key}' must hold {n} numbers, not {node.size()}", where, HINT)
        vals = [_number(node.at(i), key, where) for i in range(n)]
    elif n == 1:
        vals = [_number(node, key, where)]
    else:
        raise InputError(f"'{key}' must hold {n} numbers, not 1", where, HINT)
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f"'{key}' holds a value that is not finite ({vals})", where, HINT)
    return vals


def _camera(node, name: str, path: Path) -> Calibration:
    where = f"{path}: {name}"
    if not node.isMap():
        raise InputError(f"camera '{name}' is not a map of calibration values", where, HINT)
    if not node.getNode("camera_matrix").isNone():
        k = _numbers(node.getNode("camera_matrix"), "camera_matrix", 9, where)
        if [k[1], k[3], k[6], k[7], k[8]] != [0.0, 0.0, 0.0, 0.0, 1.0]:
            raise InputError(
                "'camera_matrix' is not a pinhole matrix [fx 0 cx; 0 fy cy; 0 0 1]", where, HINT
            )
        fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    else:
        fx, fy, cx, cy = (
            _numbers(node.getNode(key), key, 1, where)[0] for key in ("fx", "fy", "cx", "cy")
        )
    for key, v in (("fx", fx), ("fy", fy)):
        if not 0 < v <= MAX_FOCAL_PX:
            raise InputError(
                f"focal length {key} = {v} is out of range",
                where,
                f"give pixels in (0, {MAX_FOCAL_PX:.0f}]",
            )
    size = None
    if not node.getNode("image_width").isNone() or not node.getNode("image_height").isNone():
        w = _numbers(node.getNode("image_width"), "image_width", 1, where)[0]
        h = _numbers(node.getNode("image_height"), "image_height", 1, where)[0]
        if not (16 <= w <= 16384 and 16 <= h <= 16384 and w == int(w) and h == int(h)):
            raise InputError(
                f"image size {w}x{h} is out of range", where, "whole pixels, 16 to 16384 a side"
            )
        size = (int(w), int(h))
    pos = tuple(_numbers(node.getNode("position"), "position", 3, where))
    look = tuple(_numbers(node.getNode("look_at"), "look_at", 3, where))
    for key, p in (("position", pos), ("look_at", look)):
        if max(abs(v) for v in p) > MAX_DISTANCE_M:
            raise InputError(
                f"'{key}' {p} is more than {MAX_DISTANCE_M:.0f} m away",
                where,
                "positions are metres in the participants' frame",
            )
    if math.dist(pos, look) < 1e-3:
        raise InputError(
            "'look_at' is the camera's own position", where, "give the point the camera faces"
        )
    return Calibration(fx, fy, cx, cy, pos, look, size)  # type: ignore[arg-type]


def load_calibration(path: Path) -> dict[str, Calibration]:
    """Camera name -> calibration, for the cameras the file names. The file is read by
    ``core.files`` (a regular file of at most ``MAX_CALIBRATION_BYTES``) and parsed from
    memory; an error of OpenCV's parser is one line, never a traceback."""
    import cv2

    where = str(path)
    try:
        text = read_input(path, "calibration file", MAX_CALIBRATION_BYTES).decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("the calibration file is not UTF-8 text", where, HINT) from None
    try:
        fs = cv2.FileStorage(
            text,
            cv2.FILE_STORAGE_READ
            | cv2.FILE_STORAGE_MEMORY
            | (cv2.FILE_STORAGE_FORMAT_JSON if path.suffix == ".json" else 0),
        )
    except (cv2.error, SystemError):  # OpenCV 5 wraps its parse errors in SystemError
        raise InputError("not an OpenCV YAML or JSON file OpenCV can parse", where, HINT) from None
    try:
        if not fs.isOpened():
            raise InputError("not an OpenCV YAML or JSON file", where, HINT)
        root = fs.root()
        if not root.isMap():
            raise InputError("the calibration file is not a map of cameras", where, HINT)
        keys = list(root.keys())  # a FileNode's names, not a dict
        names = [n for n in keys if n in CAMERA_TOPICS]
        unknown = [n for n in keys if n not in CAMERA_TOPICS]
        if unknown:
            raise InputError(
                f"unknown camera {unknown[:8]}", where, f"cameras: {', '.join(CAMERA_TOPICS)}"
            )
        if not names:
            raise InputError("the file calibrates no camera", where, HINT)
        return {n: _camera(root.getNode(n), n, path) for n in names}
    except (cv2.error, SystemError) as e:
        raise InputError(
            f"OpenCV cannot read a value of the calibration file "
            f"({' '.join(str(e).split())[-160:]})",
            where,
            HINT,
        ) from None
    finally:
        fs.release()
