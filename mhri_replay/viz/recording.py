"""One replayed session as a Rerun recording: cameras, transcript, decisions, failures, t-SNE.

``record_session`` composes the ``log_*`` functions of ``log_rerun`` over a session
whose predictions are already made (the model runs in streaming mode before). It
reads the log's frames once more, streaming, and passes their bytes through.
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np
import rerun as rr

from mhri_replay.core.constants import (
    CAMERA_SCENE,
    CAMERA_TOPICS,
    ENTITY_AUDIO,
    ENTITY_CURRENT,
    ENTITY_DISAGREEMENTS,
    ENTITY_LANES,
    ENTITY_LEGEND,
    ENTITY_MODELS,
    ENTITY_TRUTH,
    RERUN_APP_ID,
    TOPIC_AUDIO,
    TSNE_MAPS,
)
from mhri_replay.core.errors import LogError
from mhri_replay.core.vocabulary import GAZE_CATEGORY_NAMES, NO_DECISION, NONE_CLASS
from mhri_replay.engine.replay_records import ReplayedUtterance, SessionReplay
from mhri_replay.logs.face_format import FaceBox
from mhri_replay.logs.format import Annotation, SessionInfo
from mhri_replay.logs.reader import Frame, SessionLog
from mhri_replay.viz import log_rerun
from mhri_replay.viz.audio_asset import session_audio
from mhri_replay.viz.blueprint import diff_blueprint, replay_blueprint
from mhri_replay.viz.video import H264Stream, camera_format

# Frames this long after a failure's end stay in a --failures-only replay (the reaction).
CONTEXT_AFTER_NS = 1_000_000_000
DECISIONS = ("speaker", "listeners", "response")


def speaker_doubts(info: SessionInfo) -> dict[str, float]:
    """Utterance id -> the confidence of its speaker's attribution, for those below the
    mark ``record transcribe`` stored in the metadata (values out of [0, 1] ignored)."""
    spk = info.extra.get("transcribed", {}).get("speakers", {})
    conf, mark = spk.get("confidence"), spk.get("low_confidence")
    if not isinstance(conf, dict) or not isinstance(mark, (int, float)):
        return {}
    return {
        k: float(c)
        for k, c in conf.items()
        if isinstance(c, (int, float)) and 0 <= c <= 1 and c < mark
    }


# What the card shows where the truth is not known: no annotation, or a field the
# annotation leaves out (``extra.unannotated``, e.g. listeners of a dialogue transcript).
NOT_ANNOTATED = "not annotated"


def unannotated(a: Annotation | None) -> set[str]:
    """The fields an annotation leaves out (``extra.unannotated``)."""
    return set((a.extra or {}).get("unannotated", ())) if a is not None else set()


def card(u: ReplayedUtterance, names: dict[str, str] | None = None) -> str:
    """Markdown card of an utterance: truth against prediction; the response first, the
    decision the replay is about. A field whose truth is not known shows as not
    annotated, with no mark: unknown truth is never a miss."""
    a = u.annotation
    unknown = unannotated(a)

    def row(name: str, true: str | None, pred: str | None) -> str:
        if pred is None:  # a method that does not decide this (an LLM: speaker, listeners)
            return f"| {name} | {true or NOT_ANNOTATED} | – |"
        if true is None:
            return f"| {name} | *{NOT_ANNOTATED}* | {pred} |"
        return f"| {name} | {true} | {pred}{' ✓' if true == pred else ' ✗'} |"

    scene = u.speaker is not None
    who = log_rerun.speaker_label(u.utterance.speaker, (names or {}).get(u.utterance.speaker or ""))
    title = f"### {u.utterance.id}: {who}\n\n> {u.utterance.text}\n\n"
    listeners = (
        None
        if a is None or "listeners" in unknown
        else (", ".join(sorted(a.listeners)) or NONE_CLASS)
    )
    response = None if "respond" in unknown else u.true_response
    rows = [
        "| | annotated | predicted |",
        "|---|---|---|",
        row("response", response, u.response),
        row("speaker", a.speaker if a else None, u.speaker),
        row(
            "listeners",
            listeners,
            (", ".join(sorted(u.listeners)) or NONE_CLASS) if scene else None,
        ),
    ]
    tail = ""
    if u.gaze_category:
        tail += f"\n\ngaze: **{GAZE_CATEGORY_NAMES.get(u.gaze_category, u.gaze_category)}**"
    if u.failure:
        tail += f"\n\n**failure:** {u.failure}"
    elif a is None:
        tail += "\n\nno annotation: prediction only"
    return title + "\n".join(rows) + tail


def _frame_batches(
    log: SessionLog,
    starts: list[int],
    keep: list[tuple[int, int]] | None,
    cameras: Sequence[str] = tuple(CAMERA_TOPICS),
):
    """(camera, frames, utterance index of each) in batches; ``keep``: time spans to keep."""
    pending: dict[str, tuple[list[Frame], list[int]]] = {c: ([], []) for c in cameras}
    for frame in log.frames(cameras):
        if keep is not None and not any(lo <= frame.t_ns <= hi for lo, hi in keep):
            continue
        frames, index = pending[frame.camera]
        frames.append(frame)
        index.append(max(0, bisect.bisect_right(starts, frame.t_ns) - 1))
        if len(frames) >= log_rerun.FRAME_BATCH:
            yield frame.camera, frames, index
            pending[frame.camera] = ([], [])
    for camera, (frames, index) in pending.items():
        yield camera, frames, index


Heads = Callable[[int], dict[str, tuple[float, float]]]  # time ns -> participant -> (u, v)


def heads_over_time(
    static: dict[str, tuple[float, float]], faces: Sequence[tuple[int, list[FaceBox]]]
) -> Heads:
    """Where each participant's head is at a time: the centre of their tracked face in the
    scene camera's frame nearest that time, else ``static`` (the calibration's projection
    or the evenly spread guess)."""
    times = [t for t, _ in faces]

    def at(t_ns: int) -> dict[str, tuple[float, float]]:
        out = dict(static)
        if times:
            k = bisect.bisect_left(times, t_ns)
            k = min(
                range(max(0, k - 1), min(len(times), k + 1)), key=lambda j: abs(times[j] - t_ns)
            )
            out.update({b.participant: b.center for b in faces[k][1] if b.participant})
        return out

    return at


def log_decisions(
    rec: rr.RecordingStream,
    clock: log_rerun.Clock,
    utts: Sequence[ReplayedUtterance],
    prefix: str = "",
    names: dict[str, str] | None = None,
) -> None:
    """The model's decisions on ``utts``, each at its utterance's end (when the robot
    makes it): the class probabilities and the cards, as columns."""
    t, i = [u.utterance.end_ns for u in utts], [u.index for u in utts]
    log_rerun.log_scores(rec, clock, t, i, "speaker", [u.speaker_probs for u in utts], prefix)
    log_rerun.log_scores(rec, clock, t, i, "listeners", [u.listener_probs for u in utts], prefix)
    log_rerun.log_scores(rec, clock, t, i, "response", [u.response_probs for u in utts], prefix)
    log_rerun.log_current(
        rec, clock, t, i, [card(u, names) for u in utts], path=f"{prefix}{ENTITY_CURRENT}"
    )


# A camera whose last frame is more than this many frame periods before the session's end
# is cleared one period after it (``apps.info`` warns of it).
ENDED_FRAMES = 3


def log_cameras(
    rec: rr.RecordingStream,
    clock: log_rerun.Clock,
    log: SessionLog,
    starts: list[int],
    spans: list[tuple[int, int]] | None,
    cameras: str = "auto",
    names: Sequence[str] = tuple(CAMERA_TOPICS),
) -> None:
    """The log's camera frames (within ``spans`` when given), each camera as
    ``viz.video.camera_format`` says: "video", an H.264 stream (``viz.video``); "jpeg",
    each frame as logged. Each stream is encoded on a thread of its own (the JPEG decoder
    and the encoder release the GIL), its batches in order, a few at a time, while the
    log is read on."""
    specs = {c.name: c for c in log.info.cameras}
    last: dict[str, tuple[int, int]] = {}  # camera -> its last frame's time and utterance
    streams: dict[str, tuple[H264Stream, ThreadPoolExecutor]] = {}
    pending: deque[tuple[str, Future, list[int]]] = deque()

    def log_next() -> None:
        camera, done, index = pending.popleft()
        log_rerun.log_video(rec, clock, camera, done.result(), index)

    try:
        for camera, frames, index in _frame_batches(log, starts, spans, names):
            spec = specs.get(camera)
            size = (spec.width, spec.height) if spec else (0, 0)
            if frames:
                last[camera] = (frames[-1].t_ns, index[-1])
            if camera_format(cameras, *size) == "jpeg" or not frames:
                log_rerun.log_frames(rec, clock, camera, frames, index)
                continue
            if camera not in streams:
                streams[camera] = (
                    H264Stream(spec.fps if spec else 0.0, f"{log.where}: {camera}"),
                    ThreadPoolExecutor(1, thread_name_prefix=f"encode-{camera}"),
                )
                log_rerun.log_video_stream(rec, camera)
                # Rows logged one by one wait in the batcher while columns go out at
                # once: without this the stream's codec came at the end of the file,
                # after every sample, and the viewer showed no frame until it had all.
                rec.flush()
            stream, pool = streams[camera]
            batch = [(f.t_ns, f.data) for f in frames]
            pending.append(
                (camera, pool.submit(lambda s=stream, b=batch: list(s.encode(b))), index)
            )
            while len(pending) > 2 * len(streams):
                log_next()
        while pending:
            log_next()
    finally:
        for _, pool in streams.values():
            pool.shutdown(cancel_futures=True)
    if spans is None:  # a camera that ends before the session shows nothing after it
        for camera, (t_ns, index) in last.items():
            spec = specs.get(camera)
            period = int(1e9 / spec.fps) if spec and 0 < spec.fps <= 1000 else 100_000_000
            if log.end_ns - t_ns > ENDED_FRAMES * period:
                log_rerun.clear_camera(rec, clock, camera, t_ns + period, index)


def _session_audio(rec: rr.RecordingStream, replay: SessionReplay) -> tuple[Any, Any]:
    """The log's audio and its speech activity (computed with the replay, carried on
    it), (None, None) without audio; audio that cannot be read is left out with a note
    in the recording."""
    log = replay.log
    if replay.speech_note:
        log_rerun.log_note(rec, ENTITY_AUDIO, replay.speech_note)
        return None, None
    try:
        if log.topics.get(TOPIC_AUDIO):
            return session_audio(log), replay.speech
    except LogError as e:
        log_rerun.log_note(rec, ENTITY_AUDIO, f"audio left out: {e}")
    return None, None


def _scene_heads(
    rec: rr.RecordingStream, log: SessionLog, faces: dict[str, list[tuple[int, list[FaceBox]]]]
) -> Callable[[int], dict[str, tuple[float, float]]]:
    """Where each participant's head is in the scene camera at a time: the face tracks,
    else the calibration's projection (logged once, as static)."""
    scene = next((c for c in log.info.cameras if c.name == CAMERA_SCENE), None)
    static = log_rerun.project_heads(log.info, scene) if scene is not None else {}
    if static and not faces.get(CAMERA_SCENE):
        log_rerun.log_heads(rec, static)
    return heads_over_time(static, faces.get(CAMERA_SCENE, []))


