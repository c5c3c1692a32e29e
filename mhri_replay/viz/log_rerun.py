"""Typed ``log_*`` functions that put one replayed session into a Rerun recording.

Every function takes the ``RecordingStream`` it writes to (never the global one) and
sets both timelines itself: ``session_time`` (seconds since the session's first
message) and ``utterance`` (the utterance's index). Entity paths come from
``mhri_replay.core.constants``. Camera images are the logged JPEG bytes, never decoded.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from mhri_replay.core.constants import (
    ENTITY_ARROWS_PRED,
    ENTITY_ARROWS_TRUE,
    ENTITY_AUDIO,
    ENTITY_CAMERAS,
    ENTITY_CURRENT,
    ENTITY_FACES,
    ENTITY_FAILURES,
    ENTITY_HEADS,
    ENTITY_SCORES,
    ENTITY_SPEECH,
    ENTITY_TRANSCRIPT,
    ENTITY_TRANSCRIPT_RECENT,
    ENTITY_TRUTH,
    ENTITY_TSNE,
    ROBOT_ID,
    TIMELINE_SESSION,
    TIMELINE_UTTERANCE,
)
from mhri_replay.core.vocabulary import NONE_CLASS
from mhri_replay.inputs.vad import SpeechActivity
from mhri_replay.logs.face_format import FaceBox
from mhri_replay.logs.format import Camera, SessionInfo
from mhri_replay.logs.reader import Frame
from mhri_replay.viz.video import Sample

TRUE_COLOR = (46, 204, 113)  # annotated addressing: green
PRED_COLOR = (231, 76, 160)  # predicted addressing: magenta
FAILURE_COLOR = (230, 50, 50)
CURRENT_COLOR = (255, 230, 40)
NONE_COLOR = (140, 140, 140)
LANDMARK_COLOR = (255, 235, 40)  # the landmarks and the head-pose arrow: bright on any face
ENTITY_LANDMARKS, ENTITY_POSE = "landmarks", "head_pose"  # under cameras/<camera>/faces
# The head-pose arrow's length: face widths a radian of yaw (half that for pitch); at 1,
# a head turned 0.2 rad drew an arrow a fifth of its face wide, a few pixels.
POSE_ARROW = 3.0
ENTITY_LABELS = "labels"
LABEL_COLOR = (15, 15, 15)
# Participant colours in session order; the robot is always grey.
PALETTE = ((31, 119, 180), (255, 127, 14), (148, 103, 189), (23, 190, 207), (188, 189, 34))
COLOR_NAMES = {
    NONE_COLOR: "grey",
    PALETTE[0]: "blue",
    PALETTE[1]: "orange",
    PALETTE[2]: "purple",
    PALETTE[3]: "cyan",
    PALETTE[4]: "olive",
    FAILURE_COLOR: "red",
}
DIFFER = "differ"  # the state of a diff's disagreement lane where the methods differ
# Frames go to the viewer in batches of this many, one send_columns call each.
FRAME_BATCH = 64


@dataclass(frozen=True)
class Clock:
    """Maps log times (ns since the epoch) onto the recording's two timelines."""

    start_ns: int

    def set(self, rec: rr.RecordingStream, t_ns: int, index: int) -> None:
        rec.set_time(TIMELINE_SESSION, duration=(t_ns - self.start_ns) / 1e9)
        rec.set_time(TIMELINE_UTTERANCE, sequence=index)


