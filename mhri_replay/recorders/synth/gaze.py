"""The gaze model: dominant gaze targets, in-utterance glances, listeners' gaze, mouths.

Each human utterance has one dominant gaze target (its annotation); its category is
Consistency when that target is a listener, Speak w/o Look when it is nobody, and
Look w/o Speak otherwise. The timelines this module returns drive the renderer: who
looks where at each instant (a gaze shift then takes 150-300 ms), whose mouth moves,
and when the robot's light flashes. Only the pixels carry these; the gaze if-then rule
sees only the dominant target.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mhri_replay.core.constants import ROBOT_ID
from mhri_replay.core.vocabulary import (
    GAZE_NONE,
)
from mhri_replay.recorders.synth.config import SimConfig
from mhri_replay.recorders.synth.conversation import Turn


@dataclass(frozen=True)
class GazeSegment:
    t0: float  # seconds from the session start
    target: str  # participant id or "none"
    alt: str = GAZE_NONE  # head-pose confusion: the yaw is turned ``blend`` toward ``alt``
    blend: float = 0.0


@dataclass(frozen=True)
class MouthEvent:
    who: str
    t0: float
    t1: float
    hz: float  # open-close rate; 0 for the small steady pre-speech opening
    phase: float


@dataclass
class Timelines:
    gaze: dict[str, list[GazeSegment]] = field(default_factory=dict)  # robot included
    mouths: list[MouthEvent] = field(default_factory=list)  # robot's = its light


def dominant_target(turn: Turn, cfg: SimConfig, rng: np.random.Generator) -> str:
    """The annotated gaze target of a human turn (docs/simulator.md, 'Gaze')."""
    partner = next((p for p in turn.listeners if p != ROBOT_ID), None)
    r = rng.random()
    if turn.addressed_robot:
        if r < cfg.gaze_to_robot_when_addressed:
            return ROBOT_ID
        if partner is None or rng.random() < cfg.gaze_none_when_addressed:
            return GAZE_NONE
        return partner
    if turn.about_robot:
        to_partner, to_robot = cfg.gaze_about_robot
        if r < to_partner:
            return partner or GAZE_NONE
        return ROBOT_ID if r < to_partner + to_robot else GAZE_NONE
    if r < cfg.gaze_partner_other:
        return partner or GAZE_NONE
    return GAZE_NONE if rng.random() < 0.6 else ROBOT_ID


def _addressee(turn: Turn) -> str:
    return ROBOT_ID if turn.addressed_robot else turn.listeners[0]


def plan_timelines(
    turns: list[Turn],
    times: list[tuple[float, float]],
    targets: list[str],
    humans: list[str],
    cfg: SimConfig,
    rng: np.random.Generator,
) -> Timelines:
    """Gaze segments of every participant and the mouth events, for rendering."""
    tl = Timelines(gaze={p: [GazeSegment(0.0, ROBOT_ID)] for p in humans})
    tl.gaze[ROBOT_ID] = [GazeSegment(0.0, GAZE_NONE)]
    for i, (turn, (t0, t1), target) in enumerate(zip(turns, times, targets, strict=True)):
        dur = t1 - t0
        nxt = turns[i + 1] if i + 1 < len(turns) else None
        # --- the speaker --------------------------------------------------------------
        if turn.is_robot:
            humans_to = [p for p in turn.listeners if p != ROBOT_ID]
            tl.gaze[ROBOT_ID].append(
                GazeSegment(t0, humans_to[0] if len(humans_to) == 1 else GAZE_NONE)
            )
        else:
            segs = tl.gaze[turn.speaker]
            start = t0
            if dur > 3.0 and rng.random() < cfg.look_away_start:
                segs.append(GazeSegment(t0, GAZE_NONE))
                start = t0 + float(rng.uniform(0.4, 1.0))
            alt, blend = GAZE_NONE, 0.0
            if rng.random() < cfg.head_pose_confusion:
                options = [
                    p for p in [ROBOT_ID, GAZE_NONE, *humans] if p not in (target, turn.speaker)
                ]
                alt, blend = options[int(rng.integers(len(options)))], 0.5
            segs.append(GazeSegment(start, target, alt, blend))
            addressee = _addressee(turn)
            if target != addressee and dur > 1.0 and rng.random() < cfg.end_glance:
                segs.append(GazeSegment(t1 - 0.5, addressee))
            # The robot turns its head to a human who speaks.
            tl.gaze[ROBOT_ID].append(GazeSegment(t0 + float(rng.uniform(0.2, 0.5)), turn.speaker))
        tl.mouths.append(
            MouthEvent(
                turn.speaker,
                t0,
                t1,
                float(rng.uniform(*cfg.mouth_hz)),
                float(rng.uniform(0, 2 * np.pi)),
            )
        )
        # --- the other humans ---------------------------------------------------------------
        for h in humans:
            if h == turn.speaker:
                continue
            react = t0 + float(rng.uniform(0.15, 0.5))
            if rng.random() < cfg.listener_at_speaker:
                look = turn.speaker
            else:
                options = [p for p in [ROBOT_ID, GAZE_NONE, *humans] if p not in (h, turn.speaker)]
                look = options[int(rng.integers(len(options)))]
            tl.gaze[h].append(GazeSegment(react, look))
            if (
                nxt is not None
                and h not in turn.listeners
                and nxt.speaker != h
                and dur > 1.2
                and rng.random() < cfg.anticipate_next
            ):
                tl.gaze[h].append(GazeSegment(t1 - 0.6, nxt.speaker))
            # A small mouth opening just before speaking (or, rarely, without speaking).
            about_to_speak = nxt is not None and nxt.speaker == h and not turn.is_robot
            hit = cfg.pre_speech_hit if about_to_speak else cfg.pre_speech_false_alarm
            if rng.random() < hit:
                tl.mouths.append(MouthEvent(h, max(t0, t1 - 0.5), t1 + 0.1, 0.0, 0.0))
    for segs in tl.gaze.values():
        segs.sort(key=lambda s: s.t0)
    tl.mouths.sort(key=lambda m: m.t0)
    return tl
