"""Corpus statistics beside the paper's (section IV-A and Table I)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from mhri_replay.core.constants import SCENARIO_CASUAL
from mhri_replay.core.vocabulary import GAZE_CATEGORIES, GAZE_CATEGORY_NAMES
from mhri_replay.engine.baselines import PAPER_GAZE_RULE, RuleAccuracy, gaze_rule_accuracy
from mhri_replay.logs.format import Annotation, Utterance

PAPER = {"sessions": 60, "minutes": 82.0, "utterances": 1111, "mean_utterance_s": 4.4,
         "casual_pct": 16.7, "multi_listener_pct": 10.0, "misaligned_pct": 17.0}


@dataclass(frozen=True)
class SessionSummary:
    duration_s: float
    scenario: str
    utterances: list[Utterance]
    annotations: dict[str, Annotation]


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
        ("mean utterance length", f"{st.mean_utterance_s:.2f} s", f"~{PAPER['mean_utterance_s']} s"),
        ("casual sessions", f"{st.casual_pct:.1f} %", f"{PAPER['casual_pct']} %"),
        ("multi-listener utterances", f"{st.multi_listener_pct:.1f} %", "~10 %"),
    ]
    for c in GAZE_CATEGORIES:
        rows.append((f"  {GAZE_CATEGORY_NAMES[c]} (human utt.)", f"{st.category_pct[c]:.1f} %", ""))
    rows += [
        ("misaligned (G != L)", f"{st.misaligned_pct:.1f} %", "15-20 %"),
        ("human utterances labelled respond", f"{st.respond_pct:.1f} %", ""),
        (f"gaze rule, G != L (n={st.rule.n_misaligned})", p(st.rule.misaligned),
         f"{PAPER_GAZE_RULE['misaligned']} %"),
        (f"gaze rule, G = L (n={st.rule.n_aligned})", p(st.rule.aligned),
         f"{PAPER_GAZE_RULE['aligned']} %"),
        (f"gaze rule, all (n={st.rule.n_all})", p(st.rule.all), f"{PAPER_GAZE_RULE['all']} %"),
    ]
    width = max(len(r[0]) for r in rows) + 2
    lines = [f"{'':{width}}{'this corpus':>14}{'paper':>12}"]
    lines += [f"{name:{width}}{ours:>14}{paper:>12}" for name, ours, paper in rows]
    lines.append("gaze rule 'all' is averaged over all scored (human) utterances, as in the "
                 "paper's 59.5 %.")
    return "\n".join(lines)
