"""One simulated session: layout, script, timing, gaze, labels; then frames into a log.

``simulate_session`` decides everything a session holds (the labels need no
rendering, so corpus statistics are cheap); ``write_session`` renders the frames of
both cameras and streams them, with the transcript and the annotations, into a
``SessionWriter`` in log-time order. A session's randomness depends only on the
config's seed and the session index, so the same seed gives byte-identical files.
"""

from __future__ import annotations

import datetime as dt
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from mhri_replay.core.constants import (
    CAMERA_TOPICS,
    ROBOT_ID,
    ROLE_HUMAN,
    ROLE_ROBOT,
    SCENARIO_CASUAL,
    SCENARIO_TASK,
    SOURCE_MANUAL,
    SOURCE_SIMULATED,
)
from mhri_replay.core.vocabulary import GAZE_NONE, gaze_category
from mhri_replay.inputs.microphone import SPEECH_RATE
from mhri_replay.logs.format import Annotation, Camera, Participant, SessionInfo, Utterance
from mhri_replay.logs.writer import SessionWriter
from mhri_replay.recorders.synth.asr import corrupt, session_wer
from mhri_replay.recorders.synth.config import SimConfig
from mhri_replay.recorders.synth.conversation import Turn, build_script, response_label
from mhri_replay.recorders.synth.face_topics import simulated_faces
from mhri_replay.recorders.synth.gaze import Timelines, dominant_target, plan_timelines
from mhri_replay.recorders.synth.microphone import SpeechPool, blocks, mic_track
from mhri_replay.recorders.synth.phrases import BANKS
from mhri_replay.recorders.synth.render import Person, Renderer, make_cameras

HUMAN_IDS = ("A", "B", "C", "D")
NAMES = {"A": "ken", "B": "mari", "C": "sho", "D": "yui"}
EPOCH = dt.datetime(2025, 1, 1, tzinfo=dt.timezone.utc)
LEAD_S = 0.5  # video before the first and after the last utterance
SKIN = ((150, 180, 220), (120, 155, 200), (95, 125, 170), (165, 195, 230))
HAIR = ((30, 30, 35), (40, 60, 90), (25, 25, 25), (60, 90, 130))
SHIRT = ((170, 90, 40), (50, 60, 170), (60, 140, 60), (140, 60, 140))
# The words an ASR substitution draws from, lower case as a recogniser writes them.
VOCABULARY = sorted(
    {w.lower() for bank in BANKS.values() for t in bank for w in t.split() if "{" not in w}
)


@dataclass
class SimSession:
    """Everything one simulated session holds, before rendering."""

    index: int
    info: SessionInfo
    turns: list[Turn]
    utterances: list[Utterance]
    annotations: dict[str, Annotation]
    people: dict[str, Person]
    timelines: Timelines
    duration_s: float
    epoch_ns: int

    @property
    def n_frames(self) -> int:
        return int(self.duration_s * self.info.cameras[0].fps) + 1


