"""ROS bags in (ROS 2 MCAP or SQLite3, ROS 1 ``.bag``), what a session log is made of out.

Read with ``rosbags`` (``bag_files``: the files opened and bounded; ``bag_messages``: a
message's frame, samples or time as the log holds them); the message definitions come
from the bag itself, or, for a bag that stores none, from ROS 2's standard types.
``open_bag`` reads the bag's index and, once, its small topics (speech, audio
information, face boxes) and the header stamps of its camera topics; the frames and
the audio blocks are read again as the log is written (``BagCamera.frames``,
``BagAudio.blocks``), one topic a reader, so that two cameras import in parallel.

What maps to what (docs/import.md, 'ROS bags'):

- cameras: ``sensor_msgs/CompressedImage`` (JPEG kept as it is, PNG re-encoded) and
  ``sensor_msgs/Image`` (``RAW_ENCODINGS``) topics, chosen by ``--scene-topic`` /
  ``--eye-topic`` or guessed from their names (``guess_cameras``);
- audio: ``audio_common_msgs/AudioData`` with its ``AudioInfo``, or
  ``AudioDataStamped`` (16-bit little-endian PCM), or the ROS 2 audio_common's
  ``AudioStamped`` (the samples' format in each message), written as 16-bit PCM;
- speech: ROS4HRI ``hri_msgs/LiveSpeech`` finals on ``/humans/voices/<id>/speech`` (the
  voice id is the speaker), or ``std_msgs/String`` messages on ``--speech-topic``;
- faces: ROS4HRI ``hri_msgs/NormalizedRegionOfInterest2D`` on ``/humans/faces/<id>/roi``
  (the face id is the track);
- times: a message's header stamp where it has one (and it is set), else the time the
  bag received it.

Every number from the bag is checked against ``core.limits`` before it sizes anything:
the file sizes before the bag is opened, the message counts of the index before a
message is decoded, an image's stated size before its pixels, an audio block's length.
"""

from __future__ import annotations

import re
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mhri_replay.core.constants import CAMERA_EYE, CAMERA_SCENE
from mhri_replay.core.errors import InputError
from mhri_replay.core.limits import (
    MAX_AUDIO_CHANNELS,
    MAX_BAG_FACE_BOXES,
    MAX_FPS,
    MAX_SAMPLE_RATE,
    MAX_SESSION_S,
    MAX_UTTERANCE_CHARS,
    MAX_UTTERANCES,
)
from mhri_replay.recorders.formats.bag_files import (
    BagReader,
    BagTopic,
    read_topics,
)
from mhri_replay.recorders.formats.bag_messages import (
    AUDIO_DATA,
    AUDIO_INFO,
    AUDIO_STAMPED,
    AUDIO_STAMPED_V2,
    AUDIO_TYPES,
    COMPRESSED_IMAGE,
    FACE_ROI,
    IMAGE_TYPES,
    LIVE_SPEECH,
    RAW_ENCODINGS,
    SPEECH_TYPES,
    STRING,
    audio_stamped_samples,
    check_block,
    check_compressed,
    image_kind,
    jpeg_of,
    pcm_s16,
    raw_size,
    stamp_ns,
)
from mhri_replay.recorders.formats.transcripts import Segment

VOICE_TOPIC = re.compile(r"^/humans/voices/([^/]+)/speech$")


FACE_TOPIC = re.compile(r"^/humans/faces/([^/]+)/roi$")


# Words in a camera topic's name that say which camera it is (guess_cameras).
_SCENE_WORDS = ("scene", "room", "external", "overview", "static", "ceiling", "wall", "tripod")


_EYE_WORDS = ("eye", "head", "robot", "front", "xtion", "torso")


@dataclass
class BagOptions:
    """Which topics to take; None: guessed (cameras, audio) or found (ROS4HRI speech)."""

    path: Path
    scene_topic: str | None = None
    eye_topic: str | None = None
    speech_topic: str | None = None
    audio_topic: str | None = None
    faces: bool = True  # the ROS4HRI face boxes, where the bag has them


