"""The worst failures as one recording: one step a failure, in the order they were ranked.

``failures --save`` records the failures ``engine.failures.replay_worst`` gives (each with
its session's replay) on one sequence timeline, ``failure``: step k is the k-th worst,
whatever its session, so scrubbing goes from one failure to the next. At each step the
views show that failure alone: its card, both cameras at its decision, the transcript
around it, the ranked list with it marked, and a plot of the response probabilities of
the decisions in its window (``WINDOW_S`` around its decision, on a fixed axis, so that
every failure's plot is zoomed the same).

The window plot is drawn as lines in a 2D view (seconds across, probability up): a time
series view plots against the active timeline, which here counts failures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from mhri_replay.core.constants import (
    CAMERA_TOPICS,
    ENTITY_CAMERAS,
    ENTITY_CURRENT,
    ENTITY_RANKING,
    ENTITY_TRANSCRIPT,
    ENTITY_WINDOW,
    TIMELINE_FAILURE,
)
from mhri_replay.engine.failures import RankedFailure
from mhri_replay.engine.replay_records import ReplayedUtterance
from mhri_replay.logs.reader import Frame
from mhri_replay.viz import log_rerun
from mhri_replay.viz.blueprint import WINDOW_S, WINDOW_X, WINDOW_Y, worst_blueprint
from mhri_replay.viz.recording import card

GRID_COLOR = (170, 170, 170)
EXCERPT_BEFORE, EXCERPT_AFTER = 3, 1  # utterances shown around a failure in its transcript


def _xy(t_s: float, p: float) -> tuple[float, float]:
    """A plot point: seconds from the decision across, probability up (the 2D view's y
    grows downwards)."""
    return WINDOW_X * t_s, WINDOW_Y * (1.0 - p)


def _log_axes(rec: rr.RecordingStream) -> None:
    """The window plot's grid and tick labels, once (static)."""
    lo, hi = WINDOW_S
    lines = [[_xy(lo, p), _xy(hi, p)] for p in (0.0, 0.5, 1.0)]
    lines.append([_xy(0.0, -0.02), _xy(0.0, 1.02)])  # the failure's decision
    rec.log(
        f"{ENTITY_WINDOW}/grid",
        rr.LineStrips2D(
            lines, colors=GRID_COLOR, radii=rr.components.Radius.ui_points(0.5), draw_order=1.0
        ),
        static=True,
    )
    ticks = [(_xy(lo, p), f"{p:g}") for p in (0.0, 0.5, 1.0)]
    ticks += [
        ((_xy(t, 0.0)[0], WINDOW_Y * 1.12), f"{t:+g} s" if t else "decision")
        for t in np.arange(np.ceil(lo), hi + 1e-9, 2.0)
    ]  # under the 0 line
    rec.log(
        f"{ENTITY_WINDOW}/ticks",
        rr.Points2D(
            [p for p, _ in ticks],
            labels=[t for _, t in ticks],
            show_labels=True,
            colors=log_rerun.LABEL_COLOR,
            radii=rr.components.Radius.ui_points(0.5),
        ),
        static=True,
    )


def _probs(u: ReplayedUtterance) -> dict[str, float]:
    """The response probabilities of ``u``; a method without them: its decision as 1."""
    return u.response_probs or {u.response: 1.0}


def _log_window(
    rec: rr.RecordingStream,
    f: RankedFailure,
    classes: Sequence[str],
    colors: dict[str, tuple[int, int, int]],
) -> None:
    """The decisions of ``f``'s window: a line a class through them, the truth as a ring at
    1 in its class's colour, each decision's utterance id below it (the failure marked)."""
    u = f.utterance
    t0 = u.utterance.end_ns
    inside = [
        w
        for w in f.replay.utterances
        if WINDOW_S[0] <= (w.utterance.end_ns - t0) / 1e9 <= WINDOW_S[1]
    ]
    t = [(w.utterance.end_ns - t0) / 1e9 for w in inside]
    for c in classes:
        strip = [_xy(tk, _probs(w).get(c, 0.0)) for tk, w in zip(t, inside, strict=True)]
        rec.log(
            f"{ENTITY_WINDOW}/probabilities/{log_rerun.entity_part(c)}",
            rr.LineStrips2D(
                [strip],
                colors=colors[c],
                labels=[f"P({c})"],
                show_labels=False,
                radii=rr.components.Radius.ui_points(2.0),
                draw_order=20.0,
            ),
        )
        rec.log(
            f"{ENTITY_WINDOW}/points/{log_rerun.entity_part(c)}",
            rr.Points2D(
                strip,
                colors=colors[c],
                radii=rr.components.Radius.ui_points(4.0),
                labels=[f"{w.utterance.id} P({c}) {_probs(w).get(c, 0.0):.2f}" for w in inside],
                show_labels=False,
                draw_order=30.0,
            ),
        )
    truth = [
        (tk, w.true_response) for tk, w in zip(t, inside, strict=True) if w.true_response in colors
    ]
    rec.log(
        f"{ENTITY_WINDOW}/truth",
        rr.Points2D(
            [_xy(tk, 1.0) for tk, _ in truth],
            colors=[colors[c] for _, c in truth],
            labels=[f"annotated {c}" for _, c in truth],
            show_labels=False,
            radii=rr.components.Radius.ui_points(8.0),
            draw_order=10.0,
        ),
    )
    # The decided and the annotated class named at the failure's decision, beside it.
    probs = _probs(u)
    named = {
        u.response: "decided",
        **({u.true_response: "annotated"} if u.true_response in probs else {}),
    }
    rec.log(
        f"{ENTITY_WINDOW}/named",
        rr.Points2D(
            [(_xy(0.0, 0.0)[0] + 18, _xy(0.0, probs.get(c, 0.0))[1]) for c in named],
            labels=[f"{c} {probs.get(c, 0.0):.2f} ({what})" for c, what in named.items()],
            show_labels=True,
            colors=[colors.get(c, log_rerun.NONE_COLOR) for c in named],
            radii=rr.components.Radius.ui_points(0.5),
        ),
    )
    rec.log(
        f"{ENTITY_WINDOW}/utterances",
        rr.Points2D(  # above the 1 line
            [(_xy(tk, 0.0)[0], -0.22 * WINDOW_Y) for tk in t],
            labels=[w.utterance.id + (" ✗" if w is u else "") for w in inside],
            show_labels=True,
            colors=[log_rerun.FAILURE_COLOR if w is u else log_rerun.LABEL_COLOR for w in inside],
            radii=rr.components.Radius.ui_points(1.0),
        ),
    )