def session_rngs(seed: int, index: int) -> list[np.random.Generator]:
    """Independent streams for the script, the gaze, the ASR, the rendering and the faces
    topics, so a change of rendering knobs leaves the labels as they were (and the faces
    topics leave the frames as they were)."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence([seed, index]).spawn(5)]


def corpus_scenarios(cfg: SimConfig, n_sessions: int) -> list[str]:
    """Which sessions are casual: exactly round(share * n), placed by the seed."""
    n_casual = int(round(cfg.casual_share * n_sessions))
    order = np.random.default_rng([cfg.seed, 999_983]).permutation(n_sessions)
    casual = set(order[:n_casual].tolist())
    return [SCENARIO_CASUAL if i in casual else SCENARIO_TASK for i in range(n_sessions)]


def session_extras(cfg: SimConfig, index: int) -> tuple[int, bool]:
    """The session's number of humans and whether its transcript is manual. Drawn from a
    stream of their own, and only when asked for, so that the default corpus is the same
    bytes as before these knobs existed."""
    if not cfg.humans_max and not cfg.manual_transcripts:
        return cfg.humans, False
    rng = np.random.default_rng([cfg.seed, index, 7_919])
    n = int(rng.integers(cfg.humans, max(cfg.humans, cfg.humans_max) + 1))
    return n, bool(rng.random() < cfg.manual_transcripts)


def _layout(cfg: SimConfig, rng: np.random.Generator, n: int) -> dict[str, Person]:
    lo, hi = cfg.human_bearing
    if n == 1:
        bearings = [float(rng.uniform(-10, 10))]
    else:
        # Two humans at +-25-40 deg; more spread over that arc, in jittered slots.
        spread = float(rng.uniform(lo, hi))
        bearings = list(np.linspace(spread, -spread, n) + rng.uniform(-3, 3, n))
    people = {
        ROBOT_ID: Person(
            ROBOT_ID,
            np.array([0.0, 0.0, cfg.robot_height - 0.15]),
            (235, 235, 240),
            (50, 45, 45),
            (235, 235, 240),
        )
    }
    for i, b in enumerate(bearings):
        d = float(rng.uniform(*cfg.human_distance))
        a = np.deg2rad(b)
        z = float(rng.uniform(*cfg.human_height))
        people[HUMAN_IDS[i]] = Person(
            HUMAN_IDS[i], np.array([d * np.cos(a), d * np.sin(a), z]), SKIN[i], HAIR[i], SHIRT[i]
        )
    return people


def _schedule(
    turns: list[Turn], cfg: SimConfig, rng: np.random.Generator
) -> tuple[list[tuple[float, float]], list[bool]]:
    """Start and end (s) of each turn, and whether it overlaps the previous one."""
    times: list[tuple[float, float]] = []
    overlaps: list[bool] = []
    t_end = LEAD_S
    for i, turn in enumerate(turns):
        if turn.is_robot:
            dur = float(rng.uniform(*cfg.robot_turn_s))
        else:
            dur = float(
                np.clip(
                    rng.lognormal(np.log(cfg.utterance_median_s), cfg.utterance_sigma), 0.8, 12.0
                )
            )
        overlap = False
        if i == 0:
            start = LEAD_S
        elif turn.is_robot:
            start = t_end + float(rng.uniform(*cfg.robot_latency_s))
        elif turns[i - 1].is_robot:
            start = t_end + float(rng.uniform(0.3, 0.8))
        elif rng.random() < cfg.overlap_share:
            start = max(times[-1][0] + 0.5, t_end - float(rng.uniform(0.1, 0.4)))
            overlap = start < t_end
        else:
            start = t_end + float(np.clip(rng.normal(cfg.human_gap_s, 0.08), 0.05, 0.6))
        times.append((start, start + dur))
        overlaps.append(overlap)
        t_end = max(t_end, start + dur)
    return times, overlaps


def _noisy_label(
    truth: tuple[str, ...], speaker: str, humans: list[str], rng: np.random.Generator
) -> tuple[str, ...]:
    """An annotator's slip: another plausible response label than the true one."""
    options = [(), (speaker,), tuple(sorted(humans))]
    options = [o for o in dict.fromkeys(options) if o != truth]
    return options[int(rng.integers(len(options)))]


def simulate_session(
    cfg: SimConfig, index: int, scenario: str = SCENARIO_TASK, min_turns: int = 0
) -> SimSession:
    """Decide one session: who is where, what is said when, where everyone looks."""
    r_script, r_gaze, r_asr, r_scene, _ = session_rngs(cfg.seed, index)
    n_humans, manual = session_extras(cfg, index)
    people = _layout(cfg, r_scene, n_humans)
    humans = [p for p in people if p != ROBOT_ID]
    turns = build_script(cfg, r_script, scenario, humans, NAMES, min_turns, manual)
    times, overlaps = _schedule(turns, cfg, r_script)
    targets = [GAZE_NONE if t.is_robot else dominant_target(t, cfg, r_gaze) for t in turns]
    timelines = plan_timelines(turns, times, targets, humans, cfg, r_gaze)
    for i, t in enumerate(turns):
        if t.is_robot:
            humans_to = [p for p in t.listeners if p != ROBOT_ID]
            targets[i] = humans_to[0] if len(humans_to) == 1 else GAZE_NONE

    epoch_ns = int((EPOCH + dt.timedelta(hours=index)).timestamp()) * 1_000_000_000
    wer = session_wer(cfg.word_error_rate, cfg.wer_spread, r_asr)
    far = max(humans, key=lambda h: float(np.linalg.norm(people[h].head[:2])))
    utterances, annotations = [], {}
    for i, (turn, (t0, t1)) in enumerate(zip(turns, times, strict=True)):
        uid = f"u{i:03d}"
        if turn.is_robot:
            text, confidence = " ".join(w.lower() for w in turn.text.split()), 1.0
        else:
            rate = (
                wer
                + cfg.wer_overlap_extra * overlaps[i]
                + cfg.wer_far_extra * (turn.speaker == far and len(humans) > 1)
            )
            text, err = corrupt(turn.text, min(rate, 0.9), VOCABULARY, r_asr)
            confidence = float(np.clip(1.0 - err + r_asr.normal(0, 0.05), 0.05, 1.0))
        if manual:  # the words as said; the ASR draws above still run, keeping the streams
            text, confidence = turn.text, 1.0
        start_ns, end_ns = epoch_ns + int(round(t0 * 1e9)), epoch_ns + int(round(t1 * 1e9))
        utterances.append(
            Utterance(
                uid,
                start_ns,
                end_ns,
                turn.speaker,
                text,
                SOURCE_MANUAL if manual else SOURCE_SIMULATED,
                round(confidence, 3),
            )
        )
        truth = response_label(turns, i)
        label, slipped = truth, False
        if not turn.is_robot and r_asr.random() < cfg.label_noise:
            label, slipped = _noisy_label(truth, turn.speaker, humans, r_asr), True
        annotations[uid] = Annotation(
            uid,
            turn.speaker,
            turn.listeners,
            targets[i],
            None if turn.is_robot else gaze_category(targets[i], turn.listeners),
            bool(label),
            label,
            extra={
                "intent": turn.intent,
                "addressed_robot": turn.addressed_robot,
                "about_robot": turn.about_robot,
                "held": turn.held,
                "overlap": overlaps[i],
                "true_respond_to": list(truth),
                "label_noise": slipped,
                "clean_text": turn.text,
            },
        )
    duration = max(t1 for _, t1 in times) + LEAD_S
    info = _session_info(cfg, index, scenario, people, epoch_ns, wer)
    return SimSession(
        index, info, turns, utterances, annotations, people, timelines, duration, epoch_ns
    )


