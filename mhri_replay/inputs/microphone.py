"""A log's microphone as one mono signal: ``/audio/mic`` (``foxglove.RawAudio``, pcm-s16)
blocks placed at their timestamps, channels averaged, resampled for speech models.

Blocks follow each other sample by sample, from the first block's log time: a sound
card's sample clock is steadier than the times a recorder stamps on blocks (a busy
recorder stamps a block late and the next one early). Only where a block is stamped
more than ``GAP_S`` after the previous one ends (a paused recorder, lost audio) is the
gap filled with silence, so that later speech keeps its time. Every number read from
the log is checked before it sizes an array: the rate and channel count, each block's
size (``MAX_AUDIO_BLOCK_BYTES``), the samples held so far and the signal's length with
its gaps (``MAX_AUDIO_SAMPLES``); and the signal may not run past the log's own span, so
a rate that lies (blocks holding more samples than their times allow) is one error line.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import gcd

import numpy as np

from mhri_replay.core.constants import TOPIC_AUDIO
from mhri_replay.core.errors import LogError
from mhri_replay.core.limits import (
    MAX_AUDIO_BLOCK_BYTES,
    MAX_AUDIO_CHANNELS,
    MAX_AUDIO_SAMPLES,
    MAX_SAMPLE_RATE,
)
from mhri_replay.logs.reader import SessionLog

SPEECH_RATE = 16_000  # Hz: what the VAD and the speech recognisers take
MAX_RATE = MAX_SAMPLE_RATE
MAX_CHANNELS = MAX_AUDIO_CHANNELS
SPAN_SLACK_S = 2.0  # the signal may end this long after the log's last message (a block's length)
GAP_S = 0.5  # a later stamp than this is a gap in the recording, not a late stamp
MAX_RESAMPLE_FACTOR = 2000  # polyphase down factor; 44.1 -> 16 kHz is 441


@dataclass(frozen=True)
class Audio:
    samples: np.ndarray  # (N,) float32 in [-1, 1], mono
    sample_rate: int  # Hz
    start_ns: int  # log time of samples[0]

    @property
    def duration_s(self) -> float:
        return len(self.samples) / self.sample_rate

    def time_ns(self, seconds: float) -> int:
        """The log time of a point ``seconds`` into the signal."""
        return self.start_ns + round(seconds * 1e9)


def read_audio(log: SessionLog, sample_rate: int | None = SPEECH_RATE) -> Audio:
    """The log's microphone, mono at ``sample_rate`` (None: as recorded); LogError when it
    has none."""
    from foxglove_schemas_protobuf.RawAudio_pb2 import RawAudio
    from google.protobuf.message import DecodeError

    if TOPIC_AUDIO not in log.topics or log.topics[TOPIC_AUDIO].count == 0:
        raise LogError(
            f"the log has no audio on {TOPIC_AUDIO}",
            str(log.path),
            "record with --mic, or import with --audio",
        )
    blocks: list[tuple[int, np.ndarray]] = []  # (log time, (frames, channels) int16)
    rate, held = None, 0
    for msg in log.messages([TOPIC_AUDIO]):
        where = log.where_at(msg.topic, msg.log_time_ns)
        block = RawAudio()
        try:
            block.ParseFromString(msg.data)
        except DecodeError:
            raise LogError(
                "an audio block is not a foxglove.RawAudio message",
                where,
                "the log is damaged; run `mhri-replay recover` on it",
            ) from None
        if block.format != "pcm-s16":
            raise LogError(
                f"audio format '{block.format}' is not pcm-s16",
                where,
                "only 16-bit PCM audio is read",
            )
        if (
            not 0 < block.sample_rate <= MAX_RATE
            or not 0 < block.number_of_channels <= MAX_CHANNELS
        ):
            raise LogError(
                f"audio block of {block.sample_rate} Hz, {block.number_of_channels} "
                "channels is out of range",
                where,
                f"rates up to {MAX_RATE} Hz, up to {MAX_CHANNELS} channels",
            )
        if rate is None:
            rate = block.sample_rate
            sample_rate = sample_rate or rate
            if rate // gcd(rate, sample_rate) > MAX_RESAMPLE_FACTOR:
                raise LogError(
                    f"audio at {rate} Hz cannot be resampled to {sample_rate} Hz "
                    "with a short filter",
                    where,
                    "record at a common rate (8, 16, 22.05, 44.1 or 48 kHz)",
                )
        elif block.sample_rate != rate:
            raise LogError(
                f"the audio changes rate from {rate} to {block.sample_rate} Hz",
                where,
                "one rate a log",
            )
        if len(block.data) > MAX_AUDIO_BLOCK_BYTES:
            raise LogError(
                f"an audio block of {len(block.data):,} bytes is over the "
                f"{MAX_AUDIO_BLOCK_BYTES:,} byte limit",
                where,
                "record audio in blocks of a second or less",
            )
        frame_bytes = 2 * block.number_of_channels
        data = block.data[: len(block.data) - len(block.data) % frame_bytes]
        pcm = np.frombuffer(data, "<i2").reshape(-1, block.number_of_channels)
        held += len(pcm)
        if held > MAX_AUDIO_SAMPLES:
            raise too_long(log)
        blocks.append((msg.log_time_ns, pcm))
    assert rate is not None and sample_rate is not None
    start = blocks[0][0]
    # The latest sample the log's span allows: its last message plus a block's length.
    span_end = round((log.end_ns - start) * rate / 1e9 + SPAN_SLACK_S * rate)
    places, end = [], 0  # sample offsets of the blocks
    for t, pcm in blocks:
        stamped = round((t - start) * rate / 1e9)
        at = stamped if stamped - end > GAP_S * rate else end
        places.append(at)
        end = at + len(pcm)
        if end > MAX_AUDIO_SAMPLES:
            raise too_long(log)
        if end > span_end:
            raise LogError(
                f"the audio blocks hold {end / rate:.1f} s of samples at the "
                f"{rate} Hz they state, more than the log's "
                f"{log.duration_s:.1f} s",
                log.where_at(TOPIC_AUDIO, t),
                "the stated sample rate is wrong; re-record or re-import the audio",
            )
    signal = np.zeros(end, np.float32)  # (N,) at the recorded rate
    for at, (_, pcm) in zip(places, blocks, strict=True):
        signal[at : at + len(pcm)] = pcm.mean(axis=1, dtype=np.float32) / 32768.0
    return Audio(resample(signal, rate, sample_rate), sample_rate, start)


def too_long(log: SessionLog) -> LogError:
    return LogError(
        f"the audio runs past {MAX_AUDIO_SAMPLES:,} samples (at its rate, with its gaps)",
        str(log.path),
        "split the recording; longer audio is not read at once",
    )


def resample(x: np.ndarray, rate: int, target: int) -> np.ndarray:
    """(N,) at ``rate`` -> (M,) float32 at ``target``, polyphase with an anti-alias filter."""
    if rate == target:
        return x
    from scipy.signal import resample_poly

    g = gcd(rate, target)
    return resample_poly(x, target // g, rate // g).astype(np.float32)
