"""The conversation: a state machine over intents, and the floor-yield response rule.

A session is a list of ``Turn``s. The robot takes a turn when it has a reason (an
open request, question, greeting or thanks to it; an engagement opening; a proactive
need; a casual reaction) and the humans have yielded the floor; an utterance's
response label is then whom the robot's next turn addresses if that turn follows it
directly, and nobody otherwise (docs/simulator.md, 'Response labels').
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mhri_replay.core.constants import ROBOT_ID, SCENARIO_CASUAL
from mhri_replay.recorders.synth.config import SimConfig
from mhri_replay.recorders.synth.phrases import phrase

# Intents said to the robot; the rest of the human intents are said to the partner.
TO_ROBOT = {
    "greet_robot",
    "request",
    "elaborate",
    "increment",
    "ack",
    "followup",
    "thanks",
    "bye_robot",
    "casual_question",
}
ABOUT_ROBOT = {"notice", "assess", "about_robot"}


@dataclass
class Turn:
    speaker: str
    listeners: tuple[str, ...]
    intent: str
    text: str = ""
    about_robot: bool = False
    held: bool = False  # the robot had a reason to answer, but a human went on
    cues: dict[str, bool] = field(default_factory=dict)

    @property
    def is_robot(self) -> bool:
        return self.speaker == ROBOT_ID

    @property
    def addressed_robot(self) -> bool:
        return ROBOT_ID in self.listeners


class _Builder:
    """Appends turns; knows the humans, their names and the config's cue rates."""

    def __init__(
        self,
        cfg: SimConfig,
        rng: np.random.Generator,
        humans: list[str],
        names: dict[str, str],
        question_marks: bool = False,
    ):
        self.cfg, self.rng, self.humans, self.names = cfg, rng, humans, names
        self.question_marks = question_marks  # a manual transcript: questions end in '?'
        self.turns: list[Turn] = []

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def pick(self, options: list[str]) -> str:
        return options[int(self.rng.integers(len(options)))]

    def partner(self, who: str) -> str | None:
        others = [h for h in self.humans if h != who]
        return self.pick(others) if others else None

    def human(
        self, speaker: str, intent: str, partner: str | None = None, hold: bool = False
    ) -> Turn:
        cfg = self.cfg
        to_robot = intent in TO_ROBOT or partner is None
        if to_robot:
            listeners: tuple[str, ...] = (ROBOT_ID,)
            if partner is not None and self.chance(cfg.multi_listener_human):
                listeners = (ROBOT_ID, partner)
        else:
            listeners = (partner,)
        partner_name = self.names.get(partner or "", "hey")
        text = phrase(
            intent,
            self.rng,
            partner_name=partner_name,
            to_robot=to_robot,
            addressing_p=cfg.addressing_words_robot if to_robot else cfg.addressing_words_other,
            hold=hold,
            hold_p=cfg.hold_marker,
            disfluency_p=cfg.disfluency,
            question_mark=self.question_marks,
        )
        turn = Turn(speaker, listeners, intent, text, about_robot=intent in ABOUT_ROBOT, held=hold)
        self.turns.append(turn)
        return turn

    def robot(self, intent: str, to: list[str]) -> Turn:
        text = phrase(intent, self.rng, question_mark=self.question_marks)
        turn = Turn(ROBOT_ID, tuple(sorted(to)), intent, text)
        self.turns.append(turn)
        return turn

    def robot_to(self, speaker: str, others: list[str] | None = None) -> list[str]:
        """Whom a robot answer addresses: the speaker, sometimes everyone who took part."""
        involved = sorted({speaker, *(others or [])})
        if len(involved) > 1 and self.chance(self.cfg.respond_to_both):
            return involved
        return [speaker]


def _opening(b: _Builder) -> None:
    cfg, humans = b.cfg, b.humans
    first = b.pick(humans)
    second = b.partner(first)
    if second is None or b.chance(cfg.robot_greets_first):
        b.robot("robot_greet", humans)
        b.human(first, "greet_robot")
        greeters = [first]
        if second is not None and b.chance(0.5):
            b.human(second, "greet_robot")
            greeters.append(second)
        if b.chance(cfg.offer_help):
            b.robot("robot_offer", b.robot_to(greeters[-1], greeters))
        return
    # The humans notice the robot and assess it between themselves.
    b.human(first, "notice", second)
    if b.chance(0.5):
        b.human(second, "notice", first)
        b.human(first, "assess", second)
        closer = first
    else:
        b.human(second, "assess", first)
        closer = second
    if b.chance(cfg.human_greets):
        greeter = b.pick(humans)
        b.human(greeter, "greet_robot")
        b.robot("robot_greet", b.robot_to(greeter, humans))
    else:
        # The exchange closes with both looking at the robot: it opens to everyone.
        b.robot("robot_greet", humans if b.chance(0.7) else [closer])