def _log_transcript(
    rec: rr.RecordingStream,
    clock: log_rerun.Clock,
    info: SessionInfo,
    shown: Sequence[ReplayedUtterance],
) -> None:
    """The transcript lines (names beside ids, uncertain speakers flagged), each at its
    utterance's start: as a text log, and the last few wrapped in a text document."""
    names, doubts = {p.id: p.name for p in info.participants}, speaker_doubts(info)
    t, i = [u.utterance.start_ns for u in shown], [u.index for u in shown]
    lines = [
        log_rerun.transcript_line(
            u.utterance.id,
            u.utterance.speaker,
            u.utterance.text,
            names.get(u.utterance.speaker or ""),
            doubts.get(u.utterance.id),
        )
        for u in shown
    ]
    log_rerun.log_transcripts(rec, clock, t, i, lines, [u.utterance.id in doubts for u in shown])
    log_rerun.log_recent_transcript(rec, clock, t, i, lines)


def start_recording(
    rec: rr.RecordingStream,
    log: SessionLog,
    suffix: str = "",
) -> log_rerun.Clock:
    """What every recording of a session begins with: its clock from the log's start, only
    the log's own timelines, its name in the viewer's list (``recording_name``)."""
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.send_recording_name(recording_name(log, suffix))
    return log_rerun.Clock(log.start_ns)


