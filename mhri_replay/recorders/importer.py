"""Camera files, audio, a transcript and annotations -> a log.

\b
Examples:
  mhri-replay record import --participants people.csv \\
      --scene scene.mp4 --eye eye.mp4 --audio mic.wav \\
      --transcript session.vtt --annotations table3.csv -o session.mcap
  mhri-replay record import --participants people.csv --blank-video 320x240@10 \\
      --audio sample.wav --transcript sample.rttm --transcript sample.stm -o sample.mcap
  mhri-replay record import --participants children.csv --blank-video 64x48@1 \\
      --annotations example.eaf --addressee-code U=FA1 -o example.mcap
  mhri-replay record import -p mpgt_people.csv --blank-video 64x48@1 \\
      -t convo1.txt --respond-from-next-turn -o convo1.mcap
  mhri-replay record import -p people.csv --scene scene.mp4 --eye eye.mp4 \\
      --calibration cameras.yml -t session.vtt --faces-assign A,B -o session.mcap
  mhri-replay record import --bag robot_bag/ -o session.mcap      a ROS 1 or ROS 2 bag
  mhri-replay record import --bag talker.mcap --speech-topic /topic \\
      --blank-video 320x240@10 -o talker_session.mcap

\b
A ROS bag (--bag: a rosbag2 folder, a .mcap, a .db3 or a ROS 1 .bag) gives the cameras
(--scene-topic, --eye-topic, else guessed from the topics' names), the audio, the speech
(ROS4HRI voices' LiveSpeech, or a String topic with --speech-topic) and the ROS4HRI face
boxes; -p maps its voice ids to people (without it each voice is a participant).

\b
Real video gets its faces found, followed and assigned to the participants
(`/camera/<camera>/faces`; the calibration's projection or the left-to-right order
says who is who, --faces-assign overrides it); --no-faces leaves them out.

\b
Every problem of the inputs (an unknown participant, reversed or overlapping times,
an utterance outside the video, a missing column) is listed with its file and line,
all in one run, and nothing is written; --force writes the log without the
utterances and annotations at fault. docs/import.md describes the formats.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import click

from mhri_replay.core.constants import (
    CAMERA_EYE,
    CAMERA_SCENE,
    CAMERA_TOPICS,
    FACE_TOPICS,
    ROBOT_ID,
    ROLE_HUMAN,
    ROLE_ROBOT,
    SCENARIO_CASUAL,
    SCENARIOS,
)
from mhri_replay.core.errors import InputError
from mhri_replay.core.limits import MAX_FPS, MAX_SESSION_S, MAX_START_S, MAX_TIME_NS, finite_in
from mhri_replay.logs.format import Camera, Participant, SessionInfo
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.faces_pass import FaceSettings, face_options, face_settings
from mhri_replay.recorders.formats.bag import (
    BagAudio,
    BagCamera,
    BagFaces,
    BagOptions,
    BagPlan,
    open_bag,
)
from mhri_replay.recorders.formats.calibration import Calibration, load_calibration
from mhri_replay.recorders.formats.labels import Candidate
from mhri_replay.recorders.formats.participants import ID_PATTERN, Roster, load_participants
from mhri_replay.recorders.formats.problems import InputProblems, Problems
from mhri_replay.recorders.formats.video import (
    VideoInfo,
    VideoSettings,
    blank_frames,
    in_thread,
    parse_size,
    probe,
    read_frames,
)
from mhri_replay.recorders.labelling import (
    LABEL_OFFSETS,
    LabelSources,
    build_labels,
    label_options,
    label_sources,
    parse_offsets,
    read_candidates,
)
from mhri_replay.recorders.relabel import with_aliases

MEDIA_OFFSETS = ("scene", "eye", "audio")
OFFSET_SOURCES = (*MEDIA_OFFSETS, *LABEL_OFFSETS)
CAMERA_OPTION = {CAMERA_SCENE: "scene", CAMERA_EYE: "eye"}


@dataclass(frozen=True)
class BlankVideo:
    """Placeholder frames for a camera that was not recorded: ``WxH@fps``."""

    width: int
    height: int
    fps: float

    @classmethod
    def parse(cls, spec: str) -> BlankVideo:
        try:
            size, fps = spec.lower().split("@")
            w, h = size.split("x")
            out = cls(int(w), int(h), float(fps))
        except ValueError:
            raise InputError(
                f"'{spec}' is not WxH@fps", "--blank-video", "e.g. --blank-video 320x240@10"
            ) from None
        try:
            VideoSettings(out.width, out.height, out.fps)  # same range checks
        except InputError as err:  # said of --size and --fps: name the option given
            raise InputError(err.what, "--blank-video", err.hint) from None
        return out


@dataclass
class ImportSources:
    """What to import. Offsets are seconds: the session time of each medium's zero (the
    transcript's and the annotations' are in ``labels``)."""

    participants: Path | None  # None: a bag's voices (and a capture's A, B) are the people
    labels: LabelSources
    scene: Path | None = None
    eye: Path | None = None
    audio: Path | None = None
    offsets: dict[str, float] = field(default_factory=dict)
    start_ns: int | None = None  # default: see session_start()
    blank_video: BlankVideo | None = None
    video: VideoSettings = field(default_factory=VideoSettings)
    session_id: str | None = None
    scenario: str = SCENARIO_CASUAL
    calibration: Path | None = None
    faces: FaceSettings | None = field(default_factory=FaceSettings)  # None: no faces
    bag: BagOptions | None = None

    @property
    def paths(self) -> list[Path]:
        """Every input file, so that the output can never be one of them."""
        bag = self.bag.path if self.bag is not None else None
        return [
            p
            for p in (
                self.participants,
                self.scene,
                self.eye,
                self.audio,
                bag,
                *self.labels.files_read(),
                self.calibration,
            )
            if p is not None
        ]

    def __post_init__(self) -> None:
        unknown = sorted(set(self.offsets) - set(MEDIA_OFFSETS))
        if unknown:
            raise InputError(
                f"unknown offset source {unknown}",
                "--offset",
                f"sources: {', '.join(OFFSET_SOURCES)}",
            )
        if self.participants is None and self.bag is None:
            raise InputError(
                "no participant list", "--participants", "give -p people.csv (id,role,name,aliases)"
            )
        if self.bag is None:  # a bag's cameras are checked once it is read
            for cam in CAMERA_OPTION:
                self.check_camera(cam, False)
        if self.scenario not in SCENARIOS:
            raise InputError(f"scenario '{self.scenario}' is not one of {SCENARIOS}", "--scenario")
        if not self.labels.given and self.bag is None:
            raise InputError(
                "no transcript",
                "--transcript",
                "give a transcript, or annotations that carry times (.eaf, or a "
                "CSV with start and end columns)",
            )

    def offset_ns(self, source: str) -> int:
        return round(self.offsets.get(source, 0.0) * 1e9)

    def check_camera(self, cam: str, in_bag: bool) -> None:
        option = CAMERA_OPTION[cam]
        if getattr(self, option) is None and self.blank_video is None and not in_bag:
            where = f"--{option}-topic" if self.bag is not None else f"--{option}"
            hint = (
                (
                    "the bag has no image topic for it: give --blank-video WxH@fps for "
                    "placeholder frames, or the video file with --" + option
                )
                if self.bag is not None
                else (
                    "a log needs both cameras: give the file, or "
                    "--blank-video WxH@fps for placeholder frames"
                )
            )
            raise InputError(f"no {cam} camera video", where, hint)


@dataclass
class ImportReport:
    path: Path
    utterances: int
    annotations: int
    frames: dict[str, int]
    audio_blocks: int
    duration_s: float
    seconds: float
    problems_ignored: list[str] = field(default_factory=list)
    faces: str = ""  # what the faces pass found, "" when it did not run
    notes: list[str] = field(default_factory=list)  # what was taken from a bag, and why

    def describe(self) -> str:
        frames = ", ".join(f"{n} {cam}" for cam, n in self.frames.items())
        speed = self.duration_s / self.seconds if self.seconds > 0 else 0.0
        faces = f"; faces: {self.faces}" if self.faces else ""
        return (
            f"wrote {self.path}: {self.duration_s:.1f} s, {self.utterances} utterances, "
            f"{self.annotations} annotations, frames {frames}, {self.audio_blocks} audio "
            f"blocks{faces} in {self.seconds:.1f} s ({speed:.1f}x real time)"
        )


def session_start(
    src: ImportSources, videos: dict[str, VideoInfo], audio_s: float, bag_start: int | None = None
) -> int:
    """``--start``, else a bag's start (its first message, to the nanosecond), else the
    first media file's modification time less its duration (about when the recording
    began), else the first transcript's, in whole milliseconds."""
    if src.start_ns is not None:
        return src.start_ns
    if src.bag is not None and bag_start is not None:
        return bag_start  # the session starts at the bag's start
    media = [
        (src.scene, videos.get(CAMERA_SCENE)),
        (src.eye, videos.get(CAMERA_EYE)),
        (src.audio, None),
    ]
    for path, info in media:
        if path is not None and path.exists():
            dur = info.duration_s if info else audio_s
            return (round((path.stat().st_mtime - dur) * 1000)) * 1_000_000
    first = src.labels.inputs()[0]
    return round(first.stat().st_mtime * 1000) * 1_000_000 if first.exists() else 0


