"""Every bound on a number that comes from a file or an option, defined once.

A log, a transcript, a WAV header or a checkpoint can claim anything; each claim is
checked against these bounds before it sizes an allocation, a loop or a file, and a
claim past a bound is one error line that names it. docs/log-format.md and
docs/import.md list them for users; ``python -m mhri_replay.core.limits`` prints them.

The bounds are generous for real sessions (the paper's are 3-10 minutes, 2-4
humans, 320x240 video) and small enough that the worst a file can ask for fits
in well under a gigabyte.
"""

from __future__ import annotations

import math

# --- time -----------------------------------------------------------------------------------
MAX_SESSION_S = 24 * 3600
"""Longest session: the span of a log's messages, and any time or duration in an import
(a transcript's times, a WAV's length, an offset, the placeholder video's span)."""
MAX_TIME_NS = 2**63 - 1
"""Latest log time, in ns since the Unix epoch (year 2262): what int64 holds, as numpy,
Arrow and Rerun store times."""
MAX_START_S = MAX_TIME_NS / 1e9 - MAX_SESSION_S
"""Latest session start an import may be given (``--start``), in Unix seconds."""

# --- text -----------------------------------------------------------------------------------
MAX_UTTERANCE_CHARS = 10_000
"""Longest utterance text, in characters (a minute of fast speech is about 1,000)."""
MAX_JSON_MESSAGE_BYTES = 1 << 20
"""Largest JSON message of a log (an utterance, an annotation, capture statistics)."""
MAX_DECISION_S = 3600.0
"""Longest a method may say one decision took, in seconds (``model_seconds``,
``total_seconds`` of a predictions table or a ``python:`` method)."""
MAX_LABEL_CHARS = 256
"""Longest participant name, alias, session id or speaker label."""
MAX_INPUT_FILE_BYTES = 256 << 20
"""Largest text file an import reads whole: a transcript, a participant list, a tier
mapping, a Table III CSV or an ELAN file."""

MAX_LOG_BYTES = 1 << 40
"""Largest session log opened (1 TiB: days of 4K video); a log is read chunk by chunk, so
this bounds nothing in memory, only what a path may name."""
MAX_MEDIA_BYTES = 1 << 40
"""Largest video or WAV file an import opens (it is read a frame or a block at a time)."""
MAX_CALIBRATION_BYTES = 1 << 20
"""Largest camera calibration file (a few matrices)."""
MAX_LIST_BYTES = 64 << 20
"""Largest corpus list file: a million long paths."""
MAX_CACHE_ENTRY_BYTES = 4 << 30
"""Largest decoded-session cache entry opened; its arrays are checked against the
entry's honest size (what its utterances need) before any is read."""

# --- result tables (``--model predictions:FILE``) -------------------------------------------
MAX_TABLE_BYTES = 256 << 20
"""Largest predictions table file opened (.parquet or .csv): a million rows of every column."""
MAX_TABLE_ROWS = 2_000_000
"""Most rows of a predictions table (a row an utterance and method: 20,000 sessions of 100)."""
MAX_TABLE_COLUMNS = 1024
"""Most columns a predictions table may have (36 and the --by keys)."""
MAX_TABLE_ROW_GROUPS = 100_000
"""Most row groups of a Parquet predictions table."""
MAX_TABLE_READ_BYTES = 512 << 20
"""Most bytes the columns read of a predictions table may hold once decoded (the
Parquet file's own statement, checked before they are read)."""
MAX_CELL_CHARS = 64 << 10
"""Longest cell of a predictions table that is read (an utterance id, a decision,
response_probs JSON of a few classes)."""

# --- counts ---------------------------------------------------------------------------------
MAX_PARTICIPANTS = 64
"""Most participants a log or a participant list may name."""
MAX_UTTERANCES = 100_000
"""Most utterances in one log or import (a model reads at most its ``n_positions``)."""
MAX_BAG_FACE_BOXES = 1 << 22
"""Most ROS4HRI face boxes (``/humans/faces/<id>/roi`` messages) a bag import holds in
memory, about 200 MB (four faces at 30 fps for nine hours)."""

