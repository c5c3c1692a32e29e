"""Corpus statistics beside the paper's (section IV-A and Table I), and the conversation
beside the real mpgt dialogues' (tests/data/real/mpgt: who answers what)."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

from mhri_replay.core.constants import ROBOT_ID, SCENARIO_CASUAL
from mhri_replay.core.vocabulary import GAZE_CATEGORIES, GAZE_CATEGORY_NAMES
from mhri_replay.engine.baselines import PAPER_GAZE_RULE, RuleAccuracy, gaze_rule_accuracy
from mhri_replay.logs.format import Annotation, Utterance

PAPER = {
    "sessions": 60,
    "minutes": 82.0,
    "utterances": 1111,
    "mean_utterance_s": 4.4,
    "casual_pct": 16.7,
    "multi_listener_pct": 10.0,
    "misaligned_pct": 17.0,
}


@dataclass(frozen=True)
class SessionSummary:
    duration_s: float
    scenario: str
    utterances: list[Utterance]
    annotations: dict[str, Annotation]
    robot_words: frozenset[str] = field(default=frozenset({"robot", "sota"}))
    """The words that name the robot (the simulator's robot is Sota)."""
    robot_id: str = ROBOT_ID


@dataclass(frozen=True)
class CorpusStats:
    sessions: int
    minutes: float  # recorded
    speech_minutes: float  # sum of utterance lengths
    utterances: int
    mean_utterance_s: float
    casual_pct: float
    multi_listener_pct: float
    category_pct: dict[str, float]  # over human utterances
    misaligned_pct: float
    respond_pct: float  # human utterances labelled "respond"
    rule: RuleAccuracy


def corpus_stats(sessions: Iterable[SessionSummary]) -> CorpusStats:
    sessions = list(sessions)
    utts = [u for s in sessions for u in s.utterances]
    anns = [s.annotations[u.id] for s in sessions for u in s.utterances if u.id in s.annotations]
    human = [a for a in anns if a.gaze_category is not None]
    cats = Counter(a.gaze_category for a in human)

    def pct(n: int, d: int) -> float:
        return 100.0 * n / d if d else 0.0

    return CorpusStats(
        sessions=len(sessions),
        minutes=sum(s.duration_s for s in sessions) / 60.0,
        speech_minutes=sum(u.duration_s for u in utts) / 60.0,
        utterances=len(utts),
        mean_utterance_s=sum(u.duration_s for u in utts) / len(utts) if utts else 0.0,
        casual_pct=pct(sum(s.scenario == SCENARIO_CASUAL for s in sessions), len(sessions)),
        multi_listener_pct=pct(sum(len(a.listeners) > 1 for a in anns), len(anns)),
        category_pct={c: pct(cats[c], len(human)) for c in GAZE_CATEGORIES},
        misaligned_pct=pct(len(human) - cats[GAZE_CATEGORIES[0]], len(human)),
        respond_pct=pct(sum(a.respond for a in human), len(human)),
        rule=gaze_rule_accuracy(anns),
    )


def format_stats(st: CorpusStats) -> str:
    """A table of the corpus beside the paper's figures."""

    def p(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f} %"

    rows = [
        ("sessions", f"{st.sessions}", f"{PAPER['sessions']}"),
        ("minutes of speech", f"{st.speech_minutes:.1f}", f"~{PAPER['minutes']:.0f}"),
        ("minutes recorded", f"{st.minutes:.1f}", ""),
        ("utterances", f"{st.utterances}", f"~{PAPER['utterances']:,}"),
        ("utterances a session", f"{st.utterances / max(1, st.sessions):.1f}", "~18.5"),
        (
            "mean utterance length",
            f"{st.mean_utterance_s:.2f} s",
            f"~{PAPER['mean_utterance_s']} s",
        ),
        ("casual sessions", f"{st.casual_pct:.1f} %", f"{PAPER['casual_pct']} %"),
        ("multi-listener utterances", f"{st.multi_listener_pct:.1f} %", "~10 %"),
    ]
    for c in GAZE_CATEGORIES:
        rows.append((f"  {GAZE_CATEGORY_NAMES[c]} (human utt.)", f"{st.category_pct[c]:.1f} %", ""))
    rows += [
        ("misaligned (G != L)", f"{st.misaligned_pct:.1f} %", "15-20 %"),
        ("human utterances labelled respond", f"{st.respond_pct:.1f} %", ""),
        (
            f"gaze rule, G != L (n={st.rule.n_misaligned})",
            p(st.rule.misaligned),
            f"{PAPER_GAZE_RULE['misaligned']} %",
        ),
        (
            f"gaze rule, G = L (n={st.rule.n_aligned})",
            p(st.rule.aligned),
            f"{PAPER_GAZE_RULE['aligned']} %",
        ),
        (f"gaze rule, all (n={st.rule.n_all})", p(st.rule.all), f"{PAPER_GAZE_RULE['all']} %"),
    ]
    width = max(len(r[0]) for r in rows) + 2
    lines = [f"{'':{width}}{'this corpus':>14}{'paper':>12}"]
    lines += [f"{name:{width}}{ours:>14}{paper:>12}" for name, ours, paper in rows]
    lines.append(
        "gaze rule 'all' is averaged over all scored (human) utterances, as in the paper's 59.5 %."
    )
    return "\n".join(lines)


# -- the conversation: what the robot answers ------------------------------------------------

_WORD = re.compile(r"[a-z0-9']+|\?")


@dataclass(frozen=True)
class ConversationStats:
    """Over the human turns with a response label; percentages, None where no turn counts.
    The response label of both corpora is whether the robot takes the next turn."""

    human_turns: int
    questions_pct: float | None  # human turns ending with '?' (manual transcripts only)
    question_answered_pct: float | None  # of those, answered
    thanks_pct: float | None  # human turns that thank ("thank you", "thanks")
    thanks_answered_pct: float | None
    names_robot_pct: float | None  # human turns that name the robot
    names_robot_answered_pct: float | None
    answered_pct: float | None  # all human turns answered
    human_to_human_pct: float | None  # human turns another human's turn follows
    after_robot_pct: float | None  # human turns right after the robot's
    mean_turns_since_robot: float | None  # human turns since the robot last spoke, this one
    # included (1: right after it), over the turns after its first


def conversation_stats(sessions: Iterable[SessionSummary]) -> ConversationStats:
    rows = []  # (answered, ends '?', thanks, names robot, next is human, turns since robot)
    for s in sessions:
        since = None
        utts = s.utterances
        for i, u in enumerate(utts):
            if u.speaker == s.robot_id:
                since = 0
                continue
            since = None if since is None else since + 1
            ann = s.annotations.get(u.id)
            if ann is None:
                continue
            words = _WORD.findall(u.text.casefold())
            nxt = utts[i + 1].speaker if i + 1 < len(utts) else None
            rows.append(
                (
                    ann.respond,
                    bool(words) and words[-1] == "?",
                    any(w.startswith("thank") for w in words),
                    any(w in s.robot_words for w in words),
                    nxt is not None and nxt != s.robot_id,
                    since,
                )
            )

    def pct(flags: list[bool]) -> float | None:
        return 100.0 * sum(flags) / len(flags) if flags else None

    def answered(k: int) -> float | None:
        return pct([r[0] for r in rows if r[k]])

    since = [r[5] for r in rows if r[5] is not None]
    return ConversationStats(
        human_turns=len(rows),
        questions_pct=pct([r[1] for r in rows]),
        question_answered_pct=answered(1),
        thanks_pct=pct([r[2] for r in rows]),
        thanks_answered_pct=answered(2),
        names_robot_pct=pct([r[3] for r in rows]),
        names_robot_answered_pct=answered(3),
        answered_pct=pct([r[0] for r in rows]),
        human_to_human_pct=pct([r[4] for r in rows]),
        after_robot_pct=pct([v == 1 for v in since]),
        mean_turns_since_robot=sum(since) / len(since) if since else None,
    )


# The 29 real mpgt dialogues (tests/data/real/mpgt, MIT), imported as
# bench/bench_real_dialogues.py imports them (the response: whether ARI speaks next);
# tests/recorders/test_synth.py recomputes these from the files.
MPGT_CONVERSATION = ConversationStats(
    human_turns=489,
    questions_pct=44.6,
    question_answered_pct=71.1,
    thanks_pct=11.5,
    thanks_answered_pct=51.8,
    names_robot_pct=4.7,
    names_robot_answered_pct=73.9,
    answered_pct=49.7,
    human_to_human_pct=47.6,
    after_robot_pct=54.1,
    mean_turns_since_robot=2.27,
)


def format_conversation(
    st: ConversationStats,
    real: ConversationStats = MPGT_CONVERSATION,
) -> str:
    """The simulated conversation beside the real dialogues' (the paper gives none of these)."""

    def p(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f} %"

    def n(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    rows = [
        ("human turns", str(st.human_turns), str(real.human_turns)),
        ("ending with '?'", p(st.questions_pct), p(real.questions_pct)),
        ("  of those answered", p(st.question_answered_pct), p(real.question_answered_pct)),
        ("thanking", p(st.thanks_pct), p(real.thanks_pct)),
        ("  of those answered", p(st.thanks_answered_pct), p(real.thanks_answered_pct)),
        ("naming the robot", p(st.names_robot_pct), p(real.names_robot_pct)),
        ("  of those answered", p(st.names_robot_answered_pct), p(real.names_robot_answered_pct)),
        ("answered (all)", p(st.answered_pct), p(real.answered_pct)),
        (
            "human-to-human (a human speaks next)",
            p(st.human_to_human_pct),
            p(real.human_to_human_pct),
        ),
        ("right after the robot's turn", p(st.after_robot_pct), p(real.after_robot_pct)),
        (
            "mean human turns since the robot spoke",
            n(st.mean_turns_since_robot),
            n(real.mean_turns_since_robot),
        ),
    ]
    width = max(len(r[0]) for r in rows) + 2
    lines = [f"{'conversation (human turns)':{width}}{'this corpus':>14}{'mpgt (real)':>14}"]
    lines += [f"{name:{width}}{ours:>14}{theirs:>14}" for name, ours, theirs in rows]
    lines.append(
        "'?' is counted on manual transcripts only (ASR output has none); mpgt: the "
        "29 real dialogues of tests/data/real/mpgt."
    )
    return "\n".join(lines)