def _cameras(
    src: ImportSources, videos: dict[str, VideoInfo], calibration: dict[str, Calibration]
) -> tuple[Camera, ...]:
    out = []
    for cam, topic in CAMERA_TOPICS.items():
        info = videos.get(cam)
        if info is None:
            b = src.blank_video
            assert b is not None  # checked in ImportSources
            out.append(
                Camera(
                    cam,
                    topic,
                    b.width,
                    b.height,
                    b.fps,
                    "placeholder: no video was recorded (--blank-video)",
                )
            )
        else:
            s = src.video
            origin = (
                info.origin if isinstance(info, BagCamera) else f"imported from {info.path.name}"
            )
            fps = min(s.fps or info.fps, info.fps)
            if not finite_in(fps, 0.0, MAX_FPS) or fps <= 0:
                # Said of the video, before the log is written: the camera's metadata
                # would refuse it naming the log's hidden temporary file.
                raise InputError(
                    f"the video states {info.fps:g} frames a second, over the "
                    f"{MAX_FPS:g} a camera may keep",
                    str(info.path),
                    f"give --fps {min(30.0, MAX_FPS):g} to keep fewer frames",
                )
            out.append(
                Camera(cam, topic, s.width or info.width, s.height or info.height, fps, origin)
            )
        if cam in calibration:
            out[-1] = calibration[cam].applied(out[-1], str(src.calibration))
    return tuple(out)


