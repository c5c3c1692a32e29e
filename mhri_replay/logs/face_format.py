"""Face tracks in a log: one ``foxglove.ImageAnnotations`` (protobuf) per camera frame.

Each tracked face of a frame is a ``PointsAnnotation`` of type LINE_LOOP (the box's four
corners, clockwise from the top-left, in the frame's pixels) and a ``TextAnnotation``
at the box's top-left corner reading ``"<participant> #<track>"`` (``"? #<track>"``
for a track no participant was assigned to). Both carry the same three metadata
pairs, ``participant``, ``track`` and ``score``, so that a reader needs no text
parsing, and Foxglove's and Rerun's own importers show the boxes and labels as they
are. A face with landmarks has a third annotation, a ``PointsAnnotation`` of type
POINTS: the five landmarks (``LANDMARKS``, in that order, the frame's pixels), with
the same metadata and ``part`` = ``landmarks``. The message's timestamp (and every
annotation's) is the frame's capture time. docs/log-format.md, 'Faces', is the full
description.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from google.protobuf.message import DecodeError
from mcap_protobuf.schema import build_file_descriptor_set

from mhri_replay.core.constants import SCHEMA_IMAGE_ANNOTATIONS
from mhri_replay.core.errors import LogError
from mhri_replay.core.limits import MAX_IMAGE_SIDE

UNASSIGNED = "?"
# Box outline and label colours, RGBA in [0, 1]: one per track, cycling.
_COLORS = (
    (0.12, 0.47, 0.71),
    (1.0, 0.5, 0.05),
    (0.58, 0.4, 0.74),
    (0.09, 0.75, 0.81),
    (0.74, 0.74, 0.13),
)
# A frame holds at most this many faces; more means a damaged or foreign message.
MAX_FACES = 64
# The five landmarks of a face, in the order the detector gives them (libfacedetection):
# left and right as seen in the image.
LANDMARKS = (
    "eye (image left)",
    "eye (image right)",
    "nose tip",
    "mouth corner (image left)",
    "mouth corner (image right)",
)
N_LANDMARKS = len(LANDMARKS)
PART_LANDMARKS = "landmarks"
# A face's corners and landmarks lie in the frame, or up to a frame's width beyond its
# edge (a face cut by the border): in pixels, within +-MAX_FACE_COORD; a value past it
# (1e308) would overflow the head pose into NaN.
MAX_FACE_COORD = 2 * MAX_IMAGE_SIDE
MAX_TRACK = 2**31 - 1


def _in_frame(values: list[float]) -> bool:
    # NaN fails both comparisons and an infinity the bound: only finite values pass
    return all(-MAX_FACE_COORD <= v <= MAX_FACE_COORD for v in values)


def faces_schema() -> bytes:
    """The schema record's data: the FileDescriptorSet of foxglove.ImageAnnotations."""
    return build_file_descriptor_set(ImageAnnotations).SerializeToString()


@dataclass(frozen=True)
class FaceBox:
    """One tracked face in one frame: the box in pixels (top-left x, y, width, height),
    the track it belongs to, its participant (None when unassigned) and the detector's
    confidence in [0, 1] (of the nearest detection, for a box interpolated between)."""

    track: int
    participant: str | None
    x: float
    y: float
    w: float
    h: float
    score: float
    landmarks: tuple[float, ...] | None = None  # x0, y0, ..., x4, y4 (LANDMARKS), pixels

    @property
    def label(self) -> str:
        return f"{self.participant or UNASSIGNED} #{self.track}"

    @property
    def center(self) -> tuple[float, float]:
        return self.x + self.w / 2, self.y + self.h / 2

    @property
    def pose(self) -> tuple[float, float, float] | None:
        """``head_pose`` of the landmarks; None without landmarks."""
        return None if self.landmarks is None else head_pose(self.landmarks)


def head_pose(landmarks: tuple[float, ...]) -> tuple[float, float, float]:
    """Head-pose proxies from the five landmarks (``LANDMARKS``): yaw, pitch and mouth.

    - yaw in [-1, 1]: (|nose - eye L| - |nose - eye R|) / (|nose - eye L| + |nose - eye R|),
      eyes as seen in the image: 0 facing the camera, positive turned towards the image's
      right (the nose nearer the right eye), near +-1 in profile;
    - pitch in [-1, 1]: where the nose sits between the eyes' and the mouth's heights,
      0 at 0.5 of the way, positive looking down (the nose nearer the mouth);
    - mouth: the mouth's drop below the nose, over the eye-to-mouth height (it grows as
      the mouth opens).
    Ratios of distances, so they do not depend on the face's size in the image."""
    ex0, ey0, ex1, ey1, nx, ny, mx0, my0, mx1, my1 = landmarks
    d0 = math.hypot(nx - ex0, ny - ey0)
    d1 = math.hypot(nx - ex1, ny - ey1)
    yaw = (d0 - d1) / max(d0 + d1, 1e-6)
    eye_y, mouth_y = (ey0 + ey1) / 2, (my0 + my1) / 2
    span = max(mouth_y - eye_y, 1e-6)
    pitch = min(1.0, max(-1.0, 2.0 * ((ny - eye_y) / span - 0.5)))
    mouth = min(1.0, max(0.0, (mouth_y - ny) / span))
    return yaw, pitch, mouth