def _log_utterances(
    rec: rr.RecordingStream,
    clock: log_rerun.Clock,
    info: SessionInfo,
    shown: list[ReplayedUtterance],
    classes: dict[str, list[str]],
    heads: Callable,
) -> None:
    """Each utterance's transcript line (names beside ids, uncertain speakers flagged), its
    annotation (arrows and truth), the model's decisions and its failure; the series and
    texts as columns, one call an entity, the arrows (cleared at each start) one by one."""
    names = {p.id: p.name for p in info.participants}
    for u in shown:
        a, s = u.annotation, u.utterance
        log_rerun.clear_addressing(rec, clock, s.start_ns, u.index)
        if a is not None:
            log_rerun.log_addressing(
                rec,
                clock,
                s.start_ns,
                u.index,
                heads(s.start_ns),
                a.speaker,
                a.listeners,
                predicted=False,
            )
        log_rerun.log_addressing(
            rec, clock, s.end_ns, u.index, heads(s.end_ns), u.speaker, u.listeners, predicted=True
        )
    _log_transcript(rec, clock, info, shown)
    annotated = [u for u in shown if u.annotation is not None]
    t, i = [u.utterance.start_ns for u in annotated], [u.index for u in annotated]
    log_rerun.log_truth(
        rec, clock, t, i, "speaker", classes["speaker"], [[u.annotation.speaker] for u in annotated]
    )
    for field, values in (
        ("listeners", lambda u: u.annotation.listeners),
        ("response", lambda u: [u.true_response]),
    ):
        # No truth plotted where the annotation leaves the field out.
        known = [
            u
            for u in annotated
            if ("respond" if field == "response" else field) not in unannotated(u.annotation)
        ]
        log_rerun.log_truth(
            rec,
            clock,
            [u.utterance.start_ns for u in known],
            [u.index for u in known],
            field,
            classes[field],
            [values(u) for u in known],
        )
    log_decisions(rec, clock, shown, names=names)
    for u in shown:
        if u.failure:
            log_rerun.log_failure(
                rec, clock, u.utterance.end_ns, u.index, u.utterance.id, u.failure
            )