def _tagged(kind: str, items: Iterator[tuple[int, Any]]) -> Iterator[tuple[int, str, Any]]:
    for t, payload in items:
        yield t, kind, payload


def _probe_media(src: ImportSources, problems: Problems) -> tuple[dict[str, VideoInfo], Any]:
    """The videos and the WAV file, each problem of theirs added to ``problems``."""
    from mhri_replay.recorders.formats.audio import probe_wav

    videos: dict[str, VideoInfo] = {}
    for cam, option in CAMERA_OPTION.items():
        path = getattr(src, option)
        if path is not None:
            try:
                videos[cam] = probe(path)
            except InputError as e:
                problems.add(e.where or str(path), f"{e.what} ({e.hint})")
    wav = None
    if src.audio is not None:
        try:
            wav = probe_wav(src.audio)
        except InputError as e:
            problems.add(e.where or str(src.audio), f"{e.what} ({e.hint})")
    return videos, wav


def _session_span(
    src: ImportSources, t0: int, videos: dict[str, VideoInfo], wav: Any, cands: list, out: Path
) -> tuple[int, int]:
    """First and last nanosecond of the session: the media, and for placeholder video also
    the audio and the transcript; refused past the limits of a session."""
    spans = [
        v.span()
        if isinstance(v, BagCamera)
        else (
            t0 + src.offset_ns(CAMERA_OPTION[cam]),
            t0 + src.offset_ns(CAMERA_OPTION[cam]) + round((v.frames - 1) * 1e9 / v.fps),
        )
        for cam, v in videos.items()
    ]
    audio_end = (
        wav.end_ns
        if isinstance(wav, BagAudio)
        else t0 + src.offset_ns("audio") + round(wav.duration_s * 1e9)
        if wav
        else t0
    )
    if src.blank_video is not None:
        # Placeholders cover the audio, the transcript and any real video.
        end = max([audio_end, *(c.end_ns for c in cands), *(b for _, b in spans)])
        spans.append((t0, end))
    span = (min(a for a, _ in spans), max(b for _, b in spans)) if spans else (t0, t0)
    if span[1] - span[0] > MAX_SESSION_S * 1e9 or min(span[0], t0) < 0 or span[1] > MAX_TIME_NS:
        raise InputError(
            f"the session would span {(span[1] - span[0]) / 1e9:.0f} s from "
            f"{span[0] / 1e9:.0f} s (Unix time)",
            str(out),
            f"a session lasts at most {MAX_SESSION_S} s, from 1970 to 2262: check "
            "--offset, --start and the media's lengths",
        )
    return span