@dataclass
class BagCamera:
    """A camera topic of a bag: its frames' times (header stamps) were read by open_bag."""

    path: Path
    topic: str
    msgtype: str
    width: int
    height: int
    times: array  # ns, as logged, in bag order (int64: 8 bytes a frame)
    why: str  # how the topic was chosen

    @property
    def frames_count(self) -> int:
        return len(self.times)

    @property
    def fps(self) -> float:
        if len(self.times) < 2:
            return 1.0
        span = (max(self.times) - min(self.times)) / 1e9
        return min(MAX_FPS, (len(self.times) - 1) / span) if span > 0 else 1.0

    @property
    def origin(self) -> str:
        return f"imported from {self.path.name}, topic {self.topic}"

    def span(self) -> tuple[int, int]:
        return min(self.times), max(self.times)

    def frames(
        self, width: int | None, height: int | None, fps: float | None, quality: int
    ) -> Iterator[tuple[int, bytes]]:
        """(t_ns, jpeg) in time order; at most ``fps`` (the first frame of each period)."""
        size = (
            None
            if width is None or (width, height) == (self.width, self.height)
            else (width, height)
        )
        period = 1e9 / fps if fps and fps < self.fps else 0.0
        next_t: float | None = None
        bag = BagReader(self.path)
        try:
            for topic, _, received, msg in bag.messages([self.topic]):
                where = f"{self.path}: {topic}"
                t = stamp_ns(msg, received)
                if period:  # the first frame of each output period, as for video
                    if next_t is not None and t < next_t - 1e3:
                        continue
                    next_t = t if next_t is None else next_t
                    while next_t <= t + 1e3:
                        next_t += period
                kind = image_kind(self.msgtype, msg, where)
                if kind in RAW_ENCODINGS:
                    raw_size(msg, where)
                else:
                    check_compressed(msg, where)
                yield t, jpeg_of(kind, msg, size, quality)
        finally:
            bag.close()