def entity_part(name: str) -> str:
    """One entity path part from a free-form id (utterance ids may hold any character)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"


def class_colors(classes: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """Stable colours: the robot and 'none' grey, the others from the palette in order."""
    out: dict[str, tuple[int, int, int]] = {}
    k = 0
    for c in classes:
        if c in (ROBOT_ID, NONE_CLASS):
            out[c] = NONE_COLOR
        else:
            out[c] = PALETTE[k % len(PALETTE)]
            k += 1
    return out


# -- static setup ---------------------------------------------------------------------------
def log_styles(
    rec: rr.RecordingStream,
    kind: str,
    classes: Sequence[str],
    prefix: str = "",
    with_truth: bool = True,
) -> None:
    """Series styles of one decision ("speaker", "listeners", "response"): a line per class
    for the predicted probability, a dot per class at 1 where the annotation says so."""
    colors = class_colors(classes)
    for c in classes:
        rec.log(
            f"{prefix}{ENTITY_SCORES}/{kind}/{entity_part(c)}",
            rr.SeriesLines(colors=colors[c], names=f"P({c})", widths=2.0),
            static=True,
        )
        if with_truth:
            rec.log(
                f"{ENTITY_TRUTH}/{kind}/{entity_part(c)}",
                rr.SeriesPoints(
                    colors=colors[c], names=f"true {c}", marker_sizes=4.0, markers="circle"
                ),
                static=True,
            )


def log_tsne_classes(rec: rr.RecordingStream, map_name: str, classes: Sequence[str]) -> None:
    """The class names and colours of one t-SNE map, as an annotation context."""
    colors = class_colors(classes)
    rec.log(
        f"{ENTITY_TSNE}/{map_name}",
        rr.AnnotationContext([(i, c, colors[c]) for i, c in enumerate(classes)]),
        static=True,
    )


# -- cameras --------------------------------------------------------------------------------
def _frame_times(
    clock: Clock, t_ns: Sequence[int], utterance_index: Sequence[int]
) -> list[rr.TimeColumn]:
    """The time columns of a batch of camera frames: session time and utterance index."""
    return [
        rr.TimeColumn(TIMELINE_SESSION, duration=[(t - clock.start_ns) / 1e9 for t in t_ns]),
        rr.TimeColumn(TIMELINE_UTTERANCE, sequence=list(utterance_index)),
    ]


def log_frames(
    rec: rr.RecordingStream,
    clock: Clock,
    camera: str,
    frames: Sequence[Frame],
    utterance_index: Sequence[int],
) -> None:
    """A batch of one camera's frames, passing the JPEG bytes through."""
    if not frames:
        return
    rec.send_columns(
        ENTITY_CAMERAS[camera],
        indexes=_frame_times(clock, [f.t_ns for f in frames], utterance_index),
        columns=rr.EncodedImage.columns(
            blob=[f.data for f in frames], media_type=[f"image/{f.format}" for f in frames]
        ),
    )


def log_video_stream(rec: rr.RecordingStream, camera: str) -> None:
    """A camera's entity as an H.264 video stream (static: the codec never changes)."""
    rec.log(ENTITY_CAMERAS[camera], rr.VideoStream(codec=rr.VideoCodec.H264), static=True)


def log_video(
    rec: rr.RecordingStream,
    clock: Clock,
    camera: str,
    samples: Sequence[Sample],
    utterance_index: Sequence[int],
) -> None:
    """A batch of one camera's encoded frames (``viz.video``), a sample at each frame's
    time."""
    if not samples:
        return
    rec.send_columns(
        ENTITY_CAMERAS[camera],
        indexes=_frame_times(clock, [s.t_ns for s in samples], utterance_index),
        columns=rr.VideoStream.columns(
            sample=[np.frombuffer(s.data, np.uint8) for s in samples],
            is_keyframe=[s.keyframe for s in samples],
        ),
    )


def clear_camera(rec: rr.RecordingStream, clock: Clock, camera: str, t_ns: int, index: int) -> None:
    """From ``t_ns`` on, ``camera`` shows no frame and no faces (its frames have ended)."""
    clock.set(rec, t_ns, index)
    rec.log(ENTITY_CAMERAS[camera], rr.Clear(recursive=False))
    rec.log(f"{ENTITY_CAMERAS[camera]}/{ENTITY_FACES}", rr.Clear(recursive=True))


def project_heads(info: SessionInfo, camera: Camera) -> dict[str, tuple[float, float]]:
    """Image positions (pixels) of the participants' heads, through the camera's pinhole.

    Without intrinsics, or for a participant behind the camera, heads are spread
    evenly across the image's upper third in session order.
    """
    ids = info.participant_ids
    out = {}
    for i, p in enumerate(info.participants):
        uvd = camera.project(p.position)
        out[p.id] = (
            (uvd[0], uvd[1])
            if uvd is not None and uvd[2] > 1e-3
            else (camera.width * (i + 1) / (len(ids) + 1), camera.height / 3)
        )
    return out


