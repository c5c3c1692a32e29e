"""Face tracks in a log: one ``foxglove.ImageAnnotations`` (protobuf) per camera frame.

Each tracked face of a frame is a ``PointsAnnotation`` of type LINE_LOOP (the box's four
corners, clockwise from the top-left, in the frame's pixels) and a ``TextAnnotation``
at the box's top-left corner reading ``"<participant> #<track>"`` (``"? #<track>"``
for a track no participant was assigned to). Both carry the same three metadata
pairs, ``participant``, ``track`` and ``score``, so that a reader needs no text
parsing, and Foxglove's and Rerun's own importers show the boxes and labels as they
are. The message's timestamp (and every annotation's) is the frame's capture time.
docs/log-format.md, 'Faces', is the full description.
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

UNASSIGNED = "?"
# Box outline and label colours, RGBA in [0, 1]: one per track, cycling.
_COLORS = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.58, 0.4, 0.74), (0.09, 0.75, 0.81),
           (0.74, 0.74, 0.13))
# A frame holds at most this many faces; more means a damaged or foreign message.
MAX_FACES = 64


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

    @property
    def label(self) -> str:
        return f"{self.participant or UNASSIGNED} #{self.track}"

    @property
    def center(self) -> tuple[float, float]:
        return self.x + self.w / 2, self.y + self.h / 2


def encode_faces(t_ns: int, boxes: list[FaceBox]) -> bytes:
    msg = ImageAnnotations()
    for b in boxes:
        r, g, bl = _COLORS[b.track % len(_COLORS)]
        meta = (("participant", b.participant or UNASSIGNED), ("track", str(b.track)),
                ("score", f"{b.score:.3f}"))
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
        for target in (p, t):
            for k, v in meta:
                target.metadata.add(key=k, value=v)
    return msg.SerializeToString()


def decode_faces(data: bytes, where: str) -> list[FaceBox]:
    """The faces of one message, checked: finite boxes, a track id, a score in [0, 1]."""
    msg = ImageAnnotations()
    try:
        msg.ParseFromString(data)
    except (DecodeError, RuntimeError, ValueError) as e:
        raise LogError(f"message does not match {SCHEMA_IMAGE_ANNOTATIONS} ({e})", where,
                       "the log is damaged or was written by another tool") from None
    if len(msg.points) > MAX_FACES:
        raise LogError(f"{len(msg.points)} faces in one frame (at most {MAX_FACES})", where)
    out = []
    for k, p in enumerate(msg.points):
        meta = {kv.key: kv.value for kv in p.metadata}
        xs, ys = [q.x for q in p.points], [q.y for q in p.points]
        try:
            track, score = int(meta["track"]), float(meta.get("score", "1"))
        except (KeyError, ValueError):
            raise LogError(f"face {k} has no usable 'track' metadata", where,
                           "see docs/log-format.md, 'Faces'") from None
        if len(xs) != 4 or not all(map(math.isfinite, xs + ys)) or not 0 <= score <= 1:
            raise LogError(f"face {k} is not a box of four finite corners with a score in "
                           "[0, 1]", where, "see docs/log-format.md, 'Faces'")
        participant = meta.get("participant", UNASSIGNED)
        out.append(FaceBox(track, None if participant == UNASSIGNED else participant,
                           min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys), score))
    return out