def _session_info(
    src: ImportSources,
    out: Path,
    participants: tuple,
    t0: int,
    videos: dict[str, VideoInfo],
    calibration: dict[str, Calibration],
    problems: Problems,
    plan: BagPlan | None = None,
) -> SessionInfo:
    """The log's metadata, with where every input came from."""
    bag = {"bag": plan.summary()} if plan is not None else {}
    return SessionInfo(
        session_id=src.session_id or out.stem,
        scenario=src.scenario,
        participants=participants,
        cameras=_cameras(src, videos, calibration),
        source="imported",
        created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        extra={
            "t0_ns": t0,
            "offsets": {**src.offsets, **src.labels.offsets},
            "inputs": {
                k: str(v)
                for k, v in (
                    ("scene", src.scene),
                    ("eye", src.eye),
                    ("audio", src.audio),
                    ("annotations", src.labels.annotations),
                )
                if v
            },
            "transcripts": [str(p) for p in src.labels.transcripts],
            "placeholder_video": sorted(set(CAMERA_TOPICS) - set(videos)),
            "problems_ignored": [str(p) for p in problems],
            **bag,
        },
    )


def _streams(
    src: ImportSources,
    t0: int,
    span: tuple[int, int],
    videos: dict[str, VideoInfo],
    wav: Any,
    utts: list,
) -> list[Iterator[tuple[int, str, Any]]]:
    """Every message to write, as (time, kind, payload) streams each in time order: the
    cameras' frames (read or placeholders), the audio blocks, the utterances."""
    from mhri_replay.recorders.formats.audio import read_blocks

    streams: list[Iterator[tuple[int, str, Any]]] = []
    for cam in CAMERA_TOPICS:
        v = videos.get(cam)
        if isinstance(v, BagCamera):
            s = src.video
            frames = in_thread(v.frames(s.width, s.height, s.fps, s.quality))
        elif v is not None:
            frames = in_thread(read_frames(v, src.video, t0 + src.offset_ns(CAMERA_OPTION[cam])))
        else:
            b = src.blank_video
            frames = blank_frames(b.width, b.height, b.fps, span[0], span[1], src.video.quality)
        streams.append(_tagged(cam, frames))
    if isinstance(wav, BagAudio):
        streams.append(_tagged("audio", wav.blocks()))
    elif wav is not None:
        streams.append(_tagged("audio", read_blocks(wav, t0 + src.offset_ns("audio"))))
    streams.append((u.end_ns, "utterance", u) for u in sorted(utts, key=lambda u: u.end_ns))
    return streams


def _write_log(
    path: Path,
    info: SessionInfo,
    streams: list[Iterator[tuple[int, str, Any]]],
    anns: dict,
    wav: Any,
    faces: Any = None,
) -> tuple[dict[str, int], int]:
    """The streams merged in time order into a log at ``path``; the frames a camera and
    the audio blocks written. ``faces`` (a bag's face boxes: ``BagFaces``) are logged
    beside each frame of their camera."""
    from mhri_replay.logs.writer import SessionWriter

    counts = {cam: 0 for cam in CAMERA_TOPICS}
    n_audio = 0
    with SessionWriter(path, info) as w:
        for t, kind, payload in heapq.merge(*streams, key=lambda item: item[0]):
            if kind == "utterance":
                w.write_utterance(payload)
                if payload.id in anns:
                    w.write_annotation(anns[payload.id], payload.end_ns)
            elif kind == "audio":
                w.write_audio(t, payload, wav.sample_rate, wav.channels)
                n_audio += 1
            else:
                w.write_image(kind, t, payload)
                counts[kind] += 1
                if faces is not None and kind == faces.camera:
                    w.write_faces(kind, t, faces.at(t))
    return counts, n_audio