def face_label(b: FaceBox, pose: tuple[float, float, float] | None = None) -> str:
    """A face's label: participant and track, and its head pose where it has landmarks
    (``face_format.head_pose``: yaw > 0 turned towards the image's right, pitch > 0
    looking down; ``pose``: ``b.pose`` where already known)."""
    pose = b.pose if pose is None else pose
    if pose is None:
        return b.label
    yaw, pitch, _ = pose
    # One short line each: on one line the chip was wider than the face, and ran past
    # the panel's edge for a face near the image's.
    return f"{b.label}\nyaw {yaw:+.2f}\npitch {pitch:+.2f}"


# About this many image pixels a label character takes in a camera panel at 1400x900
# (the viewer draws labels at a fixed size; a 480-pixel-wide image shows about 380 wide).
LABEL_CHAR_PX = 8.0


def face_label_anchor(b: FaceBox, label: str, image_width: float | None) -> tuple[float, float]:
    """Where a face's label goes: below the box, centred on it, moved in so that the label
    (centred on its point) stays inside the image (``image_width``, when known)."""
    x, y = b.x + b.w / 2, b.y + b.h + 2
    if image_width:
        half = min(image_width / 2, LABEL_CHAR_PX * max(map(len, label.split("\n"))) / 2 + 4)
        x = min(max(x, half), image_width - half)
    return x, y


def _rgba(colors: np.ndarray) -> np.ndarray:
    """(n, 3) uint8 RGB -> n packed 0xRRGGBBAA, opaque (what Rerun's colour component holds)."""
    c = np.asarray(colors, np.uint32).reshape(-1, 3)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


FaceFrame = tuple[int, int, Sequence[FaceBox]]  # (time ns, utterance index, the frame's faces)


def log_faces(
    rec: rr.RecordingStream,
    clock: Clock,
    camera: str,
    frames: Sequence[FaceFrame],
    colors: dict[str, tuple[int, int, int]],
    image_width: float | None = None,
) -> None:
    """The tracked faces on ``camera``, one row a frame in one ``send_columns`` call an
    entity: a box each, labelled participant, track and head pose, in the participant's
    colour (grey when unassigned); the five landmarks as points and the head pose as an
    arrow from the nose (yaw across, pitch down, in face widths) where the faces pass
    gave landmarks. A frame without faces (or without landmarks) is an empty row, which
    the viewer draws as nothing, as it drew the ``Clear`` once logged there."""
    if not frames:
        return
    path = f"{ENTITY_CAMERAS[camera]}/{ENTITY_FACES}"
    n_frames = len(frames)
    times = _frame_times(clock, [t for t, _, _ in frames], [i for _, i, _ in frames])
    boxes = [b for _, _, bs in frames for b in bs]
    per_frame = np.array([len(bs) for _, _, bs in frames], np.int64)
    xywh = np.array([(b.x, b.y, b.w, b.h) for b in boxes], np.float64).reshape(-1, 4)
    half = xywh[:, 2:] / 2
    box_colors = _rgba(
        np.array([colors.get(b.participant or "", NONE_COLOR) for b in boxes], np.uint8).reshape(
            -1, 3
        )
    )

    def splat(value: float) -> np.ndarray:  # one value a frame, for all its instances
        return np.full(n_frames, value, np.float32)

    rec.send_columns(
        path,
        indexes=times,
        columns=[
            *rr.Boxes2D.columns(
                half_sizes=half, centers=xywh[:, :2] + half, colors=box_colors
            ).partition(per_frame),
            *rr.Boxes2D.columns(radii=splat(rr.components.Radius.ui_points(2.0))),
        ],
    )
    # The labels on points of their own below each box, coloured near-black, which the
    # viewer draws as white text on a dark chip (a box's own label was the box's colour
    # on a light chip, hard to read, and wrapped to the box's width).
    poses = [b.pose for b in boxes]  # (yaw, pitch, mouth) or None, once a face
    labels = [face_label(b, p) for b, p in zip(boxes, poses, strict=True)]
    below = np.array(
        [face_label_anchor(b, t, image_width) for b, t in zip(boxes, labels, strict=True)],
        np.float64,
    ).reshape(-1, 2)
    rec.send_columns(
        f"{path}/{ENTITY_LABELS}",
        indexes=times,
        columns=[
            *rr.Points2D.columns(
                positions=below,
                labels=labels,
                colors=np.full(len(boxes), _rgba(LABEL_COLOR)[0], np.uint32),
            ).partition(per_frame),
            *rr.Points2D.columns(
                show_labels=np.ones(n_frames, bool),
                radii=splat(rr.components.Radius.ui_points(1.0)),
            ),
        ],
    )
    marked = [b for b in boxes if b.landmarks is not None]
    per_frame_marked = np.array(
        [sum(b.landmarks is not None for b in bs) for _, _, bs in frames], np.int64
    )
    landmarks = np.array([b.landmarks for b in marked], np.float64).reshape(-1, 10)
    pose = np.array([p[:2] for p in poses if p is not None], np.float64).reshape(-1, 2)
    width = np.array([b.w for b in marked], np.float64)
    landmark = _rgba(LANDMARK_COLOR)[0]
    rec.send_columns(
        f"{path}/{ENTITY_LANDMARKS}",
        indexes=times,
        columns=[
            *rr.Points2D.columns(
                positions=landmarks.reshape(-1, 2),
                colors=np.full(5 * len(marked), landmark, np.uint32),
            ).partition(5 * per_frame_marked),
            *rr.Points2D.columns(radii=splat(rr.components.Radius.ui_points(3.0))),
        ],
    )
    rec.send_columns(
        f"{path}/{ENTITY_POSE}",
        indexes=times,
        columns=[
            *rr.Arrows2D.columns(
                origins=landmarks[:, 4:6],
                vectors=POSE_ARROW * np.column_stack([pose[:, 0] * width, pose[:, 1] * width / 2]),
                colors=np.full(len(marked), landmark, np.uint32),
            ).partition(per_frame_marked),
            *rr.Arrows2D.columns(radii=splat(rr.components.Radius.ui_points(2.0))),
        ],
    )


