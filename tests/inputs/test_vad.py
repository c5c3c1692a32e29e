"""Voice activity on real recordings, and the audio cues the model reads from it."""

from __future__ import annotations

import wave

import numpy as np
import pytest
from conftest import REAL

from mhri_replay.cli import main
from mhri_replay.inputs.session import CAMERAS, FrameConfig, SessionInputs
from mhri_replay.inputs.vad import N_AUDIO, SpeechActivity, Vad, speech_activity
from mhri_replay.logs.reader import SessionLog

PYANNOTE = REAL / "pyannote_sample.wav"
AMI = REAL / "ami_meeting" / "IB4002_clip.wav"  # four people, a real meeting
FRAME_S = 0.01


def _samples(path) -> np.ndarray:
    with wave.open(str(path)) as w:
        assert (w.getframerate(), w.getnchannels(), w.getsampwidth()) == (16000, 1, 2)
        return np.frombuffer(w.readframes(w.getnframes()), "<i2").astype(np.float32) / 32768


def _frames(spans, seconds: float) -> np.ndarray:
    on = np.zeros(int(round(seconds / FRAME_S)), bool)
    for s, e in spans:
        on[int(round(s / FRAME_S)) : int(round(e / FRAME_S))] = True
    return on


@pytest.fixture(scope="module")
def vad() -> Vad:
    return Vad()


def test_speech_against_the_real_reference_turns(vad):
    samples = _samples(PYANNOTE)
    seconds = len(samples) / 16000
    turns = [line.split() for line in (REAL / "pyannote_sample.rttm").read_text().splitlines()]
    truth = _frames([(float(t[3]), float(t[3]) + float(t[4])) for t in turns], seconds)
    found = _frames(vad.segments(samples), seconds)
    tp = (truth & found).sum()
    f1 = 2 * tp / (truth.sum() + found.sum())
    assert f1 >= 0.85


def test_a_real_meeting_is_mostly_speech_but_not_all(vad):
    samples = _samples(AMI)
    fraction = sum(e - s for s, e in vad.segments(samples)) / (len(samples) / 16000)
    assert 0.6 <= fraction <= 0.95  # 0.887: four people, short pauses between turns


def test_audio_cues_of_a_window():
    ms = 1_000_000
    speech = SpeechActivity(
        np.array([[1000 * ms, 2000 * ms], [3000 * ms, 3200 * ms]]), 0, 10_000 * ms
    )
    # [0.5 s, 2.5 s]: 1 s of speech in 2 s; its last 0.5 s is silence.
    np.testing.assert_allclose(speech.cues(500 * ms, 2500 * ms), [1, 0.5, 0])
    # [1.5 s, 3.1 s]: 0.6 s of 1.6 s; the last 0.5 s holds 0.1 s of speech.
    np.testing.assert_allclose(speech.cues(1500 * ms, 3100 * ms), [1, 0.375, 0.2], rtol=1e-6)
    assert speech.cues(1100 * ms, 1100 * ms).tolist() == [1, 1, 1]  # an empty window, in speech
    # Past the recording: as if there were no microphone.
    assert speech.cues(11_000 * ms, 12_000 * ms).tolist() == [0] * N_AUDIO


def test_an_imported_real_recording_gives_each_utterance_its_speech(tmp_path, vad):
    people = tmp_path / "people.csv"
    people.write_text(
        "id,role,name,aliases\nA,human,A,speaker90\nB,human,B,speaker91\nrobot,robot,robot,\n"
    )
    rttm = REAL / "pyannote_sample.rttm"
    out = tmp_path / "s.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "64x48@2",
                "-t",
                str(rttm),
                "--audio",
                str(PYANNOTE),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    log = SessionLog(out)
    speech = speech_activity(log, vad)
    assert speech is not None and len(speech.segments_ns) >= 4
    make = SessionInputs(log.info, FrameConfig(), log.where, speech)
    cues = np.stack([make(w).audio for w in log.windows(CAMERAS)])  # (T, N_AUDIO)
    assert cues.shape == (len(log.utterances), N_AUDIO) and (cues[:, 0] == 1).all()
    assert cues[:, 1].mean() > 0.8  # the reference turns are speech
    # Without its microphone the same log says so.
    plain = SessionInputs(log.info, FrameConfig(), log.where)
    assert not np.stack([plain(w).audio for w in log.windows(CAMERAS)]).any()