def _log_tsne(
    rec: rr.RecordingStream,
    clock: log_rerun.Clock,
    replay: SessionReplay,
    shown: list[ReplayedUtterance],
) -> None:
    """The t-SNE maps: the reference corpus, the session's points, the current one."""
    for name in TSNE_MAPS:
        m = replay.tsne.get(name)
        if m is None:
            continue
        idx = np.array([u.index for u in shown], dtype=np.int64)
        log_rerun.log_tsne_classes(rec, name, m.classes)
        failed = np.array([bool(u.failure) for u in shown], dtype=bool)
        log_rerun.log_tsne_map(
            rec,
            name,
            m.reference,
            m.reference_labels,
            m.points[idx],
            m.labels[idx],
            [u.hover for u in shown],
            failed,
        )
        log_rerun.log_tsne_current(
            rec,
            clock,
            [u.utterance.end_ns for u in shown],
            idx.tolist(),
            name,
            m.points[idx],
            [u.hover for u in shown],
            log_rerun.tsne_label_anchor(m.reference, m.points[idx]),
        )


def _log_media(
    rec: rr.RecordingStream,
    clock: log_rerun.Clock,
    replay: SessionReplay,
    spans: list[tuple[int, int]] | None,
    faces: dict[str, list[tuple[int, list[FaceBox]]]],
    audio: Any,
    speech: Any,
    cameras: str = "auto",
) -> None:
    """Face boxes, audio, speech activity and the camera frames (within ``spans`` when
    given; ``cameras``: how the frames are held, ``viz.video.CAMERA_FORMATS``)."""
    log, utts = replay.log, replay.utterances
    starts = [u.utterance.start_ns for u in utts]
    colors = log_rerun.class_colors(log.info.participant_ids)
    widths = {c.name: c.width for c in log.info.cameras}
    for camera, per_frame in faces.items():
        log_rerun.log_faces(
            rec,
            clock,
            camera,
            [
                (t, max(0, bisect.bisect_right(starts, t) - 1), boxes)
                for t, boxes in per_frame
                if spans is None or any(lo <= t <= hi for lo, hi in spans)
            ],
            colors,
            widths.get(camera),
        )
    if audio is not None:
        log_rerun.log_audio(rec, clock, *audio)
    if speech is not None:
        log_rerun.log_speech(rec, clock, speech)
    log_cameras(rec, clock, log, starts, spans, cameras)