def log_audio(
    rec: rr.RecordingStream, clock: Clock, t_ns: int, data: bytes, media_type: str = "audio/wav"
) -> None:
    """The session's microphone as one audio asset (FLAC or WAV), playing from ``t_ns``
    (its first sample) on the session timeline, so that it stays in step with the
    cameras."""
    rec.set_time(TIMELINE_SESSION, duration=(t_ns - clock.start_ns) / 1e9)
    rec.log(ENTITY_AUDIO, rr.AssetAudio(contents=data, media_type=media_type))


def log_speech(rec: rr.RecordingStream, clock: Clock, speech: SpeechActivity) -> None:
    """The microphone's voice activity as a 0/1 step line on the session timeline: a 1 at
    each speech segment's start and a 0 at its end, held until the next point (the
    series' StepAfter interpolation; joined by straight lines, a zoomed-out plot of
    steps a microsecond wide averaged them into a ramp), from the recording's first
    sample to its last."""
    merged: list[list[int]] = []  # segments that touch (a long turn cut in two) as one
    for s, e in speech.segments_ns.tolist():
        if merged and s <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], e)
        else:
            merged.append([s, e])
    times, values = [speech.start_ns], [0.0]
    for s, e in merged:
        if s <= times[-1]:  # speech from the first sample on
            times.pop()
            values.pop()
        times += [s, e]
        values += [1.0, 0.0]
    if speech.end_ns > times[-1]:
        times.append(speech.end_ns)
        values.append(0.0)
    rec.log(
        ENTITY_SPEECH,
        rr.SeriesLines(
            names="speech", widths=2.0, interpolation_mode="StepAfter", aggregation_policy="Off"
        ),
        static=True,
    )
    rec.send_columns(
        ENTITY_SPEECH,
        indexes=[
            rr.TimeColumn(TIMELINE_SESSION, duration=[(t - clock.start_ns) / 1e9 for t in times])
        ],
        columns=rr.Scalars.columns(scalars=values),
    )


def log_note(rec: rr.RecordingStream, path: str, message: str) -> None:
    rec.log(path, rr.TextLog(message, level=rr.TextLogLevel.WARN), static=True)


