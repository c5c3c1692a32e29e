"""Default blueprints: the layout a replay or a diff opens with, nothing to arrange by hand.

Replay, left to right: the two cameras (addressing arrows on the scene camera); the
current utterance's card over the class probabilities of the three decisions; the
t-SNE maps over the transcript and the failures.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb
import rerun.blueprint.archetypes as rrba
import rerun.blueprint.encodings as rrbe

from mhri_replay.core.constants import (
    ENTITY_AUDIO,
    ENTITY_CAMERAS,
    ENTITY_CURRENT,
    ENTITY_DISAGREEMENTS,
    ENTITY_FAILURES,
    ENTITY_LANES,
    ENTITY_LEGEND,
    ENTITY_MODELS,
    ENTITY_RANKING,
    ENTITY_SCORES,
    ENTITY_SPEECH,
    ENTITY_TRANSCRIPT,
    ENTITY_TRANSCRIPT_RECENT,
    ENTITY_TRUTH,
    ENTITY_TSNE,
    ENTITY_WINDOW,
    TIMELINE_FAILURE,
    TIMELINE_SESSION,
    TSNE_MAPS,
)

DECISIONS = (
    ("response", "Response decision"),
    ("speaker", "Active speaker"),
    ("listeners", "Listeners"),
)


def _cameras() -> rrb.Vertical:
    return rrb.Vertical(
        rrb.Spatial2DView(origin=ENTITY_CAMERAS["scene"], name="Scene camera"),
        rrb.Spatial2DView(origin=ENTITY_CAMERAS["robot_eye"], name="Robot eye"),
    )


# The plots' legends sit in their top-left corner over empty time: the time axis opens
# this share of the session before its start, so that no line runs under the legend.
LEGEND_ROOM = 0.45


def _time_axis(duration_s: float | None) -> rrb.TimeAxis | None:
    if not duration_s or duration_s <= 0:
        return None
    return rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rr.TimeRangeBoundary.absolute(seconds=-LEGEND_ROOM * duration_s),
            end=rr.TimeRangeBoundary.absolute(seconds=1.02 * duration_s),
        )
    )


def _scores(
    prefix: str = "", with_truth: bool = True, duration_s: float | None = None
) -> list[rrb.TimeSeriesView]:
    views = []
    for kind, title in DECISIONS:
        contents = [f"{prefix}{ENTITY_SCORES}/{kind}/**"]
        if with_truth:
            contents.append(f"{ENTITY_TRUTH}/{kind}/**")
        views.append(
            rrb.TimeSeriesView(
                origin="/",
                contents=contents,
                name=title,
                axis_y=rrb.ScalarAxis(range=(-0.05, 1.05)),
                axis_x=_time_axis(duration_s),
                plot_legend=rrb.PlotLegend("LeftTop"),
            )
        )
    return views


def _text_log(origin: str, name: str) -> rrb.TextLogView:
    """A text log of its bodies alone (each begins with its utterance id): the entity
    path, level and time columns would leave the text a third of the panel's width."""
    return rrb.TextLogView(
        origin=origin,
        name=name,
        columns=rrba.TextLogColumns(
            timeline_columns=[rrbe.TimelineColumn(TIMELINE_SESSION, visible=False)],
            text_log_columns=[rrbe.TextLogColumn("body")],
        ),
    )


def _transcript() -> list:
    """The transcript's tabs: its last lines wrapped to the panel (a text document), and
    the whole of it as a text log (rows as wide as their text)."""
    return [
        rrb.TextDocumentView(origin=ENTITY_TRANSCRIPT_RECENT, name="Transcript"),
        _text_log(ENTITY_TRANSCRIPT, "Full transcript"),
    ]


def _side_panels(several: bool) -> tuple[list, bool]:
    """The side panels and whether to collapse them: all collapsed for one session; for
    a file of several, the recordings list (the blueprint panel) open, so that every
    session is one click away."""
    if not several:
        return [], True
    return [rrb.BlueprintPanel(state="expanded"), rrb.SelectionPanel(state="collapsed")], False


def _fixed_ids(blueprint: rrb.Blueprint) -> rrb.Blueprint:
    """Every container and view given an id by its place in the layout instead of a
    random one, so that identical runs write identical blueprints (and files)."""
    k = 0

    def visit(part) -> None:
        nonlocal k
        k += 1
        part.id = uuid.uuid5(uuid.NAMESPACE_URL, f"mhri-replay/blueprint/{k}")
        if isinstance(part, rrb.Container):
            for child in part.contents:
                visit(child)

    if hasattr(blueprint, "root_container"):
        visit(blueprint.root_container)
    return blueprint