def _add_faces(
    src: ImportSources, raw: Path, out: Path, info: SessionInfo, cameras: list[str]
) -> str:
    """The log at ``raw`` copied to ``out`` with the faces of ``cameras`` added; what the
    pass found."""
    from mhri_replay.logs.rewrite import rewrite_log
    from mhri_replay.recorders.faces_pass import face_messages, find_faces, summary, with_faces_info

    log = SessionLog(raw)
    result = find_faces(log, src.faces, cameras)
    rewrite_log(
        log,
        out,
        [FACE_TOPICS[c] for c in cameras],
        face_messages(result),
        with_faces_info(info, result, src.faces),
        inputs=src.paths,
        where="--out",
    )
    return summary(result)


def _bag_roster(plan: BagPlan) -> Roster:
    """Without a participant list: each ROS4HRI voice a human (as a capture's A and B
    where the bag has none), and the robot."""
    ids = plan.voices or ["A", "B"]
    bad = [v for v in ids if not ID_PATTERN.match(v)]
    if bad:
        raise InputError(
            f"voice id '{bad[0]}' is no participant id (1-32 letters, digits, _ . -)",
            str(plan.path),
            "give -p people.csv with the voice id as an alias",
        )
    return Roster(
        [Participant(ROBOT_ID, ROLE_ROBOT, "robot"), *(Participant(v, ROLE_HUMAN, v) for v in ids)]
    )


def _bag_candidates(plan: BagPlan) -> list[Candidate]:
    return [
        Candidate(seg, a, b) for seg, (a, b) in zip(plan.speech, plan.speech_times, strict=True)
    ]