def log_heads(rec: rr.RecordingStream, heads: dict[str, tuple[float, float]]) -> None:
    colors = class_colors(list(heads))
    rec.log(
        ENTITY_HEADS,
        rr.Points2D(
            list(heads.values()),
            labels=list(heads),
            colors=[colors[p] for p in heads],
            radii=rr.components.Radius.ui_points(4.0),
        ),
        static=True,
    )


def log_addressing(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: int,
    index: int,
    heads: dict[str, tuple[float, float]],
    speaker: str | None,
    listeners: Sequence[str],
    predicted: bool,
    prefix: str = "",
) -> None:
    """Arrows from the speaker's head to each listener's head on the scene camera."""
    clock.set(rec, t_ns, index)
    path = prefix + (ENTITY_ARROWS_PRED if predicted else ENTITY_ARROWS_TRUE)
    targets = [p for p in listeners if p in heads and p != speaker]
    if speaker not in heads or not targets:
        rec.log(path, rr.Clear(recursive=False))
        return
    origin = np.asarray(heads[speaker])
    # Predicted arrows are drawn a few pixels lower so both stay visible when they agree.
    shift = np.array([0.0, 3.0 if predicted else 0.0])
    vectors = [np.asarray(heads[p]) - origin for p in targets]
    rec.log(
        path,
        rr.Arrows2D(
            origins=[origin + shift] * len(targets),
            vectors=vectors,
            colors=PRED_COLOR if predicted else TRUE_COLOR,
            labels=["predicted" if predicted else "true"] * len(targets),
            show_labels=False,
            radii=rr.components.Radius.ui_points(1.5),
        ),
    )


def clear_addressing(
    rec: rr.RecordingStream, clock: Clock, t_ns: int, index: int, prefix: str = ""
) -> None:
    clock.set(rec, t_ns, index)
    for path in (ENTITY_ARROWS_TRUE, ENTITY_ARROWS_PRED):
        rec.log(prefix + path, rr.Clear(recursive=False))


# -- transcript, decisions, failures ----------------------------------------------------
def speaker_label(speaker: str | None, name: str | None) -> str:
    """A speaker as the transcript shows it: the id, and the name beside it when it says
    more ("A (Diane)")."""
    if speaker is None:
        return "?"
    return f"{speaker} ({name})" if name and name != speaker else speaker


def transcript_line(
    utterance_id: str,
    speaker: str | None,
    text: str,
    name: str | None = None,
    doubt: float | None = None,
) -> str:
    line = f"[{utterance_id}] {speaker_label(speaker, name)}: {text}"
    if doubt is not None:
        line += f"  (speaker uncertain: {doubt:.2f})"
    return line


def log_transcripts(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: Sequence[int],
    index: Sequence[int],
    lines: Sequence[str],
    warn: Sequence[bool],
) -> None:
    """Transcript entries (``transcript_line``), each at its utterance's start, in one
    call; ``warn``: an attribution of low confidence, logged as a warning."""
    if not lines:
        return
    rec.send_columns(
        ENTITY_TRANSCRIPT,
        indexes=_frame_times(clock, t_ns, index),
        columns=rr.TextLog.columns(
            text=list(lines),
            level=[rr.TextLogLevel.WARN if w else rr.TextLogLevel.INFO for w in warn],
        ),
    )


RECENT_LINES = 8  # transcript lines the wrapped view shows, the current one last


def markdown_escape(text: str) -> str:
    """``text`` shown as it is in markdown (a transcript's words are never markup)."""
    return re.sub(r"([\\`*_{}\[\]()#+\-.!|<>~])", r"\\\1", text)


def log_recent_transcript(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: Sequence[int],
    index: Sequence[int],
    lines: Sequence[str],
) -> None:
    """At each utterance's start, the transcript's last ``RECENT_LINES`` lines up to it as a
    text document, the current one in bold: a document wraps its lines to the panel's
    width, where a text log's rows ran past its edge."""
    if not lines:
        return
    escaped = [markdown_escape(x) for x in lines]
    docs = [
        "\n\n".join([*escaped[max(0, k - RECENT_LINES + 1) : k], f"**{escaped[k]}**"])
        for k in range(len(lines))
    ]
    log_current(rec, clock, t_ns, index, docs, path=ENTITY_TRANSCRIPT_RECENT)


