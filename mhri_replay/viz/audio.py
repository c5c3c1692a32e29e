"""The session's microphone as one WAV file, for the viewer's audio view.

``mhri_replay.inputs.audio.read_audio`` lays the blocks out on the log's clock (as the voice
activity detector reads them), here at the recorded rate, mono; the WAV plays from
the first block's log time, so that the sound stays in step with the cameras.
"""

from __future__ import annotations

import io
import wave

import numpy as np

from mhri_replay.inputs.audio import read_audio
from mhri_replay.logs.reader import SessionLog


def session_wav(log: SessionLog) -> tuple[int, bytes]:
    """(log time of the first sample in ns, 16-bit mono WAV bytes); LogError for a log
    without usable audio."""
    audio = read_audio(log, sample_rate=None)
    pcm = np.clip(np.round(audio.samples * 32768.0), -32768, 32767).astype("<i2")  # (N,)
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(audio.sample_rate)
        w.writeframes(pcm.tobytes())
    return audio.start_ns, buf.getvalue()
