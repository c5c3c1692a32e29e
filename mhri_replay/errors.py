"""One error base class for everything a user can get wrong.

Each error carries what was wrong, where (file, topic, line, utterance) and what to
do; the command line prints it as one line and exits with its ``exit_code``.
"""

from __future__ import annotations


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
        what = " ".join(self.what.split())
        parts = [f"{self.where}: {what}" if self.where else what]
        if self.hint:
            parts.append(self.hint)
        return " — ".join(parts)


class LogError(MhriError):
    """A session log that cannot be read or does not follow the log format."""


class InputError(MhriError):
    """Bad files given to an importer, or bad command-line input."""


class ModelError(MhriError):
    """A model file that is not a checkpoint or does not fit the logs."""


class OutputError(MhriError):
    """An output path that cannot or must not be written (see ``mhri_replay.outputs``)."""


class ConfigError(MhriError):
    """A setting out of its range: a command-line option, or a value in a model file."""


class LlmError(MhriError):
    """A language-model method that cannot be set up: its endpoint, model or prompt."""