def _series(
    rec: rr.RecordingStream,
    clock: Clock,
    path: str,
    t_ns: Sequence[int],
    index: Sequence[int],
    values: Sequence[float],
) -> None:
    if values:
        rec.send_columns(
            path,
            indexes=_frame_times(clock, t_ns, index),
            columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)),
        )


def log_scores(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: Sequence[int],
    index: Sequence[int],
    kind: str,
    probs: Sequence[dict[str, float]],
    prefix: str = "",
) -> None:
    """Predicted class probabilities of a series of decisions, each at the time it is
    made: a series a class, in one call each."""
    classes = list(dict.fromkeys(c for p in probs for c in p))
    for c in classes:
        at = [k for k, p in enumerate(probs) if c in p]
        _series(
            rec,
            clock,
            f"{prefix}{ENTITY_SCORES}/{kind}/{entity_part(c)}",
            [t_ns[k] for k in at],
            [index[k] for k in at],
            [float(probs[k][c]) for k in at],
        )


def log_truth(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: Sequence[int],
    index: Sequence[int],
    kind: str,
    classes: Sequence[str],
    true: Sequence[Sequence[str]],
) -> None:
    """The annotated classes of a series of decisions as 1 (true) or 0 per class."""
    for c in classes:
        _series(
            rec,
            clock,
            f"{ENTITY_TRUTH}/{kind}/{entity_part(c)}",
            t_ns,
            index,
            [1.0 if c in t else 0.0 for t in true],
        )


def log_current(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: Sequence[int],
    index: Sequence[int],
    markdown: Sequence[str],
    path: str = ENTITY_CURRENT,
) -> None:
    """The cards of the utterances, each from its decision on: truth against prediction."""
    if markdown:
        rec.send_columns(
            path,
            indexes=_frame_times(clock, t_ns, index),
            columns=rr.TextDocument.columns(
                text=list(markdown), media_type=[rr.MediaType.MARKDOWN] * len(markdown)
            ),
        )


def log_warning(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: int,
    index: int,
    root: str,
    utterance_id: str,
    message: str,
) -> None:
    """A warning under ``root/<utterance id>``: a failure, or a disagreement in a diff."""
    clock.set(rec, t_ns, index)
    rec.log(
        f"{root}/{entity_part(utterance_id)}",
        rr.TextLog(f"[{utterance_id}] {message}", level=rr.TextLogLevel.WARN),
    )


def log_failure(
    rec: rr.RecordingStream, clock: Clock, t_ns: int, index: int, utterance_id: str, message: str
) -> None:
    log_warning(rec, clock, t_ns, index, ENTITY_FAILURES, utterance_id, message)


# -- the diff's lanes ---------------------------------------------------------------------
def log_lane(
    rec: rr.RecordingStream,
    clock: Clock,
    path: str,
    spans: Sequence[tuple[int, int, int, str]],
    colors: dict[str, tuple[int, int, int]],
) -> None:
    """One lane of a state timeline: each span (start ns, end ns, utterance index, state)
    a mark in its state's colour (``colors``), nothing between spans; in one call."""
    # RGBA tuples: packed integers in a numpy array were taken for something else (the
    # viewer drew its own palette).
    rec.log(
        path,
        rr.StateConfiguration(values=list(colors), colors=[(*rgb, 255) for rgb in colors.values()]),
        static=True,
    )
    times, index, states = [], [], []
    for k, (start, end, i, state) in enumerate(spans):
        nxt = spans[k + 1][0] if k + 1 < len(spans) else None
        times += [start, end if nxt is None else min(end, nxt)]
        index += [i, i]
        states += [state, ""]  # "": the state ends (a gap until the next span)
    if times:
        rec.send_columns(
            path,
            indexes=_frame_times(clock, times, index),
            columns=rr.StateChange.columns(state=states),
        )


def legend_text(colors: dict[str, tuple[int, int, int]], extra: str = "") -> str:
    """The class colours as one line of markdown (the lanes' legend, shown once)."""
    parts = [f"**{c}** {COLOR_NAMES.get(rgb, f'rgb{rgb}')}" for c, rgb in colors.items()]
    return "Response classes: " + " · ".join(parts) + (f" · {extra}" if extra else "")


