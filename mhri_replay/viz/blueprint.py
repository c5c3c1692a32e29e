"""Default blueprints: the layout a replay or a diff opens with, nothing to arrange by hand.

Replay, left to right: the two cameras (addressing arrows on the scene camera); the
current utterance's card over the class probabilities of the three decisions; the
t-SNE maps over the transcript and the failures.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from mhri_replay.core.constants import (
    ENTITY_AUDIO,
    ENTITY_CAMERAS,
    ENTITY_CURRENT,
    ENTITY_DISAGREEMENTS,
    ENTITY_FAILURES,
    ENTITY_MODELS,
    ENTITY_SCORES,
    ENTITY_SPEECH,
    ENTITY_TRANSCRIPT,
    ENTITY_TRUTH,
    ENTITY_TSNE,
    TIMELINE_SESSION,
    TSNE_MAPS,
)

DECISIONS = (("response", "Response decision"), ("speaker", "Active speaker"),
             ("listeners", "Listeners"))


def _cameras() -> rrb.Vertical:
    return rrb.Vertical(
        rrb.Spatial2DView(origin=ENTITY_CAMERAS["scene"], name="Scene camera"),
        rrb.Spatial2DView(origin=ENTITY_CAMERAS["robot_eye"], name="Robot eye"),
    )


def _scores(prefix: str = "", with_truth: bool = True) -> list[rrb.TimeSeriesView]:
    views = []
    for kind, title in DECISIONS:
        contents = [f"{prefix}{ENTITY_SCORES}/{kind}/**"]
        if with_truth:
            contents.append(f"{ENTITY_TRUTH}/{kind}/**")
        views.append(rrb.TimeSeriesView(origin="/", contents=contents, name=title,
                                        axis_y=rrb.ScalarAxis(range=(-0.05, 1.05))))
    return views


def _side_panels(several: bool) -> tuple[list, bool]:
    """The side panels and whether to collapse them: all collapsed for one session; for
    a file of several, the recordings list (the blueprint panel) open, so that every
    session is one click away."""
    if not several:
        return [], True
    return [rrb.BlueprintPanel(state="expanded"), rrb.SelectionPanel(state="collapsed")], False


def replay_blueprint(has_truth: bool = True, has_tsne: bool = True,
                     has_audio: bool = False, several: bool = False) -> rrb.Blueprint:
    right: list = []
    if has_tsne:
        right.append(rrb.Tabs(*[rrb.Spatial2DView(origin=f"{ENTITY_TSNE}/{m}",
                                                  name=f"t-SNE: {m}")
                                for m in TSNE_MAPS]))
    right.append(rrb.Tabs(
        rrb.TextLogView(origin=ENTITY_TRANSCRIPT, name="Transcript"),
        *([rrb.TextLogView(origin=ENTITY_FAILURES, name="Failures")] if has_truth else []),
    ))
    if has_audio:
        right.append(rrb.AudioView(origin=ENTITY_AUDIO, name="Microphone"))
        right.append(rrb.TimeSeriesView(origin=ENTITY_SPEECH, name="Voice activity",
                                        axis_y=rrb.ScalarAxis(range=(-0.05, 1.05))))
    middle = rrb.Vertical(
        rrb.TextDocumentView(origin=ENTITY_CURRENT, name="Current utterance"),
        rrb.Tabs(*_scores(with_truth=has_truth)),
        row_shares=[1, 2],
    )
    panels, collapse = _side_panels(several)
    return rrb.Blueprint(
        rrb.Horizontal(_cameras(), middle, rrb.Vertical(*right), column_shares=[2, 2, 2]),
        rrb.TimePanel(timeline=TIMELINE_SESSION, expanded=True),
        *panels,
        collapse_panels=collapse,
    )


def diff_blueprint(model_names: Sequence[str], several: bool = False) -> rrb.Blueprint:
    """Both models side by side: each one's card and response probabilities, the
    disagreements and the transcript below; ``several``: the file holds several
    sessions, listed in the open recordings panel."""
    columns = [
        rrb.Vertical(
            rrb.TextDocumentView(origin=f"{ENTITY_MODELS}/{name}/{ENTITY_CURRENT}", name=name),
            _scores(prefix=f"{ENTITY_MODELS}/{name}/")[0],
        )
        for name in model_names
    ]
    panels, collapse = _side_panels(several)
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(rrb.Spatial2DView(origin=ENTITY_CAMERAS["scene"], name="Scene camera"),
                           *columns),
            rrb.Horizontal(rrb.TextLogView(origin=ENTITY_DISAGREEMENTS, name="Disagreements"),
                           rrb.TextLogView(origin=ENTITY_TRANSCRIPT, name="Transcript")),
            row_shares=[3, 1],
        ),
        rrb.TimePanel(timeline=TIMELINE_SESSION, expanded=True),
        *panels,
        collapse_panels=collapse,
    )