def encode_faces(t_ns: int, boxes: list[FaceBox]) -> bytes:
    msg = ImageAnnotations()
    for b in boxes:
        r, g, bl = _COLORS[b.track % len(_COLORS)]
        meta = (
            ("participant", b.participant or UNASSIGNED),
            ("track", str(b.track)),
            ("score", f"{b.score:.3f}"),
        )
        p = msg.points.add(type=PointsAnnotation.Type.LINE_LOOP, thickness=2.0)
        p.timestamp.FromNanoseconds(t_ns)
        for x, y in ((b.x, b.y), (b.x + b.w, b.y), (b.x + b.w, b.y + b.h), (b.x, b.y + b.h)):
            p.points.add(x=x, y=y)
        p.outline_color.r, p.outline_color.g, p.outline_color.b, p.outline_color.a = r, g, bl, 1
        t = msg.texts.add(text=b.label, font_size=14.0)
        t.timestamp.FromNanoseconds(t_ns)
        t.position.x, t.position.y = b.x, b.y
        t.text_color.r, t.text_color.g, t.text_color.b, t.text_color.a = 1, 1, 1, 1
        t.background_color.r, t.background_color.g, t.background_color.b = r, g, bl
        t.background_color.a = 0.8
        targets = [p, t]
        if b.landmarks is not None:
            marks = msg.points.add(type=PointsAnnotation.Type.POINTS, thickness=4.0)
            marks.timestamp.FromNanoseconds(t_ns)
            for x, y in zip(b.landmarks[0::2], b.landmarks[1::2], strict=True):
                marks.points.add(x=x, y=y)
            marks.outline_color.r, marks.outline_color.g, marks.outline_color.b = 1.0, 0.95, 0.2
            marks.outline_color.a = 1.0
            marks.metadata.add(key="part", value=PART_LANDMARKS)
            targets.append(marks)
        for target in targets:
            for k, v in meta:
                target.metadata.add(key=k, value=v)
    return msg.SerializeToString()


def decode_faces(data: bytes, where: str) -> list[FaceBox]:
    """The faces of one message, checked: finite boxes, a track id, a score in [0, 1]."""
    msg = ImageAnnotations()
    try:
        msg.ParseFromString(data)
    except (DecodeError, RuntimeError, ValueError) as e:
        raise LogError(
            f"message does not match {SCHEMA_IMAGE_ANNOTATIONS} ({e})",
            where,
            "the log is damaged or was written by another tool",
        ) from None
    if len(msg.points) > 2 * MAX_FACES:
        raise LogError(
            f"{len(msg.points)} face annotations in one frame (at most "
            f"{2 * MAX_FACES}: {MAX_FACES} faces)",
            where,
        )
    boxes: list[tuple] = []  # FaceBox's fields but the landmarks, which may come after
    landmarks: dict[int, tuple[float, ...]] = {}
    for k, p in enumerate(msg.points):
        meta = {kv.key: kv.value for kv in p.metadata}
        xs, ys = [q.x for q in p.points], [q.y for q in p.points]
        try:
            track, score = int(meta["track"]), float(meta.get("score", "1"))
        except (KeyError, ValueError):
            raise LogError(
                f"face {k} has no usable 'track' metadata", where, "see docs/log-format.md, 'Faces'"
            ) from None
        if not 0 <= track <= MAX_TRACK:
            raise LogError(
                f"face {k} has a track id out of 0..{MAX_TRACK}",
                where,
                "see docs/log-format.md, 'Faces'",
            )
        if meta.get("part") == PART_LANDMARKS:
            if len(xs) != N_LANDMARKS or not _in_frame(xs + ys):
                raise LogError(
                    f"the landmarks of face {k} are not {N_LANDMARKS} finite points "
                    f"within {MAX_FACE_COORD} pixels of the frame",
                    where,
                    "see docs/log-format.md, 'Faces'",
                )
            landmarks[track] = tuple(v for xy in zip(xs, ys, strict=True) for v in xy)
            continue
        if len(xs) != 4 or not _in_frame(xs + ys) or not 0 <= score <= 1:
            raise LogError(
                f"face {k} is not a box of four finite corners within "
                f"{MAX_FACE_COORD} pixels of the frame with a score in [0, 1]",
                where,
                "see docs/log-format.md, 'Faces'",
            )
        participant = meta.get("participant", UNASSIGNED)
        x0, y0 = min(xs), min(ys)
        boxes.append(
            (
                track,
                None if participant == UNASSIGNED else participant,
                x0,
                y0,
                max(xs) - x0,
                max(ys) - y0,
                score,
            )
        )
    if len(boxes) > MAX_FACES:
        raise LogError(f"{len(boxes)} faces in one frame (at most {MAX_FACES})", where)
    return [FaceBox(*b, landmarks.get(b[0])) for b in boxes]
