"""One error base class for everything a user can get wrong.

Each error carries what was wrong, where (file, topic, line, utterance) and what to
do; the command line prints it as one line and exits with its ``exit_code``.
"""

from __future__ import annotations

# Longest part (what, where, hint) of an error line: a crafted file may quote megabytes.
MAX_PART_CHARS = 400


def printable(text: object, limit: int | None = None) -> str:
    """``text`` safe to print on a terminal: control and format characters (escape
    sequences, newlines, carriage returns, bidirectional overrides) are shown escaped,
    as ``\\x1b`` or ``\\u202e``, and a text longer than ``limit`` characters is cut
    with its length noted. Everything that echoes a file's content goes through here."""
    s = str(text)
    if limit is not None and len(s) > limit:
        s = f"{s[:limit]}... ({len(s):,} characters)"
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in s)


class MhriError(Exception):
    """Base of every user-facing error. ``str(err)`` is the one line shown."""

    exit_code = 2

    def __init__(self, what: str, where: str | None = None, hint: str | None = None):
        self.what = what
        self.where = where
        self.hint = hint
        super().__init__(self.format())

    def format(self) -> str:
        # One line, always: messages of other libraries quoted in ``what`` may hold newlines.
        what = printable(" ".join(str(self.what).split()), MAX_PART_CHARS)
        where = printable(self.where, MAX_PART_CHARS) if self.where else None
        parts = [f"{where}: {what}" if where else what]
        if self.hint:
            parts.append(printable(self.hint, MAX_PART_CHARS))
        return " — ".join(parts)


class LogError(MhriError):
    """A session log that cannot be read or does not follow the log format."""


class InputError(MhriError):
    """Bad files given to an importer, or bad command-line input."""


class ModelError(MhriError):
    """A model file that is not a checkpoint or does not fit the logs."""


class OutputError(MhriError):
    """An output path that cannot or must not be written (see ``mhri_replay.core.outputs``)."""


class ConfigError(MhriError):
    """A setting out of its range: a command-line option, or a value in a model file."""


class LlmError(MhriError):
    """A language-model method that cannot be set up: its endpoint, model or prompt."""