# -- t-SNE ----------------------------------------------------------------------------------
TSNE_LABEL_CHARS = 56  # the current utterance's label on a t-SNE map, cut to this length


def short_label(text: str, n: int = TSNE_LABEL_CHARS) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def log_tsne_map(
    rec: rr.RecordingStream,
    map_name: str,
    reference: np.ndarray,
    reference_labels: np.ndarray,
    points: np.ndarray,
    labels: np.ndarray,
    hover: Sequence[str],
    failed: np.ndarray,
) -> None:
    """One projection: the reference corpus faint, the session's utterances on top (class
    ids = true class, hover text = the utterance), failures ringed in red."""
    root = f"{ENTITY_TSNE}/{map_name}"
    if len(reference):
        rec.log(
            f"{root}/reference",
            rr.Points2D(
                reference,
                class_ids=np.asarray(reference_labels, dtype=np.uint16),
                radii=rr.components.Radius.ui_points(2.0),
                draw_order=10.0,
            ),
            static=True,
        )
    rec.log(
        f"{root}/session",
        rr.Points2D(
            points,
            class_ids=np.asarray(labels, dtype=np.uint16),
            labels=list(hover),
            show_labels=False,
            radii=rr.components.Radius.ui_points(5.0),
            draw_order=30.0,
        ),
        static=True,
    )
    failed = np.asarray(failed, dtype=bool)
    rec.log(
        f"{root}/failures",
        rr.Points2D(
            points[failed],
            colors=FAILURE_COLOR,
            labels=[h for h, f in zip(hover, failed, strict=True) if f],
            show_labels=False,
            radii=rr.components.Radius.ui_points(8.0),
            draw_order=20.0,
        ),
        static=True,
    )


def tsne_label_anchor(*maps: np.ndarray) -> tuple[float, float]:
    """Where a map's current-utterance label goes: centred above all its points (the 2D
    view's y grows downwards), so that the label covers none of them."""
    pts = np.concatenate([np.asarray(m, np.float64).reshape(-1, 2) for m in maps])
    if not len(pts):
        return 0.0, 0.0
    lo, hi = pts.min(0), pts.max(0)
    return float((lo[0] + hi[0]) / 2), float(lo[1] - 0.12 * max(hi[1] - lo[1], 1e-6))


def log_tsne_current(
    rec: rr.RecordingStream,
    clock: Clock,
    t_ns: Sequence[int],
    index: Sequence[int],
    map_name: str,
    points: np.ndarray,
    hover: Sequence[str],
    anchor: tuple[float, float] | None = None,
) -> None:
    """Each utterance's point, highlighted from its decision on as time moves: a yellow
    ring drawn behind the session's points and around the red failure rings; its hover
    text on a point of its own at ``anchor`` (``tsne_label_anchor``: above the map, off
    its points), near-black, which the viewer draws as white text on a dark chip (in the
    ring's yellow it was yellow on white)."""
    n = len(hover)
    if not n:
        return
    times = _frame_times(clock, t_ns, index)
    positions = np.asarray(points, np.float32).reshape(n, 2)
    at = np.tile(
        np.asarray(anchor if anchor is not None else tsne_label_anchor(positions), np.float32),
        (n, 1),
    )
    rec.send_columns(
        f"{ENTITY_TSNE}/{map_name}/current",
        indexes=times,
        columns=rr.Points2D.columns(
            positions=positions,
            colors=np.full(n, _rgba(CURRENT_COLOR)[0], np.uint32),
            radii=np.full(n, rr.components.Radius.ui_points(11.0), np.float32),
            draw_order=np.full(n, 25.0, np.float32),
        ),
    )
    rec.send_columns(
        f"{ENTITY_TSNE}/{map_name}/current/label",
        indexes=times,
        columns=rr.Points2D.columns(
            positions=at,
            colors=np.full(n, _rgba(LABEL_COLOR)[0], np.uint32),
            labels=[short_label(h) for h in hover],
            show_labels=np.ones(n, bool),
            radii=np.full(n, rr.components.Radius.ui_points(1.0), np.float32),
            draw_order=np.full(n, 26.0, np.float32),
        ),
    )