def excerpt(f: RankedFailure, names: dict[str, str]) -> str:
    """The transcript around ``f``: a few utterances before it and one after, each with
    its start relative to the failure's decision; the failure in bold."""
    utts = f.replay.utterances
    t0 = f.utterance.utterance.end_ns
    lines = []
    for w in utts[max(0, f.index - EXCERPT_BEFORE) : f.index + EXCERPT_AFTER + 1]:
        s = w.utterance
        who = log_rerun.speaker_label(s.speaker, names.get(s.speaker or ""))
        line = f"`{(s.start_ns - t0) / 1e9:+.1f} s` [{s.id}] {who}: {s.text}"
        lines.append(f"**{line}**" if w is f.utterance else line)
    return "\n\n".join(lines)


def ranking(failures: Sequence[RankedFailure], current: int) -> str:
    """The ranked list as the command printed it, the current failure marked."""
    rows = ["| rank | log | utterance | annotated → decided |", "|---|---|---|---|"]
    for k, f in enumerate(failures):
        u = f.utterance
        mark = "**▶ " if k == current else ""
        rows.append(
            f"| {mark}{f.rank}{'**' if mark else ''} | {Path(f.log).name} | "
            f"{u.utterance.id} | {u.true_response} → {u.response} |"
        )
    return "\n".join(rows)


def _frames_at(failures: Sequence[RankedFailure]) -> dict[tuple[int, str], Frame]:
    """(failure's place, camera) -> the camera's last frame at or before its decision,
    each session's frames read once."""
    out: dict[tuple[int, str], Frame] = {}
    by_log: dict[int, list[int]] = {}
    for k, f in enumerate(failures):
        by_log.setdefault(id(f.replay), []).append(k)
    for ks in by_log.values():
        log = failures[ks[0]].replay.log
        for frame in log.frames(tuple(CAMERA_TOPICS)):
            for k in ks:
                if frame.t_ns <= failures[k].utterance.utterance.end_ns:
                    out[(k, frame.camera)] = frame
    return out


def record_worst(rec: rr.RecordingStream, failures: Sequence[RankedFailure]) -> None:
    """Log ``failures`` (ranked, worst first) into ``rec``, one step of ``failure`` each."""
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.send_recording_name(f"the {len(failures)} worst failures")
    rec.send_blueprint(worst_blueprint())
    classes = list(
        dict.fromkeys(
            c
            for f in failures
            for w in f.replay.utterances
            for c in (*_probs(w), w.true_response)
            if c is not None
        )
    )
    colors = log_rerun.class_colors(classes)
    _log_axes(rec)
    frames = _frames_at(failures)
    for k, f in enumerate(failures):
        rec.set_time(TIMELINE_FAILURE, sequence=f.rank)
        names = {p.id: p.name for p in f.replay.log.info.participants}
        u = f.utterance
        rec.log(
            ENTITY_CURRENT,
            rr.TextDocument(
                f"**Failure {f.rank}** of the {len(failures)} worst · {Path(f.log).name} at "
                f"{(u.utterance.end_ns - f.replay.log.start_ns) / 1e9:.1f} s\n\n" + card(u, names),
                media_type=rr.MediaType.MARKDOWN,
            ),
        )
        rec.log(
            ENTITY_TRANSCRIPT, rr.TextDocument(excerpt(f, names), media_type=rr.MediaType.MARKDOWN)
        )
        rec.log(
            ENTITY_RANKING, rr.TextDocument(ranking(failures, k), media_type=rr.MediaType.MARKDOWN)
        )
        _log_window(rec, f, classes, colors)
        for camera in CAMERA_TOPICS:
            frame = frames.get((k, camera))
            if frame is None:  # no frame before it (or no camera): nothing shown
                rec.log(ENTITY_CAMERAS[camera], rr.Clear(recursive=False))
                continue
            rec.log(
                ENTITY_CAMERAS[camera],
                rr.EncodedImage(contents=frame.data, media_type=f"image/{frame.format}"),
            )


__all__ = ["excerpt", "ranking", "record_worst"]