def recording_name(log: SessionLog, suffix: str = "") -> str:
    """A recording's name in the viewer's recordings list: the log's file name first
    (what tells a corpus's sessions apart; the list cuts long names short), its session
    id after it where that differs."""
    sid = log.info.session_id
    return log.path.stem + (f" ({sid})" if sid and sid != log.path.stem else "") + suffix


def record_session(
    rec: rr.RecordingStream,
    replay: SessionReplay,
    failures_only: bool = False,
    several: bool = False,
    cameras: str = "auto",
) -> None:
    """Log ``replay`` into ``rec`` (an open recording with its sink set); ``several``: it
    is one of several sessions in one file; ``cameras``: how the frames are held
    (``viz.video.CAMERA_FORMATS``)."""
    log, utts = replay.log, replay.utterances
    clock = start_recording(rec, log)
    audio, speech = _session_audio(rec, replay)
    rec.send_blueprint(
        replay_blueprint(
            has_truth=replay.has_truth,
            has_tsne=bool(replay.tsne),
            has_audio=audio is not None,
            several=several,
            duration_s=log.duration_s,
        )
    )

    if replay.decides_only:  # a rule, a table without probabilities: its decision as 1
        names = response_classes_of([replay])
        utts = [replace(u, response_probs={c: float(c == u.response) for c in names}) for u in utts]
        replay = replace(replay, utterances=utts)
    first = utts[0] if utts else None
    classes = {
        "speaker": list(first.speaker_probs) if first else [],
        "listeners": list(first.listener_probs) if first else [],
        "response": list(first.response_probs) if first else [],
    }
    for kind in DECISIONS:
        log_rerun.log_styles(rec, kind, classes[kind], with_truth=replay.has_truth)
    faces: dict[str, list[tuple[int, list[FaceBox]]]] = {c: [] for c in log.face_cameras}
    for cam, t, boxes in log.faces():
        faces[cam].append((t, boxes))
    heads = _scene_heads(rec, log, faces)

    keep_idx = replay.context() if failures_only else None
    shown = [u for u in utts if keep_idx is None or u.index in keep_idx]
    _log_utterances(rec, clock, log.info, shown, classes, heads)
    _log_tsne(rec, clock, replay, shown)

    # The small entities go to the sink before the video, so a viewer that loads the
    # file in order shows decisions, transcript and t-SNE at once.
    rec.flush()
    spans = None
    if keep_idx is not None:
        spans = [
            (utts[i].utterance.start_ns, utts[i].utterance.end_ns + CONTEXT_AFTER_NS)
            for i in sorted(keep_idx)
        ]
    _log_media(rec, clock, replay, spans, faces, audio, speech, cameras)