def _request_block(b: _Builder, first: bool) -> None:
    cfg = b.cfg
    requester = b.pick(b.humans)
    partner = b.partner(requester)
    held = b.chance(cfg.hold_rate_first if first else cfg.hold_rate)
    b.human(requester, "request", partner, hold=held)
    involved = [requester]
    if held:
        kind = b.pick(["elaborate", "side", "increment"] if partner else ["increment"])
        if kind == "elaborate":
            b.human(partner, "elaborate", requester)
            involved.append(partner)
            answer_to = partner if b.chance(0.6) else requester
        elif kind == "side":
            b.human(partner, "side_question", requester)
            b.human(requester, "side_answer", partner)
            answer_to = requester
        else:
            b.human(requester, "increment", partner)
            answer_to = requester
        b.robot("robot_answer", b.robot_to(answer_to, involved))
    else:
        b.robot("robot_answer", b.robot_to(requester, involved))
    if b.chance(cfg.ack):
        b.human(requester, "ack", partner)
        if b.chance(cfg.ack_reply):
            b.robot("robot_reply", b.robot_to(requester, b.humans))
    if partner is not None:
        lo, hi = cfg.discussion_turns
        speaker = b.pick([requester, partner])
        for _ in range(int(b.rng.integers(lo, hi + 1))):
            other = b.partner(speaker)
            intent = "about_robot" if b.chance(cfg.about_robot_share) else "discuss"
            b.human(speaker, intent, other)
            speaker = other
        if b.turns[-1].intent == "about_robot" and b.chance(cfg.casual_reaction):
            b.robot("robot_reaction", b.robot_to(b.turns[-1].speaker, b.humans))
        if b.chance(cfg.indirect_need):
            needer = b.pick(b.humans)
            b.human(needer, "indirect_need", b.partner(needer))
            if b.chance(cfg.indirect_takeup):
                b.robot("robot_takeup", b.robot_to(needer, b.humans))
                if b.chance(0.5):
                    b.human(needer, "ack", b.partner(needer))
    if b.chance(cfg.followup):
        asker = b.pick(b.humans)
        b.human(asker, "followup", b.partner(asker))
        b.robot("robot_answer", [asker])


def _casual_body(b: _Builder) -> None:
    cfg = b.cfg
    lo, hi = cfg.casual_questions
    for _ in range(int(b.rng.integers(lo, hi + 1))):
        asker = b.pick(b.humans)
        partner = b.partner(asker)
        b.human(asker, "casual_question", partner)
        b.robot("robot_casual", b.robot_to(asker, b.humans))
        if partner is not None and b.chance(0.6):
            b.human(partner, "about_robot", asker)
            if b.chance(cfg.casual_reaction):
                b.robot("robot_reaction", b.robot_to(partner, b.humans))
            elif b.chance(0.6):
                b.human(asker, "about_robot" if b.chance(0.5) else "discuss", partner)


def _closing(b: _Builder) -> None:
    thanker = b.pick(b.humans)
    partner = b.partner(thanker)
    b.human(thanker, "thanks" if b.chance(0.7) else "bye_robot", partner)
    if partner is not None and b.chance(b.cfg.closing_thanks_both):
        b.human(partner, "thanks", thanker)
        b.robot("robot_bye", b.humans)
    else:
        b.robot("robot_bye", b.robot_to(thanker, b.humans))
    if partner is not None and b.chance(0.6):
        b.human(partner, "lets_go", thanker)


def build_script(
    cfg: SimConfig,
    rng: np.random.Generator,
    scenario: str,
    humans: list[str],
    names: dict[str, str],
    min_turns: int = 0,
    question_marks: bool = False,
) -> list[Turn]:
    """The turns of one session, in order. ``min_turns`` asks for more request blocks
    (or casual questions) until the session has at least that many turns;
    ``question_marks`` ends questions in '?' (a manual transcript; no random draws)."""
    b = _Builder(cfg, rng, humans, names, question_marks)
    _opening(b)
    if scenario == SCENARIO_CASUAL:
        _casual_body(b)
        while len(b.turns) < min_turns:
            _casual_body(b)
    else:
        lo, hi = cfg.request_blocks
        for i in range(int(rng.integers(lo, hi + 1))):
            _request_block(b, first=i == 0)
        while len(b.turns) < min_turns:
            _request_block(b, first=False)
    _closing(b)
    _mark_holds(b.turns)
    return b.turns


def _mark_holds(turns: list[Turn]) -> None:
    """A turn to the robot that a human turn follows is held (the floor was not yielded)."""
    for i, t in enumerate(turns[:-1]):
        if not t.is_robot and t.addressed_robot and not turns[i + 1].is_robot:
            t.held = True


def response_label(turns: list[Turn], i: int) -> tuple[str, ...]:
    """The floor-yield rule: whom the robot's next turn addresses if it follows turn ``i``
    directly, else nobody. Robot turns are never labelled to respond."""
    if turns[i].is_robot or i + 1 >= len(turns) or not turns[i + 1].is_robot:
        return ()
    return tuple(p for p in turns[i + 1].listeners if p != ROBOT_ID)