def replay_blueprint(
    has_truth: bool = True,
    has_tsne: bool = True,
    has_audio: bool = False,
    several: bool = False,
    duration_s: float | None = None,
) -> rrb.Blueprint:
    """At 1400x900 each view shows what it is for: the current utterance's card (the
    response first) over the decisions' probabilities, their legends over the empty time
    before the session's start (``duration_s``); the t-SNE maps over the transcript (the
    failures and the microphone in its tabs), each half the column's height; the voice
    activity under the cameras, over the whole session, with no legend over its trace."""
    right: list = []
    if has_tsne:
        right.append(
            rrb.Tabs(
                *[
                    rrb.Spatial2DView(origin=f"{ENTITY_TSNE}/{m}", name=f"t-SNE: {m}")
                    for m in TSNE_MAPS
                ]
            )
        )
    right.append(
        rrb.Tabs(
            *_transcript(),
            *([_text_log(ENTITY_FAILURES, "Failures")] if has_truth else []),
            *([rrb.AudioView(origin=ENTITY_AUDIO, name="Microphone")] if has_audio else []),
        )
    )
    left = _cameras()
    if has_audio:
        left = rrb.Vertical(
            *left.contents,
            rrb.TimeSeriesView(
                origin=ENTITY_SPEECH,
                name="Voice activity",
                axis_y=rrb.ScalarAxis(range=(-0.05, 1.05)),
                axis_x=_whole_session(duration_s),
                plot_legend=rrb.PlotLegend(visible=False),
            ),
            row_shares=[3, 3, 2],
        )
    middle = rrb.Vertical(
        rrb.TextDocumentView(origin=ENTITY_CURRENT, name="Current utterance"),
        rrb.Tabs(*_scores(with_truth=has_truth, duration_s=duration_s)),
        row_shares=[2, 3],
    )
    panels, collapse = _side_panels(several)
    return _fixed_ids(
        rrb.Blueprint(
            rrb.Horizontal(left, middle, rrb.Vertical(*right), column_shares=[3, 4, 4]),
            rrb.TimePanel(timeline=TIMELINE_SESSION, expanded=True),
            *panels,
            collapse_panels=collapse,
        )
    )


def _whole_session(duration_s: float | None) -> rrb.TimeAxis | None:
    if not duration_s or duration_s <= 0:
        return None
    return rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rr.TimeRangeBoundary.absolute(seconds=0.0),
            end=rr.TimeRangeBoundary.absolute(seconds=duration_s),
        )
    )


def diff_blueprint(
    model_names: Sequence[str], several: bool = False, duration_s: float | None = None
) -> rrb.Blueprint:
    """N methods in one picture: a lane a method under the annotated lane and over the lane
    of where they differ, on one time axis over the whole session (``duration_s``), each
    utterance's decision a mark in its class's colour; the colours once, below the lanes;
    each method's probabilities one tab away; the scene camera, each method's card, the
    disagreements and the transcript beside and below. ``several``: the file holds
    several sessions, listed in the open recordings panel."""
    axis = _whole_session(duration_s)
    lanes = rrb.StateTimelineView(origin=ENTITY_LANES, name="Response decisions", time_view=axis)
    probabilities = rrb.Vertical(
        *[
            rrb.TimeSeriesView(
                origin="/",
                name=f"{name}: response probabilities",
                contents=[
                    f"{ENTITY_MODELS}/{name}/{ENTITY_SCORES}/response/**",
                    f"{ENTITY_TRUTH}/response/**",
                ],
                axis_y=rrb.ScalarAxis(range=(-0.05, 1.05)),
                axis_x=axis,
                plot_legend=rrb.PlotLegend(visible=False),
            )
            for name in model_names
        ],
        name="Probabilities",
    )
    cards = rrb.Tabs(
        *[
            rrb.TextDocumentView(origin=f"{ENTITY_MODELS}/{name}/{ENTITY_CURRENT}", name=name)
            for name in model_names
        ]
    )
    panels, collapse = _side_panels(several)
    return _fixed_ids(
        rrb.Blueprint(
            rrb.Vertical(
                rrb.Horizontal(
                    rrb.Vertical(
                        rrb.Tabs(lanes, probabilities, active_tab=0),
                        rrb.TextDocumentView(origin=ENTITY_LEGEND, name="Classes"),
                        row_shares=[5, 1],
                    ),
                    rrb.Vertical(
                        rrb.Spatial2DView(origin=ENTITY_CAMERAS["scene"], name="Scene camera"),
                        cards,
                    ),
                    column_shares=[5, 2],
                ),
                rrb.Horizontal(
                    _text_log(ENTITY_DISAGREEMENTS, "Disagreements"), rrb.Tabs(*_transcript())
                ),
                row_shares=[3, 2],
            ),
            rrb.TimePanel(timeline=TIMELINE_SESSION, expanded=True),
            *panels,
            collapse_panels=collapse,
        )
    )


# The failures recording's window plot (``viz.worst``): seconds from the failure's decision
# across (WINDOW_X units a second), probability up (WINDOW_Y units from 0 to 1).
WINDOW_S = (-8.0, 1.0)
WINDOW_X, WINDOW_Y = 10.0, 40.0


def worst_blueprint() -> rrb.Blueprint:
    """The worst failures, one step of the ``failure`` timeline each: the cameras at the
    failure's decision; its card over the probabilities of its window; the transcript
    around it over the ranked list."""
    lo, hi = WINDOW_S
    window = rrb.Spatial2DView(
        origin=ENTITY_WINDOW,
        name="Response probabilities around it (rings: annotated)",
        visual_bounds=rrb.VisualBounds2D(
            x_range=(WINDOW_X * lo - 6, WINDOW_X * hi + 24),
            y_range=(-0.32 * WINDOW_Y, WINDOW_Y * 1.22),
        ),
    )
    return _fixed_ids(
        rrb.Blueprint(
            rrb.Horizontal(
                _cameras(),
                rrb.Vertical(
                    rrb.TextDocumentView(origin=ENTITY_CURRENT, name="Failure"),
                    window,
                    row_shares=[3, 2],
                ),
                rrb.Vertical(
                    rrb.TextDocumentView(origin=ENTITY_TRANSCRIPT, name="Transcript around it"),
                    rrb.TextDocumentView(origin=ENTITY_RANKING, name="Failures, ranked"),
                ),
                column_shares=[3, 4, 4],
            ),
            rrb.TimePanel(timeline=TIMELINE_FAILURE, expanded=True, play_state="paused"),
            collapse_panels=True,
        )
    )