def response_classes_of(replays: Sequence[SessionReplay]) -> list[str]:
    """Every response class the replays' methods name (probabilities or decisions) or the
    annotation does, in the order they come: the classes of a plot of decisions."""
    classes: list[str] = []
    for replay in replays:
        for u in replay.utterances:
            for c in (*u.response_probs, u.response, u.true_response):
                if c is not None and c not in classes and c != NO_DECISION:
                    classes.append(c)
    return classes


ENTITY_DECISION = "decision"  # diff: models/<name>/decision, one entry an utterance


def decision_line(u: ReplayedUtterance) -> str:
    """A method's decision on ``u`` as one line, against the annotation where there is one."""
    line = f"[{u.utterance.id}] {u.response}"
    if u.true_response is not None:
        right = "right" if u.response == u.true_response else "wrong"
        line += f"  (annotated {u.true_response}: {right})"
    return line


def lane_path(k: int, n: int, name: str) -> str:
    """The entity of lane ``k`` of ``n``: numbered, as the viewer orders lanes by name."""
    return f"{ENTITY_LANES}/{k:0{len(str(n - 1))}d}_{log_rerun.entity_part(name)}"


def log_lanes(
    rec: rr.RecordingStream,
    clock: log_rerun.Clock,
    replays: Sequence[SessionReplay],
    names: Sequence[str],
    classes: list[str],
    differ: set[str],
) -> None:
    """The diff's one picture: a lane of the annotated response, a lane a method, a lane of
    where they differ; each utterance's decision a mark over the utterance's span in its
    class's colour, the colours named once (``ENTITY_LEGEND``)."""
    first = replays[0].utterances
    shown = [
        *classes,
        *(
            [NO_DECISION]
            if any(u.response == NO_DECISION for r in replays for u in r.utterances)
            else []
        ),
    ]
    colors = log_rerun.class_colors(shown)
    n = len(replays) + 2

    def spans(utts, state) -> list[tuple[int, int, int, str]]:
        return [
            (u.utterance.start_ns, u.utterance.end_ns, u.index, st)
            for u in utts
            if (st := state(u)) is not None
        ]

    truth = spans(
        first, lambda u: None if "respond" in unannotated(u.annotation) else u.true_response
    )
    log_rerun.log_lane(rec, clock, lane_path(0, n, "annotated"), truth, colors)
    for k, (replay, name) in enumerate(zip(replays, names, strict=True), start=1):
        log_rerun.log_lane(
            rec,
            clock,
            lane_path(k, n, name),
            spans(replay.utterances, lambda u: u.response),
            colors,
        )
    log_rerun.log_lane(
        rec,
        clock,
        lane_path(n - 1, n, "disagreements"),
        spans(first, lambda u: log_rerun.DIFFER if u.utterance.id in differ else None),
        {log_rerun.DIFFER: log_rerun.FAILURE_COLOR},
    )
    rec.log(
        ENTITY_LEGEND,
        rr.TextDocument(
            log_rerun.legend_text(
                colors,
                f"**{log_rerun.DIFFER}** red: the methods decide differently (each mark "
                f"spans its utterance; the annotated lane is the truth)",
            ),
            media_type=rr.MediaType.MARKDOWN,
        ),
        static=True,
    )


