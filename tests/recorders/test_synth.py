"""The scenario simulator: determinism, round trip through a real log, configs, stats."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from mhri_replay.cli import main
from mhri_replay.core.constants import (
    CAMERA_EYE,
    CAMERA_SCENE,
    ROBOT_ID,
    SCENARIO_CASUAL,
    SCENARIO_TASK,
    SOURCE_SIMULATED,
)
from mhri_replay.core.errors import InputError
from mhri_replay.core.vocabulary import GAZE_CATEGORIES
from mhri_replay.logs.format import Annotation, Utterance
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.synth.config import SimConfig, parse_overrides
from mhri_replay.recorders.synth.conversation import response_label
from mhri_replay.recorders.synth.simulate import (
    corpus_scenarios,
    simulate_session,
    write_session,
)
from mhri_replay.recorders.synth.stats import SessionSummary, corpus_stats, format_stats

SHORT = {"request_blocks": (1, 1), "casual_questions": (1, 1), "fps": 5.0}


def short_config(**kw) -> SimConfig:
    return SimConfig(**{**SHORT, **kw})


def test_same_seed_same_bytes(tmp_path):
    cfg = short_config(seed=3)
    paths = []
    for name in ("a", "b"):
        sim = simulate_session(cfg, 1, SCENARIO_TASK)
        paths.append(tmp_path / f"{name}.mcap")
        write_session(sim, cfg, paths[-1])
    assert paths[0].read_bytes() == paths[1].read_bytes()
    other = tmp_path / "c.mcap"
    write_session(
        simulate_session(short_config(seed=4), 1, SCENARIO_TASK), short_config(seed=4), other
    )
    assert other.read_bytes() != paths[0].read_bytes()


def test_written_session_reads_back_as_simulated(tmp_path):
    cfg = short_config(seed=11)
    sim = simulate_session(cfg, 2, SCENARIO_CASUAL)
    path = tmp_path / "s.mcap"
    counts = write_session(sim, cfg, path)
    log = SessionLog(path)
    assert log.warnings == [] and not log.truncated
    info = log.info
    assert info.session_id == sim.info.session_id and info.scenario == SCENARIO_CASUAL
    assert info.source == SOURCE_SIMULATED and info.created.startswith("2025-01-01T02:00")
    assert info.participants == sim.info.participants
    assert [p.id for p in info.participants] == [ROBOT_ID, "A", "B"]
    assert {c.name: (c.width, c.height) for c in info.cameras} == {
        CAMERA_SCENE: (160, 120),
        CAMERA_EYE: (128, 96),
    }
    assert all(c.fx > 0 and c.fps == 5.0 for c in info.cameras)
    assert info.extra["seed"] == 11
    assert info.extra["sim_config"] == json.loads(json.dumps(dataclasses.asdict(cfg)))

    utts, anns = log.labels()
    assert utts == sim.utterances
    assert anns == sim.annotations
    for u in utts:
        a = anns[u.id]
        assert a.extra == sim.annotations[u.id].extra
        assert a.speaker == u.speaker and u.source == SOURCE_SIMULATED
        assert 0.0 < u.confidence <= 1.0
        assert u.text == u.text.lower() and "?" not in u.text
        if u.speaker == ROBOT_ID:
            assert a.gaze_category is None and not a.respond
        else:
            assert a.gaze_category in GAZE_CATEGORIES
            assert a.respond == bool(a.respond_to)
    # The labels follow the floor-yield rule, apart from the annotator's slips.
    for i in range(len(sim.turns)):
        a = sim.annotations[f"u{i:03d}"]
        if not a.extra["label_noise"]:
            assert a.respond_to == response_label(sim.turns, i)

    frames = {CAMERA_SCENE: 0, CAMERA_EYE: 0}
    for f in log.frames():
        frames[f.camera] += 1
    assert frames == counts == {CAMERA_SCENE: sim.n_frames, CAMERA_EYE: sim.n_frames}
    windows = list(log.windows())
    assert len(windows) == len(utts)
    assert all(len(w.frames[CAMERA_SCENE]) >= 3 and w.frames[CAMERA_EYE] for w in windows)
    img = cv2.imdecode(
        np.frombuffer(windows[0].frames[CAMERA_SCENE][0].data, np.uint8), cv2.IMREAD_COLOR
    )
    assert img.shape == (120, 160, 3)


def _mouth_activity(sim, cfg, camera, who):
    """Mean absolute frame-to-frame change inside a head's box, per frame, (N,)."""
    from mhri_replay.recorders.synth.render import Renderer
    from mhri_replay.recorders.synth.simulate import session_rngs

    r = Renderer(cfg, sim.people, sim.timelines, sim.n_frames, session_rngs(cfg.seed, 0)[3])
    cam = r.cams[camera]
    uv, z = cam.project(sim.people[who].head)
    rad = int(cam.fx * 0.13 / z) + 1
    x, y = int(uv[0]), int(uv[1])
    crops = np.stack(
        [
            r.render_raw(camera, k)[max(0, y - rad) : y + rad, max(0, x - rad) : x + rad].astype(
                float
            )
            for k in range(sim.n_frames)
        ]
    )
    return np.abs(np.diff(crops, axis=0)).mean(axis=(1, 2, 3))