@dataclass
class BagAudio:
    """An audio topic: 16-bit little-endian PCM at ``sample_rate``, ``channels``."""

    path: Path
    topic: str
    sample_rate: int
    channels: int
    start_ns: int
    end_ns: int
    msgtype: str

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def blocks(self) -> Iterator[tuple[int, bytes]]:
        """(time of the first sample, pcm-s16) blocks. An unstamped block is received when
        its last sample is in: its first sample lies its length before."""
        bag = BagReader(self.path)
        frame = 2 * self.channels
        try:
            for topic, msgtype, received, msg in bag.messages([self.topic]):
                where = f"{self.path}: {topic}"
                data = pcm_s16(msgtype, msg, where)
                check_block(len(data), frame, where)
                if not data:
                    continue
                t = (
                    stamp_ns(msg, received)
                    if msgtype != AUDIO_DATA
                    else received - round(len(data) // frame * 1e9 / self.sample_rate)
                )
                yield t, data
        finally:
            bag.close()


@dataclass(frozen=True)
class FaceTrack:
    """One ROS4HRI face: its boxes by time, ``times`` (N,) int64 ns sorted and ``boxes``
    (N, 5) float64 normalised xmin, ymin, xmax, ymax and confidence."""

    face_id: str
    track: int
    times: np.ndarray
    boxes: np.ndarray

    def at(self, t_ns: int, tolerance_ns: float) -> tuple[float, ...] | None:
        """The box nearest ``t_ns``, when within ``tolerance_ns``."""
        k = int(np.searchsorted(self.times, t_ns))
        near = [j for j in (k - 1, k) if 0 <= j < len(self.times)]
        if not near:
            return None
        best = min(near, key=lambda j: abs(int(self.times[j]) - t_ns))
        if abs(int(self.times[best]) - t_ns) > tolerance_ns:
            return None
        return tuple(float(v) for v in self.boxes[best])


@dataclass
class BagPlan:
    """What an import takes from a bag, and why."""

    path: Path
    kind: str  # "ROS 2 bag (MCAP)", ...
    start_ns: int
    end_ns: int
    topics: list[BagTopic]
    cameras: dict[str, BagCamera] = field(default_factory=dict)
    audio: BagAudio | None = None
    speech: list[Segment] = field(default_factory=list)
    speech_times: list[tuple[int, int]] = field(default_factory=list)  # ns, per segment
    speech_topics: list[str] = field(default_factory=list)
    voices: list[str] = field(default_factory=list)  # ROS4HRI voice ids, as first heard
    faces: list[FaceTrack] = field(default_factory=list)
    faces_camera: str | None = None
    notes: list[str] = field(default_factory=list)

    def topic(self, name: str) -> BagTopic | None:
        return next((t for t in self.topics if t.topic == name), None)

    def summary(self) -> dict[str, Any]:
        """For the log's metadata: which topic went where."""
        return {
            "bag": str(self.path),
            "kind": self.kind,
            "cameras": {c: v.topic for c, v in self.cameras.items()},
            "audio": self.audio.topic if self.audio else None,
            "speech": self.speech_topics,
            "faces": {str(f.track): f.face_id for f in self.faces},
            "notes": self.notes,
        }


def _typed(plan: BagPlan, name: str, option: str, types: tuple[str, ...]) -> BagTopic:
    """The topic ``name`` as asked with ``option``: there, and of one of ``types``."""
    t = plan.topic(name)
    if t is None:
        have = ", ".join(x.topic for x in plan.topics if x.msgtype in types) or "none"
        raise InputError(
            f"the bag has no topic '{name}'",
            f"{plan.path} ({option})",
            f"topics of type {' or '.join(types)} in it: {have}",
        )
    if t.msgtype not in types:
        raise InputError(
            f"topic '{name}' holds {t.msgtype}, not {' or '.join(types)}",
            f"{plan.path} ({option})",
            "`mhri-replay info BAG` lists the topics and their types",
        )
    return t


def guess_cameras(plan: BagPlan, opts: BagOptions) -> dict[str, tuple[BagTopic, str]]:
    """camera -> (topic, why). Asked topics first; then the image topics by the words of
    their names; a camera with both a raw and a compressed topic counts once (the
    compressed one: smaller, and JPEG is kept as it is)."""
    chosen: dict[str, tuple[BagTopic, str]] = {}
    for cam, name, option in (
        (CAMERA_SCENE, opts.scene_topic, "--scene-topic"),
        (CAMERA_EYE, opts.eye_topic, "--eye-topic"),
    ):
        if name is not None:
            chosen[cam] = (_typed(plan, name, option, IMAGE_TYPES), f"asked with {option}")
    images = [
        t
        for t in plan.topics
        if t.msgtype in IMAGE_TYPES and t.count > 0 and "depth" not in t.topic.lower()
    ]
    bases: dict[str, BagTopic] = {}
    for t in images:
        base = t.topic.removesuffix("/compressed")
        if base not in bases or t.msgtype == COMPRESSED_IMAGE:
            bases[base] = t
    taken = {t.topic.removesuffix("/compressed") for t, _ in chosen.values()}
    free = [t for b, t in sorted(bases.items()) if b not in taken]
    for cam, words in ((CAMERA_SCENE, _SCENE_WORDS), (CAMERA_EYE, _EYE_WORDS)):
        if cam in chosen:
            continue
        named = [t for t in free if any(w in t.topic.lower() for w in words)]
        if len(named) == 1:
            chosen[cam] = (named[0], f"its name says {cam}")
            free.remove(named[0])
    missing = [c for c in (CAMERA_SCENE, CAMERA_EYE) if c not in chosen]
    if len(free) == 1 and len(missing) == 1:
        chosen[missing[0]] = (free[0], "the one image topic left")
    elif len(free) == 1 and len(missing) == 2:
        chosen[CAMERA_EYE] = (free[0], "the bag's only image topic: a robot records its own camera")
    elif len(free) >= 2 and missing:
        for cam, t in zip(missing, free, strict=False):
            chosen[cam] = (
                t,
                f"no name said which: the {'first' if cam == missing[0] else 'next'}"
                " image topic in name order (choose with --scene-topic / "
                "--eye-topic)",
            )
    return chosen


def _check_count(t: BagTopic, limit: int, what: str, where: Path) -> None:
    if t.count > limit:
        raise InputError(
            f"topic '{t.topic}' holds {t.count:,} {what}, over the limit of {limit:,}",
            str(where),
            "see docs/log-format.md, 'Limits'",
        )


def open_bag(opts: BagOptions) -> BagPlan:
    """The bag's index read, the topics chosen, the small ones read whole and the camera
    topics' stamps read: everything ``record import --bag`` needs before it writes."""
    kind, start, end, topics = read_topics(opts.path)
    plan = BagPlan(opts.path, kind, start, end, topics)
    if end - start > MAX_SESSION_S * 1e9:
        raise InputError(
            f"the bag spans {(end - start) / 1e9:.0f} s, longer than a session may "
            f"last ({MAX_SESSION_S} s)",
            str(opts.path),
            "split it with `ros2 bag convert` (ROS 1: `rosbag filter`)",
        )
    cams = guess_cameras(plan, opts)
    speech = _speech_topics(plan, opts)
    audio = _audio_topic(plan, opts)
    info_topics = [t.topic for t in topics if t.msgtype == AUDIO_INFO]
    face_topics = (
        [t for t in topics if t.msgtype == FACE_ROI and FACE_TOPIC.match(t.topic)]
        if opts.faces
        else []
    )
    n_boxes = sum(t.count for t in face_topics)
    if n_boxes > MAX_BAG_FACE_BOXES:
        raise InputError(
            f"the bag holds {n_boxes:,} face boxes, over the limit of {MAX_BAG_FACE_BOXES:,}",
            str(opts.path),
            "import with --no-faces, or split the bag",
        )
    # One pass over the small topics and the cameras' stamps.
    wanted = [
        *(t.topic for t, _ in cams.values()),
        *(t.topic for t in speech),
        *([audio.topic] if audio else []),
        *info_topics,
        *(t.topic for t in face_topics),
    ]
    for t, _ in cams.values():
        _check_count(t, round(MAX_SESSION_S * MAX_FPS), "frames", opts.path)
    cam_of = {t.topic: cam for cam, (t, _) in cams.items()}
    times: dict[str, array] = {c: array("q") for c in cams}
    sizes: dict[str, tuple[int, int]] = {}
    pending: dict[str, int] = {}  # voice topic -> start of the utterance being heard
    # compact, as they wait for their frames: 48 bytes a box
    boxes: dict[str, tuple[array, array]] = {t.topic: (array("q"), array("d")) for t in face_topics}
    frame_ids: dict[str, str] = {}
    audio_info: Any = None
    audio_span: list[tuple[int, int]] = []  # (time, bytes) of the first and the last block
    audio_bytes = 0
    bag = BagReader(opts.path)
    try:
        for topic, msgtype, received, msg in bag.messages(sorted(set(wanted))):
            where = f"{opts.path}: {topic}"
            if topic in cam_of:
                cam = cam_of[topic]
                if not times[cam]:
                    k = image_kind(msgtype, msg, where)
                    sizes[cam] = (
                        raw_size(msg, where) if k in RAW_ENCODINGS else check_compressed(msg, where)
                    )
                    frame_ids[cam] = str(getattr(msg.header, "frame_id", ""))
                times[cam].append(stamp_ns(msg, received))
            elif msgtype in SPEECH_TYPES:
                _speech_message(plan, topic, msgtype, received, msg, pending, where)
            elif msgtype == AUDIO_INFO:
                audio_info = audio_info or msg
            elif audio is not None and topic == audio.topic:
                if msgtype == AUDIO_STAMPED_V2:  # its format in every message
                    audio_info = audio_info or _info_v2(msg, where)
                    n = 2 * len(audio_stamped_samples(msg, where))
                else:
                    n = len(msg.audio.data if msgtype == AUDIO_STAMPED else msg.data)
                check_block(n, 1, where)
                block = (stamp_ns(msg, received), n)
                audio_span = [audio_span[0] if audio_span else block, block]
                audio_bytes += n
            elif topic in boxes:
                ts, bs = boxes[topic]
                ts.append(stamp_ns(msg, received))
                bs.extend(
                    (
                        float(msg.xmin),
                        float(msg.ymin),
                        float(msg.xmax),
                        float(msg.ymax),
                        float(msg.c),
                    )
                )
                frame_ids.setdefault(topic, str(msg.header.frame_id))
    finally:
        bag.close()
    for cam, (t, why) in cams.items():
        if not times[cam]:
            continue
        w, h = sizes[cam]
        plan.cameras[cam] = BagCamera(opts.path, t.topic, t.msgtype, w, h, times[cam], why)
        plan.notes.append(f"{cam} camera: {t.topic} ({t.msgtype}, {t.count} frames; {why})")
    if audio is not None:
        plan.audio = _audio_of(plan, audio, audio_info, audio_span, audio_bytes)
    _faces_of(plan, boxes, frame_ids)
    return plan


def _speech_topics(plan: BagPlan, opts: BagOptions) -> list[BagTopic]:
    if opts.speech_topic is not None:
        t = _typed(plan, opts.speech_topic, "--speech-topic", SPEECH_TYPES)
        _check_count(t, MAX_UTTERANCES, "messages", plan.path)
        plan.notes.append(f"speech: {t.topic} ({t.msgtype}; asked with --speech-topic)")
        plan.speech_topics = [t.topic]
        return [t]
    voices = [t for t in plan.topics if t.msgtype == LIVE_SPEECH and VOICE_TOPIC.match(t.topic)]
    if sum(t.count for t in voices) > MAX_UTTERANCES:
        raise InputError(
            f"the voices' speech topics hold {sum(t.count for t in voices):,} "
            f"messages, over the limit of {MAX_UTTERANCES:,}",
            str(plan.path),
            "see docs/log-format.md, 'Limits'",
        )
    if voices:
        plan.notes.append(
            f"speech: the LiveSpeech finals of {len(voices)} ROS4HRI voices "
            f"({', '.join(t.topic for t in voices)})"
        )
    plan.speech_topics = [t.topic for t in voices]
    return voices


def _speech_message(
    plan: BagPlan,
    topic: str,
    msgtype: str,
    received: int,
    msg: Any,
    pending: dict[str, int],
    where: str,
) -> None:
    """A String is one utterance at its receive time; a LiveSpeech final ends one that
    began with the voice's first incremental result after its previous final."""
    t = stamp_ns(msg, received)
    if msgtype == STRING:
        text, speaker, start, conf = str(msg.data), None, t, None
    else:
        final = str(msg.final).strip()
        if not final:
            if str(msg.incremental).strip():
                pending.setdefault(topic, t)
            return
        m = VOICE_TOPIC.match(topic)
        speaker = m.group(1) if m else None
        if speaker is not None and speaker not in plan.voices:
            plan.voices.append(speaker)
        text, start = final, min(pending.pop(topic, t), t)
        c = float(msg.confidence)
        conf = c if 0.0 < c <= 1.0 else None  # 0: not given
    k = len(plan.speech) + 1
    if len(text) > MAX_UTTERANCE_CHARS:
        raise InputError(
            f"speech message {k} holds {len(text):,} characters, over the limit of "
            f"{MAX_UTTERANCE_CHARS:,}",
            where,
            "see docs/log-format.md, 'Limits'",
        )
    plan.speech.append(
        Segment(
            f"{where}#{k}",
            (start - plan.start_ns) / 1e9,
            (t - plan.start_ns) / 1e9,
            speaker,
            text,
            conf,
            "asr" if msgtype == LIVE_SPEECH else None,
        )
    )
    plan.speech_times.append((start, t))


def _audio_topic(plan: BagPlan, opts: BagOptions) -> BagTopic | None:
    if opts.audio_topic is not None:
        return _typed(plan, opts.audio_topic, "--audio-topic", AUDIO_TYPES)
    found = [t for t in plan.topics if t.msgtype in AUDIO_TYPES and t.count > 0]
    return found[0] if found else None


def _audio_of(
    plan: BagPlan, t: BagTopic, info: Any, span: list[tuple[int, int]], total_bytes: int
) -> BagAudio | None:
    where = f"{plan.path}: {t.topic}"
    if info is None:
        raise InputError(
            "the audio topic has no audio_common_msgs/AudioInfo beside it (its "
            "rate, channels and sample format)",
            where,
            "record the audio node's audio_info topic too, or give the WAV "
            "recorded beside the bag with --audio",
        )
    rate, channels = int(info.sample_rate), int(info.channels)
    fmt, coding = str(info.sample_format).upper(), str(info.coding_format).lower()
    if coding not in ("wave", "raw", "pcm", "") or fmt not in ("S16LE", "S16"):
        raise InputError(
            f"audio coded as '{info.coding_format}' {info.sample_format}",
            where,
            "16-bit little-endian PCM is read (audio_capture's format:=wave "
            "sample_format:=S16LE); or give a WAV with --audio",
        )
    if not (0 < rate <= MAX_SAMPLE_RATE and 0 < channels <= MAX_AUDIO_CHANNELS):
        raise InputError(
            f"the AudioInfo states {rate} Hz and {channels} channels",
            where,
            f"at most {MAX_SAMPLE_RATE} Hz and {MAX_AUDIO_CHANNELS} channels",
        )
    if not span:
        return None
    stamped = t.msgtype != AUDIO_DATA

    def length_ns(n: int) -> int:
        return round(n // (2 * channels) * 1e9 / rate)

    (first, first_n), (last, last_n) = span
    start = first if stamped else first - length_ns(first_n)
    end = last + length_ns(last_n) if stamped else last
    plan.notes.append(
        f"audio: {t.topic} ({t.msgtype}, {rate} Hz, {channels} channel"
        f"{'s' if channels > 1 else ''}, {length_ns(total_bytes) / 1e9:.1f} s)"
    )
    return BagAudio(plan.path, t.topic, rate, channels, start, end, t.msgtype)


def _info_v2(msg: Any, where: str) -> Any:
    """An AudioStamped message's rate and channels as an AudioInfo (its samples become
    16-bit PCM)."""
    from types import SimpleNamespace

    audio_stamped_samples(msg, where)  # its format known
    return SimpleNamespace(
        sample_rate=int(msg.audio.info.rate),
        channels=int(msg.audio.info.channels),
        sample_format="S16LE",
        coding_format="wave",
    )


def _faces_of(
    plan: BagPlan, boxes: dict[str, tuple[array, array]], frame_ids: dict[str, str]
) -> None:
    """The ROS4HRI face tracks, numbered in the order they were first seen, on the camera
    whose frames share their frame_id (else the robot's eye camera)."""
    tracks = [
        (ts, bs, FACE_TOPIC.match(topic).group(1), topic)  # type: ignore[union-attr]
        for topic, (ts, bs) in boxes.items()
        if ts
    ]
    if not tracks or not plan.cameras:
        return
    tracks.sort(key=lambda x: min(x[0]))
    for k, (ts, bs, face_id, _) in enumerate(tracks, start=1):
        t = np.frombuffer(ts, np.int64)
        order = np.argsort(t, kind="stable")
        plan.faces.append(
            FaceTrack(face_id, k, t[order], np.frombuffer(bs, np.float64).reshape(-1, 5)[order])
        )
    roi_frame = frame_ids.get(tracks[0][3], "")
    by_frame = [c for c, cam in plan.cameras.items() if roi_frame and frame_ids.get(c) == roi_frame]
    if by_frame:
        plan.faces_camera, why = by_frame[0], f"their frame_id '{roi_frame}' is its images'"
    else:
        plan.faces_camera = CAMERA_EYE if CAMERA_EYE in plan.cameras else next(iter(plan.cameras))
        why = (
            "ROS4HRI runs on the robot's camera"
            if plan.faces_camera == CAMERA_EYE
            else "the bag's one camera"
        )
    plan.notes.append(
        f"faces: {len(plan.faces)} ROS4HRI faces (/humans/faces/<id>/roi) on the "
        f"{plan.faces_camera} camera ({why}); face id -> track "
        + ", ".join(f"{f.face_id} #{f.track}" for f in plan.faces)
    )


@dataclass(frozen=True)
class BagFaces:
    """A bag's ROS4HRI faces as the log's, on ``camera`` frames of ``width`` x ``height``
    pixels; ``resolve`` maps a face id to a participant (None: unassigned)."""

    plan: BagPlan
    camera: str
    width: int
    height: int
    fps: float
    resolve: Callable[[str], str | None]

    def at(self, t_ns: int) -> list:
        """The FaceBoxes of the frame at ``t_ns``: each track's box nearest in time,
        within half a frame period (ROS4HRI stamps a box with its image's stamp)."""
        from mhri_replay.logs.face_format import MAX_FACES, FaceBox

        tol = 0.5e9 / self.fps if self.fps > 0 else 5e7
        out = []
        for f in self.plan.faces:
            box = f.at(t_ns, tol)
            if box is None:
                continue
            x0, y0, x1, y1, c = (min(1.0, max(0.0, v)) if v == v else 0.0 for v in box)
            if x1 <= x0 or y1 <= y0:
                continue
            out.append(
                FaceBox(
                    f.track,
                    self.resolve(f.face_id),
                    x0 * self.width,
                    y0 * self.height,
                    (x1 - x0) * self.width,
                    (y1 - y0) * self.height,
                    c,
                )
            )
        return out[:MAX_FACES]


def import_line(path: Path, topics: list[BagTopic], kind: str = "") -> str:
    """The ``record import --bag`` command that imports the bag as ``info`` would guess it:
    its cameras by name, its ROS4HRI voices or else its one String topic, placeholder
    frames for a camera it lacks."""
    import shlex

    plan = BagPlan(path, kind, 0, 0, topics)
    cams = guess_cameras(plan, BagOptions(path))
    args = ["mhri-replay", "record", "import", "--bag", shlex.quote(str(path))]
    for cam, option in ((CAMERA_SCENE, "--scene-topic"), (CAMERA_EYE, "--eye-topic")):
        if cam in cams:
            args += [option, shlex.quote(cams[cam][0].topic)]
    voices = [t for t in topics if t.msgtype == LIVE_SPEECH and VOICE_TOPIC.match(t.topic)]
    strings = [t for t in topics if t.msgtype == STRING and t.count > 0]
    if not voices and len(strings) == 1:
        args += ["--speech-topic", shlex.quote(strings[0].topic)]
    if len(cams) < 2:
        args += ["--blank-video", "320x240@10"]
    name = (path.name if path.is_dir() else path.stem) or "session"
    args += ["-o", shlex.quote(f"{name}.mcap")]
    return " ".join(args)


def bag_report(path: Path) -> dict[str, Any]:
    """What ``mhri-replay info`` says of a bag: its kind, span, topics and import line."""
    kind, start, end, topics = read_topics(path)
    return {
        "path": str(path),
        "kind": kind,
        "start_ns": start,
        "duration_s": round((end - start) / 1e9, 3) if end > start else 0.0,
        "messages": sum(t.count for t in topics),
        "topics": [{"topic": t.topic, "type": t.msgtype, "count": t.count} for t in topics],
        "import": import_line(path, topics, kind),
    }