def record_diff(
    rec: rr.RecordingStream,
    replays: Sequence[SessionReplay],
    names: Sequence[str],
    disagreements: dict[str, str],
    several: bool = False,
    cameras: str = "auto",
) -> None:
    """Several methods' replays of one session side by side, each under
    ``models/<name>/``: its card, its decision (``decision``) and its response
    probabilities (a method that gives none: its decision as 1, the other classes 0),
    against the annotated response (``truth/response``) on the same timeline;
    ``disagreements``: utterance id -> what differs, logged as warnings."""
    log = replays[0].log
    clock = start_recording(rec, log, f": {' vs '.join(names)}")
    rec.send_blueprint(
        diff_blueprint(
            [log_rerun.entity_part(n) for n in names], several, duration_s=log.duration_s
        )
    )
    first = replays[0].utterances
    classes = response_classes_of(replays)
    log_lanes(rec, clock, replays, names, classes, set(disagreements))
    truth = [
        u for u in first if u.annotation is not None and "respond" not in unannotated(u.annotation)
    ]
    if truth:
        colors = log_rerun.class_colors(classes)
        for c in classes:  # the truth's style alone (``log_styles`` pairs it with lines)
            rec.log(
                f"{ENTITY_TRUTH}/response/{log_rerun.entity_part(c)}",
                rr.SeriesPoints(
                    colors=colors[c], names=f"true {c}", marker_sizes=4.0, markers="circle"
                ),
                static=True,
            )
        log_rerun.log_truth(
            rec,
            clock,
            [u.utterance.start_ns for u in truth],
            [u.index for u in truth],
            "response",
            classes,
            [[u.true_response] for u in truth],
        )
    for replay, name in zip(replays, names, strict=True):
        prefix = f"{ENTITY_MODELS}/{log_rerun.entity_part(name)}/"
        shown = list(
            dict.fromkeys(
                [
                    *(c for u in replay.utterances for c in u.response_probs),
                    *([] if not replay.decides_only else classes),
                ]
            )
        )
        log_rerun.log_styles(rec, "response", shown, prefix=prefix, with_truth=False)
        utts = replay.utterances
        t, i = [u.utterance.end_ns for u in utts], [u.index for u in utts]
        log_rerun.log_scores(
            rec,
            clock,
            t,
            i,
            "response",
            [u.response_probs or {c: float(c == u.response) for c in shown} for u in utts],
            prefix,
        )
        log_rerun.log_current(
            rec, clock, t, i, [card(u) for u in utts], path=f"{prefix}{ENTITY_CURRENT}"
        )
        for u in utts:
            clock.set(rec, u.utterance.end_ns, u.index)
            wrong = u.true_response is not None and u.response != u.true_response
            rec.log(
                f"{prefix}{ENTITY_DECISION}",
                rr.TextLog(
                    decision_line(u), level=rr.TextLogLevel.WARN if wrong else rr.TextLogLevel.INFO
                ),
            )
    _log_transcript(rec, clock, log.info, first)
    for u in first:
        s = u.utterance
        if s.id in disagreements:  # named by the log's file, which a person opens
            log_rerun.log_warning(
                rec,
                clock,
                s.end_ns,
                u.index,
                ENTITY_DISAGREEMENTS,
                s.id,
                f"{log.path.name}: {disagreements[s.id]}",
            )
    starts = [u.utterance.start_ns for u in first]
    rec.flush()  # the lanes, cards and styles before the video (``record_session``)
    log_cameras(rec, clock, log, starts, None, cameras, names=(CAMERA_SCENE,))


# The recording's rows are gathered into chunks by size alone, never by a clock: the
# SDK's default also cuts a chunk every 200 ms of wall time, so that identical runs gave
# recordings of different sizes (and thousands of small chunks for the viewer to take
# in). Nothing is viewed live: the recording is written whole, then opened.
BATCHER = {"flush_tick": 1e6, "flush_num_bytes": 2 * 1024 * 1024}


def new_recording(recording_id: str) -> rr.RecordingStream:
    return rr.RecordingStream(
        RERUN_APP_ID, recording_id=recording_id, batcher_config=rr.ChunkBatcherConfig(**BATCHER)
    )


def save_recording(rec: rr.RecordingStream, path: str, log: Callable[[], None]) -> None:
    """Run ``log()`` into ``rec`` and write the recording to ``path``. The bytes come
    through a binary stream and are written here, so that a full disk or a file-size
    limit is an OSError (rerun's own file sink, ``rec.save``, waits forever in flush
    when its write fails)."""
    stream = rec.binary_stream()
    log()
    data = stream.read(flush=True) or b""
    with open(path, "wb") as f:
        f.write(data)


def save_session(
    replay: SessionReplay,
    path: str,
    failures_only: bool = False,
    several: bool = False,
    cameras: str = "auto",
) -> None:
    """Record one session into its own .rrd file."""
    rec = new_recording(replay.recording_id)
    save_recording(rec, path, lambda: record_session(rec, replay, failures_only, several, cameras))