def test_speaking_mouth_is_visible_in_the_eye_camera():
    cfg = short_config(
        seed=5, fps=10.0, pixel_noise=0.0, head_pose_confusion=0.0, pre_speech_false_alarm=0.0
    )
    sim = simulate_session(cfg, 0, SCENARIO_TASK)
    act = _mouth_activity(sim, cfg, CAMERA_EYE, "A")
    t = np.arange(1, sim.n_frames) / cfg.fps
    speaking = np.zeros(len(t), bool)
    for u in sim.utterances:
        if u.speaker == "A":
            speaking |= (t >= (u.start_ns - sim.epoch_ns) / 1e9 + 0.4) & (
                t <= (u.end_ns - sim.epoch_ns) / 1e9 - 0.6
            )
    assert speaking.any() and (~speaking).any()
    # While A speaks its face changes from frame to frame much more than while silent.
    assert act[speaking].mean() > 2.0 * act[~speaking].mean()


@pytest.mark.parametrize("humans", [1, 4])
def test_one_and_four_humans(tmp_path, humans):
    cfg = short_config(seed=2, humans=humans)
    sim = simulate_session(cfg, 0, SCENARIO_TASK)
    path = tmp_path / f"h{humans}.mcap"
    write_session(sim, cfg, path)
    log = SessionLog(path)
    ids = ["A", "B", "C", "D"][:humans]
    assert [p.id for p in log.info.humans] == ids
    utts, anns = log.labels()
    assert {u.speaker for u in utts} <= {ROBOT_ID, *ids} and ROBOT_ID in {u.speaker for u in utts}
    for a in anns.values():
        assert set(a.listeners) <= {ROBOT_ID, *ids} and set(a.respond_to) <= set(ids)
    if humans == 1:
        assert all(a.listeners == (ROBOT_ID,) for a in anns.values() if a.speaker != ROBOT_ID)


def test_corpus_scenarios_match_the_casual_share():
    cfg = SimConfig(seed=0)
    scen = corpus_scenarios(cfg, 60)
    assert scen.count(SCENARIO_CASUAL) == 10 and len(scen) == 60
    assert corpus_scenarios(cfg, 60) == scen
    assert corpus_scenarios(SimConfig(casual_share=0.0), 7) == [SCENARIO_TASK] * 7


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"humans": 5}, "humans=5: must be between 1 and 4"),
        ({"hold_rate": 1.5}, "hold_rate=1.5: is a probability"),
        ({"robot_turn_s": (7.0, 5.0)}, "robot_turn_s=(7.0, 5.0): must be a (low, high) pair"),
        ({"jpeg_quality": 5}, "jpeg_quality=5: must be between 10 and 100"),
        ({"gaze_about_robot": (0.8, 0.3)}, "must sum to at most 1"),
    ],
)
def test_config_checks_say_what_to_fix(kwargs, words):
    with pytest.raises(InputError) as err:
        SimConfig(**kwargs)
    assert words in str(err.value) and "--config" in str(err.value)