def import_session(src: ImportSources, out: Path, force: bool = False) -> ImportReport:
    """Check every input, then write the log; InputProblems lists all that is wrong."""
    from mhri_replay.core.outputs import atomic_path, check_output, temp_name

    t_start = time.perf_counter()
    check_output(out, inputs=src.paths, where="--out")  # before any work
    plan = open_bag(src.bag) if src.bag is not None else None
    calibration = load_calibration(src.calibration) if src.calibration else {}
    problems = Problems()
    roster = (
        load_participants(src.participants, problems)
        if src.participants is not None
        else _bag_roster(plan)
    )  # type: ignore[arg-type]  # one of the two: ImportSources
    videos, wav = _probe_media(src, problems)
    if plan is not None:
        videos = {**plan.cameras, **videos}  # a video file given beside a bag wins
        for cam in CAMERA_OPTION:
            src.check_camera(cam, cam in videos)
        if wav is None and src.audio is None:
            wav = plan.audio
    t0 = session_start(src, videos, wav.duration_s if wav else 0.0, plan.start_ns if plan else None)
    bag_cands = _bag_candidates(plan) if plan is not None else None
    if plan is not None and not src.labels.given and not bag_cands:
        cands, records, fmt = [], [], "bag"  # no speech yet: `record transcribe` makes it
    else:
        cands, records, fmt = read_candidates(src.labels, roster, t0, problems, bag_cands)
    span = _session_span(src, t0, videos, wav, cands, out)
    utts, anns = build_labels(src.labels, cands, records, fmt, roster, span, t0, problems)
    media_missing = len(videos) < sum(1 for o in CAMERA_OPTION.values() if getattr(src, o)) or (
        src.audio is not None and wav is None
    )
    if problems and (not force or media_missing):
        raise InputProblems(problems)  # a media file that cannot be read stops even --force
    if not utts and cands:
        raise InputError("no utterance is left to write", str(out), "fix the problems listed")

    info = _session_info(
        src, out, tuple(roster.participants), t0, videos, calibration, problems, plan
    )
    info = replace(info, extra=with_aliases(info.extra, roster))  # annotate resolves them later
    streams = _streams(src, t0, span, videos, wav, utts)
    bag_faces = None
    if plan is not None and plan.faces and plan.faces_camera in videos:
        cam = next(c for c in info.cameras if c.name == plan.faces_camera)
        bag_faces = BagFaces(plan, cam.name, cam.width, cam.height, cam.fps, roster.resolve)
    found = ""
    pass_cameras = [
        c for c in CAMERA_TOPICS if c in videos and (bag_faces is None or c != bag_faces.camera)
    ]
    if src.faces is not None and pass_cameras:
        src.faces.check(info, "--faces-assign")
        # The faces pass reads the frames as logged: the log is written once without
        # them (beside the output, removed after), then copied with them added.
        raw = temp_name(check_output(out, inputs=src.paths, where="--out"))
        try:
            counts, n_audio = _write_log(raw, info, streams, anns, wav, bag_faces)
            found = _add_faces(src, raw, out, info, pass_cameras)
        finally:
            raw.unlink(missing_ok=True)
    else:
        with atomic_path(out, inputs=src.paths, where="--out") as tmp:
            counts, n_audio = _write_log(tmp, info, streams, anns, wav, bag_faces)
    log = SessionLog(out)
    log.labels()  # the reader's own checks, on what was written
    notes = list(plan.notes) if plan is not None else []
    if plan is not None and not utts:
        notes.append(
            "the bag has no speech: the log has no transcript yet (`mhri-replay "
            "record transcribe` makes one from its audio; --speech-topic names a "
            "std_msgs/String topic)"
        )
    return ImportReport(
        out,
        len(utts),
        len(anns),
        counts,
        n_audio,
        log.duration_s,
        time.perf_counter() - t_start,
        [str(p) for p in problems],
        found,
        notes,
    )


def _start(value: str | None) -> int | None:
    if value is None:
        return None
    try:
        seconds = float(value)
    except ValueError:
        try:
            dt = datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            raise InputError(
                f"'{value}' is neither Unix seconds nor an ISO 8601 time",
                "--start",
                "e.g. --start 2024-05-01T10:00:00Z",
            ) from None
        if dt.tzinfo is None:
            dt = dt.replace(tzinfo=timezone.utc)
        seconds = dt.timestamp()
    if not finite_in(seconds, 0, MAX_START_S):
        raise InputError(
            f"start '{value}' is out of range",
            "--start",
            f"give a time from 1970 to 2262 (Unix seconds 0 to {MAX_START_S:.0f})",
        )
    return round(seconds * 1000) * 1_000_000


def bag_options(
    bag: Path | None,
    scene_topic: str | None,
    eye_topic: str | None,
    speech_topic: str | None,
    audio_topic: str | None,
    faces: bool = True,
) -> BagOptions | None:
    """The --bag options; a topic option without --bag is refused."""
    if bag is None:
        given = [
            o
            for o, v in (
                ("--scene-topic", scene_topic),
                ("--eye-topic", eye_topic),
                ("--speech-topic", speech_topic),
                ("--audio-topic", audio_topic),
            )
            if v
        ]
        if given:
            raise InputError(
                f"{given[0]} names a topic of a bag, and no --bag is given",
                given[0],
                "give --bag PATH",
            )
        return None
    return BagOptions(bag, scene_topic, eye_topic, speech_topic, audio_topic, faces)


