"""The session's microphone as one WAV file, for the viewer's audio view.

Blocks are placed at their log times relative to the first one (silence fills a gap,
where blocks overlap, the later one is kept), so that the sound
plays in step with the cameras however the capture chunked it.
"""

from __future__ import annotations

import io
import wave

import numpy as np

from mhri_replay.errors import LogError
from mhri_replay.log_reader import SessionLog

# Longer audio is not put into a recording (at 16 kHz mono, 6 h is about 700 MB).
MAX_AUDIO_S = 6 * 3600


def session_wav(log: SessionLog) -> tuple[int, bytes] | None:
    """(time of the first sample in ns, WAV bytes), or None for a log without audio."""
    blocks = list(log.audio())
    if not blocks:
        return None
    first = blocks[0]
    rate, channels = first.sample_rate, first.channels
    if any((b.sample_rate, b.channels) != (rate, channels) for b in blocks):
        raise LogError("the audio changes its sample rate or channel count", log.where,
                       "the viewer plays one format a session; re-import the audio")
    last = blocks[-1]
    span_s = (last.t_ns - first.t_ns) / 1e9 + last.samples / rate
    if span_s > min(MAX_AUDIO_S, log.duration_s + 60):
        raise LogError(f"the audio spans {span_s:.0f} s, more than the session or "
                       f"{MAX_AUDIO_S} s", log.where, "the audio's log times are damaged")
    out = np.zeros((round(span_s * rate) + 1, channels), np.int16)  # (samples, channels)
    for b in blocks:
        at = round((b.t_ns - first.t_ns) * rate / 1e9)
        pcm = np.frombuffer(b.pcm, "<i2").reshape(-1, channels)[: len(out) - at]
        out[at:at + len(pcm)] = pcm
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(channels)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(out.tobytes())
    return first.t_ns, buf.getvalue()