def _session_info(
    cfg: SimConfig, index: int, scenario: str, people: dict[str, Person], epoch_ns: int, wer: float
) -> SessionInfo:
    participants = tuple(
        Participant(
            pid,
            ROLE_ROBOT if pid == ROBOT_ID else ROLE_HUMAN,
            "Sota" if pid == ROBOT_ID else NAMES[pid].capitalize(),
            tuple(round(float(v), 3) for v in p.head),
        )
        for pid, p in people.items()
    )
    descriptions = {
        "scene": "whole scene, about 3.5 m away and 2.2 m high, behind the robot",
        "robot_eye": "the robot's eye level, facing the humans",
    }
    cameras = tuple(
        Camera(
            c.name,
            CAMERA_TOPICS[c.name],
            c.width,
            c.height,
            cfg.fps,
            descriptions[c.name],
            round(c.fx, 3),
            round(c.fy, 3),
            c.cx,
            c.cy,
            tuple(round(float(v), 3) for v in c.position),
            tuple(round(float(v), 3) for v in c.look_at),
        )
        for c in make_cameras(cfg).values()
    )
    created = dt.datetime.fromtimestamp(epoch_ns / 1e9, dt.timezone.utc).isoformat()
    return SessionInfo(
        f"synth-s{cfg.seed}-{index:03d}",
        scenario,
        participants,
        cameras,
        source=SOURCE_SIMULATED,
        created=created,
        extra={
            "seed": cfg.seed,
            "session_index": index,
            "word_error_rate": round(wer, 4),
            "sim_config": asdict(cfg),
        },
    )


# The session metadata's "faces" entry, as the faces pass writes one.
FACES_INFO = {"detector": "simulated from the 3-D heads (recorders/synth/face_topics.py)"}


def write_session(
    sim: SimSession, cfg: SimConfig, path: str | os.PathLike, mic: SpeechPool | None = None
) -> dict[str, int]:
    """Render and write one session, with a microphone when ``mic`` gives the voices
    (``microphone.py``); returns the frames written per camera."""
    rngs = session_rngs(cfg.seed, sim.index)
    renderer = Renderer(cfg, sim.people, sim.timelines, sim.n_frames, rngs[3])
    faces = simulated_faces(renderer, sim.info, cfg, sim.n_frames, sim.epoch_ns, rngs[4])
    labels = sorted(sim.utterances, key=lambda u: (u.end_ns, u.start_ns))
    counts = {name: 0 for name in CAMERA_TOPICS}
    j = 0
    info, audio = replace(sim.info, extra={**sim.info.extra, "faces": FACES_INFO}), []
    if mic is not None:
        info = replace(info, extra={**info.extra, "microphone": mic.describe()})
        track = mic_track(
            mic, sim.utterances, sim.people, sim.epoch_ns, sim.duration_s, cfg.seed, sim.index
        )
        audio = blocks(track, sim.epoch_ns)
    a = 0
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with SessionWriter(path, info) as w:
        for k in range(sim.n_frames):
            t_ns = sim.epoch_ns + int(round(k * 1e9 / cfg.fps))
            while a < len(audio) and audio[a][0] <= t_ns:
                w.write_audio(*audio[a], SPEECH_RATE)
                a += 1
            while j < len(labels) and labels[j].end_ns <= t_ns:
                w.write_utterance(labels[j])
                w.write_annotation(sim.annotations[labels[j].id], labels[j].end_ns)
                j += 1
            for name in CAMERA_TOPICS:
                w.write_image(name, t_ns, renderer.render(name, k))
                w.write_faces(name, t_ns, faces[name][k])
                counts[name] += 1
        for t_ns, pcm in audio[a:]:
            w.write_audio(t_ns, pcm, SPEECH_RATE)
        for u in labels[j:]:
            w.write_utterance(u)
            w.write_annotation(sim.annotations[u.id], u.end_ns)
    return counts