def test_config_overrides():
    cfg = parse_overrides(SimConfig(), ["hold_rate=0.3", "request_blocks=2,3", "humans=3"])
    assert cfg.hold_rate == 0.3 and cfg.request_blocks == (2, 3) and cfg.humans == 3
    with pytest.raises(InputError, match="unknown config key 'hold'"):
        parse_overrides(SimConfig(), ["hold=1"])
    with pytest.raises(InputError, match="is not a number"):
        parse_overrides(SimConfig(), ["hold_rate=lots"])
    with pytest.raises(InputError, match="is not KEY=VALUE"):
        parse_overrides(SimConfig(), ["hold_rate"])


def test_corpus_stats_on_hand_made_sessions():
    e = 1_000_000_000

    def utt(i, speaker, secs):
        return Utterance(f"u{i}", i * 10 * e, i * 10 * e + int(secs * e), speaker, "x", "simulated")

    u1 = [utt(0, "A", 2.0), utt(1, ROBOT_ID, 6.0)]
    a1 = {
        "u0": Annotation("u0", "A", (ROBOT_ID,), ROBOT_ID, "consistency", True, ("A",)),
        "u1": Annotation("u1", ROBOT_ID, ("A", "B"), "none", None, False),
    }
    u2 = [utt(0, "B", 4.0)]
    a2 = {"u0": Annotation("u0", "B", ("A",), ROBOT_ID, "look_without_speak", False)}
    st = corpus_stats(
        [SessionSummary(60.0, SCENARIO_TASK, u1, a1), SessionSummary(30.0, SCENARIO_CASUAL, u2, a2)]
    )
    assert st.sessions == 2 and st.minutes == 1.5 and st.utterances == 3
    assert st.mean_utterance_s == 4.0 and st.casual_pct == 50.0
    assert st.multi_listener_pct == pytest.approx(100 / 3)
    assert st.misaligned_pct == 50.0 and st.category_pct["consistency"] == 50.0
    assert (st.rule.aligned, st.rule.misaligned, st.rule.all) == (1.0, 0.0, 0.5)
    text = format_stats(st)
    assert "59.5 %" in text and "averaged over all scored" in text


@pytest.mark.slow
def test_synth_command_writes_a_corpus_and_prints_stats(tmp_path, capsys):
    out = tmp_path / "corpus"
    rc = main(
        [
            "record",
            "synth",
            "--sessions",
            "2",
            "--seed",
            "1",
            "--out",
            str(out),
            "--config",
            "request_blocks=1,1",
            "--config",
            "fps=4",
        ]
    )
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["session_000.mcap", "session_001.mcap"]
    text = capsys.readouterr().out
    assert "wrote 2 sessions" in text and "gaze rule, all" in text and "30.0 %" in text
    assert SessionLog(out / "session_001.mcap").info.extra["sim_config"]["fps"] == 4.0


