"""WAV files in, ``foxglove.RawAudio`` blocks (pcm-s16) out.

8-, 16-, 24- and 32-bit integer PCM are read with the standard ``wave`` module and
written as 16-bit; floating-point WAVs are not (convert them, e.g. with sox).
"""

from __future__ import annotations

import contextlib
import io
import wave
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from mhri_replay.core.errors import InputError
from mhri_replay.core.files import check_input, open_input
from mhri_replay.core.limits import (
    MAX_AUDIO_CHANNELS,
    MAX_MEDIA_BYTES,
    MAX_SAMPLE_RATE,
    MAX_SESSION_S,
)

BLOCK_S = 0.1  # a block a tenth of a second: the replay's audio lags by at most that


@dataclass(frozen=True)
class WavInfo:
    path: Path
    sample_rate: int
    channels: int
    sample_width: int  # bytes
    frames: int

    @property
    def duration_s(self) -> float:
        return self.frames / self.sample_rate


@contextmanager
def _open_wav(path: Path) -> Iterator[wave.Wave_read]:
    """``wave`` reading a file opened by ``core.files`` (a regular file, sized)."""
    with (
        io.BufferedReader(open_input(path, "audio file", MAX_MEDIA_BYTES)) as f,
        contextlib.closing(wave.open(f, "rb")) as w,
    ):
        yield w


def probe_wav(path: Path) -> WavInfo:
    size = check_input(path, "audio file", MAX_MEDIA_BYTES)
    try:
        with _open_wav(path) as w:
            info = WavInfo(
                path, w.getframerate(), w.getnchannels(), w.getsampwidth(), w.getnframes()
            )
    except (wave.Error, EOFError) as e:
        raise InputError(
            f"not a PCM WAV file the wave module can read ({e})",
            str(path),
            "convert it to 16-bit PCM WAV (e.g. sox in.flac -b 16 out.wav)",
        ) from None
    if info.sample_width not in (1, 2, 3, 4):
        raise InputError(
            f"unsupported sample width {info.sample_width} bytes",
            str(path),
            "convert it to 16-bit PCM WAV",
        )
    if not (0 < info.sample_rate <= MAX_SAMPLE_RATE and 0 < info.channels <= MAX_AUDIO_CHANNELS):
        raise InputError(
            f"the header states {info.sample_rate} Hz and {info.channels} channels",
            str(path),
            f"give at most {MAX_SAMPLE_RATE} Hz and {MAX_AUDIO_CHANNELS} channels",
        )
    # The header's length is a claim; the bytes in the file are what there is.
    held = max(0, size - 44) // (info.sample_width * info.channels)
    if info.frames > held:
        raise InputError(
            f"the header claims {info.duration_s:.1f} s of audio, the file holds "
            f"at most {held / info.sample_rate:.1f} s",
            str(path),
            "the file is cut off or its header is wrong: rewrite it (e.g. sox in.wav out.wav)",
        )
    if info.duration_s > MAX_SESSION_S:
        raise InputError(
            f"{info.duration_s:.0f} s of audio is longer than a session may last "
            f"({MAX_SESSION_S} s)",
            str(path),
            "split the recording",
        )
    return info


def _to_s16(raw: bytes, width: int) -> bytes:
    import numpy as np

    if width == 2:
        return raw
    if width == 1:  # unsigned 8-bit
        return ((np.frombuffer(raw, np.uint8).astype(np.int16) - 128) << 8).astype("<i2").tobytes()
    if width == 3:  # little-endian 24-bit: keep the top two bytes
        return np.frombuffer(raw, np.uint8).reshape(-1, 3)[:, 1:].copy().tobytes()
    return (np.frombuffer(raw, "<i4") >> 16).astype("<i2").tobytes()


def read_blocks(info: WavInfo, t0_ns: int, block_s: float = BLOCK_S) -> Iterator[tuple[int, bytes]]:
    """(t_ns, pcm-s16 interleaved) blocks; ``t0_ns`` is the session time of the first sample."""
    per_block = max(1, round(info.sample_rate * block_s))
    with _open_wav(info.path) as w:
        done = 0
        while done < info.frames:
            raw = w.readframes(per_block)
            if not raw:
                break
            yield t0_ns + round(done * 1e9 / info.sample_rate), _to_s16(raw, info.sample_width)
            done += len(raw) // (info.sample_width * info.channels)
