"""The ``mhri-replay`` command.

    mhri-replay SESSION.mcap [MORE.mcap | DIR ...]   replay logs through the model in Rerun
    mhri-replay info SESSION.mcap                    what a log holds
    mhri-replay record synth --sessions 60 --out corpus/
    mhri-replay recover broken.mcap -o fixed.mcap
    mhri-replay train CORPUS --out model.pt
    mhri-replay eval CORPUS --model model.pt [--model rule:text ...]
    mhri-replay diff --model default --model b.pt [--model ...] [LOGS ...]
    mhri-replay failures CORPUS --model model.pt --save worst.rrd --top 20
    mhri-replay llm-server --port 8080
    mhri-replay fold model.pt --out model.safetensors

(``COMMANDS`` below has each one's line of help.)

Subcommands are imported when used, so ``info`` does not pay for torch. A bare path
as the first argument means ``replay``. User errors print one line and exit with 2.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator

import click

from mhri_replay import __version__
from mhri_replay.apps.lazy_group import LazyGroup
from mhri_replay.core.errors import MhriError

# name -> ("module:attribute", one-line help); each module owns its command.
COMMANDS = {
    "replay": (
        "mhri_replay.apps.replay:replay_command",
        "Replay session logs through a model in Rerun (the default command).",
    ),
    "info": ("mhri_replay.apps.info:info_command", "Show what a session log holds, with warnings."),
    "record": (
        "mhri_replay.apps.record:record_group",
        "Write session logs: synth, import, faces, export, capture, annotate, transcribe.",
    ),
    "recover": (
        "mhri_replay.apps.recover:recover_command",
        "Salvage the whole chunks of a cut-off or damaged log.",
    ),
    "train": (
        "mhri_replay.apps.train:train_command",
        "Train a whom-to-respond model on a corpus of logs.",
    ),
    "eval": (
        "mhri_replay.apps.eval:eval_command",
        "Score one or more methods on annotated logs: the paper's Table I.",
    ),
    "diff": (
        "mhri_replay.apps.diff:diff_command",
        "Compare two or more methods on the same logs, with a recording of where they disagree.",
    ),
    "llm-server": (
        "mhri_replay.apps.llm_server:llm_server_command",
        "Serve the offline language model on 127.0.0.1 (OpenAI-compatible).",
    ),
    "failures": (
        "mhri_replay.apps.failures:failures_command",
        "List every failure across a corpus, the confident mistakes first.",
    ),
    "fold": (
        "mhri_replay.apps.fold:fold_command",
        "Write a model's weights-only file, which loads without torch.",
    ),
}


def _looks_like_a_path(arg: str) -> bool:
    """A log, a folder, a glob, a list file or a URI, rather than a (mistyped) command:
    it exists, or has a path's marks (a separator, a suffix, a wildcard, a scheme)."""
    from pathlib import Path

    return any(ch in arg for ch in "/\\.*?[:~") or Path(arg).exists()


class MainGroup(LazyGroup):
    """A first argument that is no command means ``replay`` where it reads as a path;
    a bare word that is no command and no file is a mistyped command (``replays``)."""

    def resolve_command(self, ctx: click.Context, args: list[str]):
        if args and args[0] not in self.lazy_commands and not args[0].startswith("-"):
            if not _looks_like_a_path(args[0]):
                raise self.unknown(ctx, args[0], "command, file or folder")
            args = ["replay", *args]
        return super().resolve_command(ctx, args)


@click.group(
    cls=MainGroup, commands=COMMANDS, context_settings={"help_option_names": ["-h", "--help"]}
)
@click.version_option(__version__, prog_name="mhri-replay")
def cli() -> None:
    """Replay and analyse multi-party human-robot interaction sessions.

    \b
    Examples:
      mhri-replay mhri_replay/sample_logs/task_01.mcap          replay a session in Rerun
      mhri-replay info mhri_replay/sample_logs/task_01.mcap     what a log holds
      mhri-replay record synth --sessions 60 --seed 0 --out corpus/
      mhri-replay diff --model default --model b.pt  (b.pt: mhri-replay train ... --out b.pt)
    """


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised like Ctrl-C so that every command's cleanup runs (a
    served viewer stopped, temporary files and folders removed)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def stop_signals_raise() -> Iterator[None]:
    """While a command runs, SIGTERM and SIGHUP raise ``Stopped`` (once: a second signal
    during the cleanup does not cut it short). Only the main thread can set handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = False

    def handler(signum: int, _frame) -> None:
        nonlocal raised
        if not raised:
            raised = True
            raise Stopped(signum)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def clear_progress_bars() -> None:
    """Close the progress bars an error left open, so that its line starts a line of its
    own (a bar left by leave=False would otherwise have the error glued to it)."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        bar.close()


def main(argv: list[str] | None = None) -> int:
    try:
        with stop_signals_raise():
            rv = cli.main(args=argv, prog_name="mhri-replay", standalone_mode=False)
    except MhriError as e:
        clear_progress_bars()
        click.echo(f"error: {e}", err=True)
        return e.exit_code
    except click.exceptions.Exit as e:
        return e.exit_code
    except click.ClickException as e:
        e.show()
        return e.exit_code
    except click.Abort:
        click.echo("aborted", err=True)
        return 130
    except Stopped as e:
        clear_progress_bars()
        click.echo(f"stopped by {e}", err=True)
        return 128 + e.signum
    except KeyboardInterrupt:
        clear_progress_bars()
        click.echo("interrupted", err=True)
        return 130
    return rv if isinstance(rv, int) else 0


def run() -> None:
    sys.exit(main())