def test_synth_command_bad_config_is_one_line(tmp_path, capsys):
    assert main(["record", "synth", "--out", str(tmp_path), "--config", "hold_rate=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "hold_rate=2.0" in err and "probability" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_microphone_lays_real_speech_where_people_speak_and_changes_nothing_else(tmp_path, capsys):
    from conftest import REAL

    from mhri_replay.core.constants import TOPIC_AUDIO
    from mhri_replay.inputs.vad import speech_activity

    args = ["record", "synth", "--sessions", "1", "--seed", "2", "--config", "fps=4"]
    plain, heard = tmp_path / "plain", tmp_path / "mic"
    wav = REAL / "pyannote_sample.wav"
    assert main([*args, "--out", str(plain)]) == 0
    assert main([*args, "--out", str(heard), "--mic", str(wav)]) == 0
    a, b = SessionLog(plain / "session_000.mcap"), SessionLog(heard / "session_000.mcap")
    assert TOPIC_AUDIO not in a.topics
    assert [(m.topic, m.log_time_ns, m.data) for m in b.messages() if m.topic != TOPIC_AUDIO] == [
        (m.topic, m.log_time_ns, m.data) for m in a.messages()
    ]
    assert b.info.extra["microphone"]["source"] == wav.name
    assert {k: v for k, v in b.info.extra.items() if k != "microphone"} == a.info.extra
    # Silero hears speech in the utterances and little between them.
    speech = speech_activity(b)
    cues = np.stack([speech.cues(u.start_ns, u.end_ns) for u in b.utterances])
    assert (cues[:, 0] == 1).all() and cues[:, 1].mean() > 0.9
    talk = sum(u.end_ns - u.start_ns for u in b.utterances)
    heard_ns = int((speech.segments_ns[:, 1] - speech.segments_ns[:, 0]).sum())
    assert heard_ns < 1.1 * talk
    # The same seed, the same bytes; a recording that is not 16 kHz mono speech is one line.
    again = tmp_path / "again"
    assert main([*args, "--out", str(again), "--mic", str(wav)]) == 0
    assert (again / "session_000.mcap").read_bytes() == (heard / "session_000.mcap").read_bytes()
    capsys.readouterr()
    assert (
        main(
            [
                *args,
                "--out",
                str(tmp_path / "bad"),
                "--mic",
                str(REAL / "faces" / "two_people_head_pose.gif"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "WAV" in err


def _mouth_changes(cfg, who):
    """The simulated faces pass's mouth proxy of ``who`` in the eye camera: its mean
    frame-to-frame change while ``who`` speaks and while silent."""
    from mhri_replay.inputs.face_features import _rows
    from mhri_replay.recorders.synth.face_topics import simulated_faces
    from mhri_replay.recorders.synth.render import Renderer
    from mhri_replay.recorders.synth.simulate import session_rngs

    sim = simulate_session(cfg, 0, SCENARIO_TASK)
    rngs = session_rngs(cfg.seed, 0)
    r = Renderer(cfg, sim.people, sim.timelines, sim.n_frames, rngs[3])
    faces = simulated_faces(r, sim.info, cfg, sim.n_frames, sim.epoch_ns, rngs[4])[CAMERA_EYE]
    mouth = np.full(sim.n_frames, np.nan)
    for k, boxes in enumerate(faces):
        mine = [b for b in boxes if b.participant == who]
        if mine:
            mouth[k] = _rows(mine[:1], 128, 96)[0, 5]
    t = np.arange(1, sim.n_frames) / cfg.fps
    speaking = np.zeros(len(t), bool)
    for u in sim.utterances:
        if u.speaker == who:
            speaking |= (t >= (u.start_ns - sim.epoch_ns) / 1e9 + 0.4) & (
                t <= (u.end_ns - sim.epoch_ns) / 1e9 - 0.6
            )
    change = np.abs(np.diff(mouth))
    ok = ~np.isnan(change)
    return np.mean(change[ok & speaking]), np.mean(change[ok & ~speaking])


def test_faces_at_the_frame_rate_see_the_mouth_move():
    """Landmarks detected on every frame (faces_rate_hz = fps) follow a speaking mouth;
    on the pass's 3 Hz key frames the 4-6 Hz mouth is under-sampled and smoothed."""
    quiet = dict(
        seed=5,
        fps=10.0,
        faces_jitter=0.0,
        faces_landmark_jitter=0.0,
        faces_miss=0.0,
        faces_stray_per_min=0.0,
        faces_switch_per_min=0.0,
    )
    fast_speaking, fast_silent = _mouth_changes(short_config(**quiet, faces_rate_hz=10.0), "A")
    slow_speaking, _ = _mouth_changes(short_config(**quiet), "A")
    assert fast_speaking > 2.0 * fast_silent
    assert fast_speaking > 1.5 * slow_speaking