_file = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.command("import", help=__doc__)
@click.option(
    "--participants",
    "-p",
    type=_file,
    help="Participant list (CSV or JSON): id, role (human|robot), name, aliases "
    "(required, except with --bag).",
)
@click.option(
    "--bag",
    type=click.Path(exists=True, path_type=Path),
    help="A ROS bag: a rosbag2 folder (metadata.yaml), a .mcap, a .db3 or a ROS 1 .bag.",
)
@click.option(
    "--scene-topic",
    metavar="TOPIC",
    help="--bag: the scene camera's image topic [default: guessed].",
)
@click.option(
    "--eye-topic",
    metavar="TOPIC",
    help="--bag: the robot-eye camera's image topic [default: guessed].",
)
@click.option(
    "--speech-topic",
    metavar="TOPIC",
    help="--bag: a std_msgs/String (or LiveSpeech) topic as the transcript "
    "[default: the ROS4HRI voices' LiveSpeech finals].",
)
@click.option(
    "--audio-topic",
    metavar="TOPIC",
    help="--bag: the audio_common_msgs audio topic [default: the one there is].",
)
@click.option("--scene", type=_file, help="Scene camera video (mp4, avi, anything OpenCV reads).")
@click.option("--eye", type=_file, help="Robot-eye camera video.")
@click.option("--audio", type=_file, help="Microphone audio (PCM WAV).")
@label_options
@click.option(
    "--offset",
    "offsets",
    multiple=True,
    metavar="SOURCE=SECONDS",
    help=f"Session time of a source's zero ({', '.join(OFFSET_SOURCES)}); repeatable.",
)
@click.option(
    "--start",
    "start",
    metavar="TIME",
    help="Session start, ISO 8601 or Unix seconds [default: first media file's "
    "modification time less its duration].",
)
@click.option("--size", metavar="WxH", help="Re-encode frames to this size [default: as recorded].")
@click.option("--fps", type=float, help="Keep at most this frame rate [default: as recorded].")
@click.option("--quality", type=int, default=80, show_default=True, help="JPEG quality.")
@click.option(
    "--blank-video",
    metavar="WxH@FPS",
    help="Placeholder frames for a camera not given (audio-only sessions); marked "
    "as placeholders in the log.",
)
@click.option(
    "--scenario", type=click.Choice(SCENARIOS), default=SCENARIO_CASUAL, show_default=True
)
@click.option("--session-id", help="[default: the output file's name]")
@click.option(
    "--force",
    is_flag=True,
    help="Write the log even with problems, leaving out the utterances and annotations at fault.",
)
@click.option(
    "--calibration",
    type=_file,
    help="Camera intrinsics and poses (OpenCV YAML or JSON; docs/import.md).",
)
@click.option(
    "--faces/--no-faces",
    default=True,
    show_default=True,
    help="Find and follow the faces of real video (not of --blank-video frames).",
)
@face_options
@click.option("--out", "-o", type=click.Path(path_type=Path), required=True)
def import_command(
    participants: Path | None,
    bag: Path | None,
    scene_topic: str | None,
    eye_topic: str | None,
    speech_topic: str | None,
    audio_topic: str | None,
    scene: Path | None,
    eye: Path | None,
    audio: Path | None,
    offsets: tuple[str, ...],
    start: str | None,
    size: str | None,
    fps: float | None,
    quality: int,
    blank_video: str | None,
    scenario: str,
    session_id: str | None,
    force: bool,
    calibration: Path | None,
    faces: bool,
    faces_rate: float,
    faces_side: int,
    faces_gap: float,
    faces_assign: tuple[str, ...],
    out: Path,
    **labels: Any,
) -> int:
    width, height = parse_size(size) or (None, None)
    offs = parse_offsets(offsets, OFFSET_SOURCES)
    src = ImportSources(
        participants=participants,
        scene=scene,
        eye=eye,
        audio=audio,
        labels=label_sources({k: v for k, v in offs.items() if k in LABEL_OFFSETS}, **labels),
        offsets={k: v for k, v in offs.items() if k in MEDIA_OFFSETS},
        start_ns=_start(start),
        blank_video=BlankVideo.parse(blank_video) if blank_video else None,
        video=VideoSettings(width, height, fps, quality),
        session_id=session_id,
        scenario=scenario,
        calibration=calibration,
        faces=face_settings(faces_rate, faces_side, faces_gap, faces_assign) if faces else None,
        bag=bag_options(bag, scene_topic, eye_topic, speech_topic, audio_topic, faces),
    )
    report = import_session(src, out, force=force)
    for note in report.notes:
        click.echo(f"note: {note}", err=True)
    for p in report.problems_ignored:
        click.echo(f"warning: {p} (left out: --force)", err=True)
    click.echo(report.describe())
    return 0