# --- images and cameras ---------------------------------------------------------------------
MAX_IMAGE_SIDE = 8192
"""Widest and tallest camera frame, in pixels: a frame's header is checked before it is
decoded, and an import's --size and --blank-video sizes are held to it."""
MAX_FPS = 240.0
"""Highest frame rate a camera may state or an import may keep."""
MAX_FOCAL_PX = 1e6
"""Largest focal length (fx, fy) a camera may state, in pixels (about 120x its width for
an 8192-pixel frame: a telescope)."""
MAX_POSITION_M = 1000.0
"""Farthest a participant or camera may stand from the robot, in metres, on each axis."""

# --- audio ----------------------------------------------------------------------------------
MAX_SAMPLE_RATE = 384_000
"""Highest audio sample rate, in Hz."""
MAX_AUDIO_CHANNELS = 32
"""Most audio channels."""
MAX_AUDIO_SAMPLES = 1 << 26
"""Most samples a microphone signal is laid out to, at its recorded rate (256 MB of
float32: 70 minutes at 16 kHz, 23 at 48 kHz); a longer one is split first."""
MAX_AUDIO_BLOCK_BYTES = 16 << 20
"""Largest audio block of a log (a second of 32 channels at 192 kHz is 12 MB)."""

# --- checkpoints ----------------------------------------------------------------------------
MAX_CHECKPOINT_BYTES = 1 << 30
"""Largest checkpoint file read."""
MAX_MODEL_PARAMETERS = 100_000_000
"""Most parameters a checkpoint's model_args may build (400 MB of float32)."""
MAX_MODEL_WIDTH = 4096
"""Largest model dimension a checkpoint may declare: d_model, the video feature size, the
response state."""
MAX_MODEL_LAYERS = 32
"""Most transformer layers (or heads) a checkpoint may declare."""
MAX_POSITIONS = 1 << 16
"""Most utterance positions a model may have (its longest session, ``n_positions``)."""
MAX_TEXT_DIM = 1 << 16
"""Largest text feature size: hashed text buckets (``hashed:DIM``), a model's ``text_dim``."""
MAX_VIDEO_TOKENS = 1 << 14
"""Most video tokens an utterance (the CNN of 512x512 frames makes 8,192)."""
MAX_UTTERANCE_FRAME_BYTES = 4 << 20
"""Most bytes of decoded frames and head crops a model's frame sampling may ask for an
utterance (the default, 4 frames of 96x72 and 24-pixel crops, is 92 KB; 32 frames of
512x512 would be 16 MB, and a session of them gigabytes)."""
MAX_DECODED_SESSION_BYTES = 1 << 30
"""Most bytes of decoded frames one session may take in memory (utterances times the
frame bytes above); a longer session is split first."""
MAX_WINDOW_MESSAGES = 20_000
"""Most camera frames and faces messages one utterance's window may hold, both cameras
together (a minute of two 60 fps cameras with their faces is 14,400): a small log of
100,000 faces messages in one utterance is refused, not held."""
MAX_VIDEO_PIXELS = 8_704 * 256
"""Largest frame a replay encodes as H.264 (``--cameras video``), in pixels: H.264 level
4.2's 8,704 macroblocks (1920 x 1080, 2048 x 1088). A larger frame is refused by its
header before it is decoded (an 8000 x 8000 frame is 192 MB decoded, and the encoder's
buffers several times that: a 4096 x 2304 stream took 290 MB more, measured), and
``--cameras auto`` keeps such a camera's JPEGs."""
MAX_REFERENCE_POINTS = 100_000
"""Most points of a checkpoint's t-SNE reference map."""


def finite_in(value: float, lo: float, hi: float) -> bool:
    """``lo <= value <= hi`` and finite (NaN and the infinities are never in range)."""
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and lo <= value <= hi
    )


LIMITS = {
    name: value
    for name, value in globals().items()
    if name.startswith("MAX_") and isinstance(value, int | float)
}

if __name__ == "__main__":
    for name, value in LIMITS.items():
        print(f"{name:<24} {value:,}")
