"""The session's microphone as one audio file, for the viewer's audio view.

``mhri_replay.inputs.microphone.read_audio`` lays the blocks out on the log's clock (as the voice
activity detector reads them), here at the recorded rate, mono; the file plays from
the first block's log time, so that the sound stays in step with the cameras. The
recording holds it as FLAC (``session_audio``): the same 16-bit samples as the WAV
(lossless), in about a third of the bytes for speech; the viewer decodes both.
"""

from __future__ import annotations

import io
import wave

import numpy as np

from mhri_replay.inputs.microphone import read_audio
from mhri_replay.logs.reader import SessionLog


def _session_pcm(log: SessionLog) -> tuple[int, np.ndarray, int]:
    """(log time of the first sample in ns, 16-bit mono samples (N,), sample rate)."""
    audio = read_audio(log, sample_rate=None)
    pcm = np.clip(np.round(audio.samples * 32768.0), -32768, 32767).astype("<i2")  # (N,)
    return audio.start_ns, pcm, audio.sample_rate


def flac_bytes(pcm: np.ndarray, sample_rate: int) -> bytes:
    """16-bit mono samples as a FLAC file (PyAV's encoder: lossless)."""
    import av

    buf = io.BytesIO()
    with av.open(buf, "w", format="flac") as out:
        stream = out.add_stream("flac", rate=sample_rate, layout="mono")
        stream.format = "s16"
        frame = av.AudioFrame.from_ndarray(
            np.ascontiguousarray(pcm, "<i2")[None, :], format="s16", layout="mono"
        )
        frame.sample_rate, frame.pts = sample_rate, 0
        for packet in [*stream.encode(frame), *stream.encode(None)]:
            out.mux(packet)
    return buf.getvalue()


def session_audio(log: SessionLog) -> tuple[int, bytes, str]:
    """(log time of the first sample in ns, the audio file's bytes, its media type): FLAC,
    or WAV where the encoder fails; LogError for a log without usable audio."""
    start, pcm, rate = _session_pcm(log)
    if len(pcm):
        try:
            return start, flac_bytes(pcm, rate), "audio/flac"
        except Exception:  # PyAV's errors have no one base: the WAV, as before
            pass
    return start, _wav_bytes(pcm, rate), "audio/wav"


def session_wav(log: SessionLog) -> tuple[int, bytes]:
    """(log time of the first sample in ns, 16-bit mono WAV bytes); LogError for a log
    without usable audio."""
    start, pcm, rate = _session_pcm(log)
    return start, _wav_bytes(pcm, rate)


def _wav_bytes(pcm: np.ndarray, sample_rate: int) -> bytes:
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sample_rate)
        w.writeframes(pcm.tobytes())
    return buf.getvalue()
