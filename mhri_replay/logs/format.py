"""The session log format: typed records and the JSON schemas they are written with.

A session log is an MCAP file (docs/log-format.md is the full description):

- ``/camera/scene/compressed`` and ``/camera/robot_eye/compressed``:
  ``foxglove.CompressedImage`` (protobuf, JPEG), log time = capture time;
- ``/audio/mic`` (optional): ``foxglove.RawAudio`` (protobuf, pcm-s16);
- ``/transcript``: one ``mhri.Utterance`` (JSON) per utterance, log time = its end;
- ``/annotations`` (optional): one ``mhri.Annotation`` (JSON) per utterance;
- an ``mhri.session`` metadata record: participants, scenario, cameras, tool version.

All times are integer nanoseconds since the Unix epoch, on the clock of the
messages' ``log_time``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import jsonschema
import numpy as np

from mhri_replay import __version__
from mhri_replay.core.constants import (
    LOG_FORMAT_VERSION,
    ROLE_HUMAN,
    ROLE_ROBOT,
    SCENARIOS,
    TRANSCRIPT_SOURCES,
)
from mhri_replay.core.errors import LogError
from mhri_replay.core.limits import (
    MAX_FOCAL_PX,
    MAX_FPS,
    MAX_IMAGE_SIDE,
    MAX_JSON_MESSAGE_BYTES,
    MAX_LABEL_CHARS,
    MAX_PARTICIPANTS,
    MAX_POSITION_M,
    MAX_TIME_NS,
    MAX_UTTERANCE_CHARS,
)
from mhri_replay.core.vocabulary import GAZE_CATEGORIES, GAZE_NONE

_PARTICIPANT_ID = {"type": "string", "pattern": "^[A-Za-z0-9_.-]{1,32}$"}
_TIME_NS = {"type": "integer", "minimum": 0, "maximum": MAX_TIME_NS}
_IDS = {
    "type": "array",
    "items": _PARTICIPANT_ID,
    "uniqueItems": True,
    "maxItems": MAX_PARTICIPANTS,
}
_LABEL = {"type": "string", "maxLength": MAX_LABEL_CHARS}

UTTERANCE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "mhri.Utterance",
    "description": "One utterance of the transcript. Times in ns since the Unix epoch.",
    "type": "object",
    "properties": {
        "id": {
            "type": "string",
            "minLength": 1,
            "maxLength": MAX_LABEL_CHARS,
            "description": "unique in the session",
        },
        "start_ns": _TIME_NS,
        "end_ns": _TIME_NS,
        "speaker": {
            "oneOf": [_PARTICIPANT_ID, {"type": "null"}],
            "description": "participant id, null if not known",
        },
        "text": {"type": "string", "maxLength": MAX_UTTERANCE_CHARS},
        "source": {"enum": list(TRANSCRIPT_SOURCES)},
        "confidence": {"oneOf": [{"type": "number", "minimum": 0, "maximum": 1}, {"type": "null"}]},
    },
    "required": ["id", "start_ns", "end_ns", "speaker", "text", "source"],
    "additionalProperties": False,
}

ANNOTATION_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "mhri.Annotation",
    "description": "Labels of one utterance: who spoke to whom, the gaze, the response.",
    "type": "object",
    "properties": {
        "utterance_id": {"type": "string", "minLength": 1, "maxLength": MAX_LABEL_CHARS},
        "speaker": _PARTICIPANT_ID,
        "listeners": _IDS,
        "gaze_target": {"type": "string", "description": "participant id or 'none'"},
        "gaze_category": {
            "oneOf": [{"enum": list(GAZE_CATEGORIES)}, {"type": "null"}],
            "description": "null for robot utterances",
        },
        "respond": {
            "type": "boolean",
            "description": "does the robot take the next turn after this utterance",
        },
        "respond_to": {
            **_IDS,
            "description": "humans the robot addresses; empty when respond is false",
        },
        "extra": {"type": "object", "description": "tool-specific fields, free form"},
    },
    "required": [
        "utterance_id",
        "speaker",
        "listeners",
        "gaze_target",
        "gaze_category",
        "respond",
        "respond_to",
    ],
    "additionalProperties": False,
}

CAPTURE_STATS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "mhri.CaptureStats",
    "description": "Counters of a live capture, written about once a second.",
    "type": "object",
    "properties": {
        "frames_captured": {"type": "object", "additionalProperties": {"type": "integer"}},
        "frames_dropped": {"type": "object", "additionalProperties": {"type": "integer"}},
        "queue_depth": {"type": "integer"},
    },
    "required": ["frames_captured", "frames_dropped"],
}

_XYZ = {
    "type": "array",
    "items": {"type": "number", "minimum": -MAX_POSITION_M, "maximum": MAX_POSITION_M},
    "minItems": 3,
    "maxItems": 3,
}
_PIXELS = {"type": "number", "minimum": -4 * MAX_IMAGE_SIDE, "maximum": 4 * MAX_IMAGE_SIDE}
# The session metadata's JSON values (docs/log-format.md, 'Session metadata').
PARTICIPANTS_SCHEMA: dict[str, Any] = {
    "type": "array",
    "maxItems": MAX_PARTICIPANTS,
    "items": {
        "type": "object",
        "properties": {"id": _PARTICIPANT_ID, "role": _LABEL, "name": _LABEL, "position": _XYZ},
        "required": ["id", "role"],
    },
}
CAMERAS_SCHEMA: dict[str, Any] = {
    "type": "array",
    "maxItems": 16,
    "items": {
        "type": "object",
        "properties": {
            "name": _LABEL,
            "topic": _LABEL,
            "width": {"type": "integer", "minimum": 1, "maximum": MAX_IMAGE_SIDE},
            "height": {"type": "integer", "minimum": 1, "maximum": MAX_IMAGE_SIDE},
            "fps": {"type": "number", "minimum": 0, "maximum": MAX_FPS},
            "description": {"type": "string", "maxLength": 4096},
            **{k: {"type": "number", "minimum": 0, "maximum": MAX_FOCAL_PX} for k in ("fx", "fy")},
            **{k: _PIXELS for k in ("cx", "cy")},
            "position": _XYZ,
            "look_at": _XYZ,
        },
        "required": ["name", "topic", "width", "height", "fps"],
        "additionalProperties": False,
    },
}

_VALIDATORS = {
    name: jsonschema.Draft202012Validator(schema)
    for name, schema in (
        ("mhri.Utterance", UTTERANCE_SCHEMA),
        ("mhri.Annotation", ANNOTATION_SCHEMA),
        ("mhri.CaptureStats", CAPTURE_STATS_SCHEMA),
        ("participants", PARTICIPANTS_SCHEMA),
        ("cameras", CAMERAS_SCHEMA),
    )
}


def _not_json(constant: str) -> Any:
    raise ValueError(f"{constant} is not a JSON number")


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} is too large for a number")
    return value


def loads_json(data: str | bytes) -> Any:
    """``json.loads`` as the standard has it: NaN, Infinity and numbers that overflow to
    infinity (1e400) are errors, not floats that would slip past every range check."""
    return json.loads(data, parse_constant=_not_json, parse_float=_finite)


def decode_json(schema_name: str, data: bytes, where: str) -> dict[str, Any]:
    """Parse and validate one JSON message; raise LogError saying what does not fit."""
    if len(data) > MAX_JSON_MESSAGE_BYTES:
        raise LogError(
            f"message of {len(data):,} bytes is over the {MAX_JSON_MESSAGE_BYTES:,} "
            "byte limit of a JSON message",
            where,
            "see docs/log-format.md, 'Limits'",
        )
    try:
        obj = loads_json(data)
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise LogError(
            f"message is not valid JSON ({e})",
            where,
            "the log is damaged or was written by another tool",
        ) from None
    err = jsonschema.exceptions.best_match(_VALIDATORS[schema_name].iter_errors(obj))
    if err is not None:
        path = "/".join(str(p) for p in err.absolute_path) or "(message)"
        raise LogError(
            f"{what_of(schema_name)}: {path}: {err.message}",
            where,
            "see docs/log-format.md for the expected fields",
        )
    return obj


def check_format_version(version: str, where: str) -> None:
    """Refuse a log of a format version this reader does not know. Versions are
    ``MAJOR[.MINOR]``: a newer minor version only adds fields, which are ignored."""
    major = str(version).split(".", 1)[0]
    if not major.isdigit() or int(major) != int(LOG_FORMAT_VERSION):
        newer = major.isdigit() and int(major) > int(LOG_FORMAT_VERSION)
        raise LogError(
            f"log format version '{version}' is not version {LOG_FORMAT_VERSION}, "
            "the one this reader knows",
            where,
            "upgrade mhri-replay" if newer else "see docs/log-format.md",
        )


def what_of(schema_name: str) -> str:
    if schema_name.startswith("mhri."):
        return f"message does not match {schema_name}"
    return f"session metadata '{schema_name}' does not fit the log format"


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()


@dataclass(frozen=True)
class Utterance:
    id: str
    start_ns: int
    end_ns: int
    speaker: str | None
    text: str
    source: str = "manual"
    confidence: float | None = None

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def to_json(self) -> bytes:
        return json.dumps(asdict(self), ensure_ascii=False).encode()

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Utterance:
        return cls(
            d["id"],
            d["start_ns"],
            d["end_ns"],
            d["speaker"],
            d["text"],
            d["source"],
            d.get("confidence"),
        )


@dataclass(frozen=True)
class Annotation:
    utterance_id: str
    speaker: str
    listeners: tuple[str, ...]
    gaze_target: str
    gaze_category: str | None
    respond: bool
    respond_to: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def to_json(self) -> bytes:
        d = asdict(self)
        d["listeners"], d["respond_to"] = list(self.listeners), list(self.respond_to)
        if not self.extra:
            del d["extra"]
        return json.dumps(d, ensure_ascii=False).encode()

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Annotation:
        return cls(
            d["utterance_id"],
            d["speaker"],
            tuple(d["listeners"]),
            d["gaze_target"],
            d["gaze_category"],
            d["respond"],
            tuple(d["respond_to"]),
            d.get("extra", {}),
        )


@dataclass(frozen=True)
class Participant:
    """A person or the robot. ``position`` in metres, robot-centred: x toward the
    humans, y to the robot's left, z up (the robot stands at the origin)."""

    id: str
    role: str  # "human" | "robot"
    name: str
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Camera:
    """A camera of the session. Pinhole intrinsics in pixels; pose in the participant
    frame above (``position`` in metres, ``look_at`` the point it faces)."""

    name: str
    topic: str
    width: int
    height: int
    fps: float
    description: str = ""
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    look_at: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def project(self, point: tuple[float, float, float]) -> tuple[float, float, float] | None:
        """Pixel (u, v) of a point in the participant frame, and its depth in metres along
        the optical axis; None without intrinsics or for a camera looking straight up or
        down (no horizon to take "right" from). Depth <= 0 means behind the camera."""
        if self.fx <= 0 or self.fy <= 0:
            return None
        pos = np.asarray(self.position, dtype=np.float64)
        fwd = np.asarray(self.look_at, dtype=np.float64) - pos
        fwd /= np.linalg.norm(fwd) or 1.0
        right = np.cross(fwd, (0.0, 0.0, 1.0))  # the frame's z is up
        if np.linalg.norm(right) < 1e-9:
            return None
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        d = np.asarray(point, dtype=np.float64) - pos
        depth = float(d @ fwd)
        if depth <= 1e-9:
            return 0.0, 0.0, depth
        return (
            self.cx + self.fx * float(d @ right) / depth,
            self.cy - self.fy * float(d @ up) / depth,
            depth,
        )  # image y points down


@dataclass(frozen=True)
class SessionInfo:
    session_id: str
    scenario: str
    participants: tuple[Participant, ...]
    cameras: tuple[Camera, ...]
    source: str = "manual"  # simulated | imported | capture | manual
    tool: str = f"mhri-replay {__version__}"
    format_version: str = LOG_FORMAT_VERSION
    created: str = ""
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def humans(self) -> list[Participant]:
        return [p for p in self.participants if p.role == ROLE_HUMAN]

    @property
    def participant_ids(self) -> list[str]:
        return [p.id for p in self.participants]

    def to_metadata(self) -> dict[str, str]:
        return {
            "format_version": self.format_version,
            "session_id": self.session_id,
            "scenario": self.scenario,
            "participants": json.dumps([asdict(p) for p in self.participants]),
            "cameras": json.dumps([asdict(c) for c in self.cameras]),
            "source": self.source,
            "tool": self.tool,
            "created": self.created,
            "extra": json.dumps(self.extra),
        }

    @classmethod
    def from_metadata(cls, md: dict[str, str], where: str) -> SessionInfo:
        def field_json(key: str) -> Any:
            if key not in md:
                raise LogError(
                    f"session metadata has no '{key}'",
                    where,
                    "see docs/log-format.md, 'Session metadata'",
                )
            if len(md[key]) > MAX_JSON_MESSAGE_BYTES:
                raise LogError(
                    f"session metadata '{key}' is over the {MAX_JSON_MESSAGE_BYTES:,} byte limit",
                    where,
                    "see docs/log-format.md, 'Limits'",
                )
            try:
                return loads_json(md[key])
            except (ValueError, RecursionError) as e:
                raise LogError(f"session metadata '{key}' is not JSON ({e})", where) from None

        def checked(key: str) -> Any:
            return decode_json(key, md[key].encode() if key in md else b"", where)

        check_format_version(md.get("format_version", LOG_FORMAT_VERSION), where)
        field_json("participants")
        field_json("cameras")
        extra = field_json("extra") if "extra" in md else {}
        if not isinstance(extra, dict):
            raise LogError("session metadata 'extra' is not a JSON object", where)
        participants = tuple(
            Participant(
                p["id"],
                p["role"],
                p.get("name", p["id"]),
                tuple(float(v) for v in p.get("position", (0, 0, 0))),
            )
            for p in checked("participants")
        )
        cameras = tuple(
            Camera(
                **{
                    **c,
                    "position": tuple(c.get("position", (0, 0, 0))),
                    "look_at": tuple(c.get("look_at", (1, 0, 0))),
                }
            )
            for c in checked("cameras")
        )
        scenario = md.get("scenario", "")
        if scenario not in SCENARIOS:
            raise LogError(
                f"session metadata scenario '{scenario}' is not one of {SCENARIOS}", where
            )
        ids = [p.id for p in participants]
        if len(set(ids)) != len(ids):
            raise LogError(f"participant ids repeat: {ids}", where)
        for p in participants:
            if p.role not in (ROLE_HUMAN, ROLE_ROBOT):
                raise LogError(
                    f"participant '{p.id}' has role '{p.role}', expected "
                    f"'{ROLE_HUMAN}' or '{ROLE_ROBOT}'",
                    where,
                )
            if p.id == GAZE_NONE:
                raise LogError(
                    f"participant id '{GAZE_NONE}' is reserved for 'no gaze target'", where
                )
        return cls(
            md.get("session_id", ""),
            scenario,
            participants,
            cameras,
            md.get("source", "manual"),
            md.get("tool", ""),
            md.get("format_version", LOG_FORMAT_VERSION),
            md.get("created", ""),
            extra,
        )
