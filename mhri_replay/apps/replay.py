"""``mhri-replay SESSION.mcap``: replay session logs through a method in Rerun.

The command parses its options; ``engine.replay`` streams the logs through the method
(``--model SPEC``, ``engine.methods``) into records, ``viz.replayer`` draws them.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import click

from mhri_replay.apps.options import LLM_HELP, MODEL_HELP, llm_options
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import check_output
from mhri_replay.engine.methods import Method, local_files, resolve_methods, spec_files
from mhri_replay.engine.replay import (
    default_output,
    open_logs,
    replay_session,
    results_frame,
    summary,
)
from mhri_replay.engine.replay_records import SessionReplay
from mhri_replay.engine.results import RESULT_SUFFIXES, export_results
from mhri_replay.logs.corpus import local_inputs
from mhri_replay.logs.reader import SessionLog
from mhri_replay.viz.video import CAMERA_FORMATS

if TYPE_CHECKING:
    import pandas as pd

    from mhri_replay.model.loaded import LoadedModel


@dataclass
class ReplayResult:
    path: Path  # the Rerun recording
    sessions: list[SessionReplay]
    scores: pd.DataFrame | None  # scored utterances of the annotated logs; None if none is


def replay(
    logs: Sequence[SessionLog | str | Path],
    method: Method | LoadedModel | str | Path | None,
    out: str | Path,
    failures_only: bool = False,
    seed: int = 0,
    cameras: str = "auto",
) -> ReplayResult:
    """Replay ``logs`` through ``method`` (a loaded network is its method; a SPEC as
    ``--model`` takes it; None: the default model) into the Rerun recording ``out``; ``cameras`` as
    ``write_rrd``."""
    import pandas as pd

    from mhri_replay.engine.methods import as_method
    from mhri_replay.viz.replayer import write_rrd

    if method is None or isinstance(method, str | Path):  # a --model SPEC
        method = resolve_methods([method])[0]
    method = as_method(method)
    opened = [x if isinstance(x, SessionLog) else SessionLog(x) for x in logs]
    for log in opened:  # every log refused or accepted before any work
        method.check(log)
    results = [replay_session(method, log, seed) for log in opened]
    scored = [scores for _, scores in results if scores is not None]
    sessions = [r for r, _ in results]
    return ReplayResult(
        write_rrd(sessions, Path(out), failures_only, cameras),
        sessions,
        pd.concat(scored, ignore_index=True) if scored else None,
    )


@click.command("replay", epilog=LLM_HELP)
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--model", "model_spec", default=None, metavar="SPEC", help=MODEL_HELP)
@click.option(
    "--save",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the recording to this .rrd file.",
)
@click.option("--serve", is_flag=True, help="Serve the web viewer on 127.0.0.1.")
@click.option(
    "--web-port",
    type=click.IntRange(1, 65535),
    default=9090,
    show_default=True,
    help="Port of the web viewer (--serve).",
)
@click.option(
    "--grpc-port",
    type=click.IntRange(1, 65535),
    default=9876,
    show_default=True,
    help="Port the web viewer reads the recording from (--serve).",
)
@click.option(
    "--export",
    "export_path",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the per-utterance result table (.parquet or .csv; docs/results.md).",
)
@click.option(
    "--failures-only",
    is_flag=True,
    help="Log only the failure cases and the utterance before each; with "
    "--export, export only the failures.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the t-SNE placement.")
@click.option(
    "--cameras",
    type=click.Choice(CAMERA_FORMATS),
    default="auto",
    show_default=True,
    help="The cameras in the recording: an H.264 stream a camera (small, quick to "
    "open), the log's JPEG frames as they are, or auto: video for frames of "
    "320x240 and larger, JPEG below (small frames show sooner as JPEG).",
)
@llm_options
def replay_command(
    logs: tuple[Path, ...],
    model_spec: str | None,
    save: Path | None,
    serve: bool,
    web_port: int,
    grpc_port: int,
    export_path: Path | None,
    failures_only: bool,
    seed: int,
    cameras: str,
    llm_config,
) -> int:
    """Replay session logs through a method (a model, a rule, the LLM, a table of
    predictions, your own class) in Rerun.

    \b
    Examples:
      mhri-replay mhri_replay/sample_logs/task_01.mcap
      mhri-replay mhri_replay/sample_logs/ --model default --save replay.rrd
      mhri-replay session.mcap --serve            web viewer on 127.0.0.1:9090
      mhri-replay mhri_replay/sample_logs/task_02.mcap --export results.csv --failures-only
      mhri-replay mhri_replay/sample_logs/task_01.mcap --model rule:text --save text.rrd
      mhri-replay mhri_replay/sample_logs/ --model predictions:results.parquet
      mhri-replay mhri_replay/sample_logs/task_01.mcap --llm --save llm.rrd
                                 the offline LLM's decisions; its failures, unparseable
                                 answers and time-outs included, under failures/
      mhri-replay session.mcap --llm-url http://127.0.0.1:8080/v1 --llm-model smollm2

    \b
    With a display the native viewer opens; with none and neither --save nor
    --serve, the recording is saved next to the first log.
    """
    from mhri_replay.viz.viewer import (
        check_ports,
        has_display,
        open_native,
        serve_until_interrupted,
    )

    if save is not None and save.suffix != ".rrd":
        raise InputError(
            f"'{save.name}' is not an .rrd file name", "--save", "give a path ending in .rrd"
        )
    if export_path is not None and export_path.suffix not in RESULT_SUFFIXES:
        raise InputError(
            f"cannot export to '{export_path.suffix}'",
            "--export",
            f"use a file name ending in {' or '.join(RESULT_SUFFIXES)}",
        )
    if serve:
        check_ports(web_port, grpc_port)  # before minutes of work
    asked = llm_config is not None and llm_config.asked  # --llm, --llm-url, --llm-model
    if asked and model_spec is not None:
        raise InputError(
            "both --model and an LLM option given",
            "--model",
            "replay one method at a time; `mhri-replay diff --model "
            f"{model_spec} --llm` shows both side by side",
        )
    for target, option in ((save, "--save"), (export_path, "--export")):
        if target is not None:
            check_output(target, local_inputs(logs, *spec_files([model_spec])), option)
    opened = open_logs(logs, click.echo)  # logs first: a wrong path is cheaper to report
    method = resolve_methods([] if asked else [model_spec], llm_config)[0]
    for target, option in ((save, "--save"), (export_path, "--export")):
        if target is not None:  # the method's own files (a table) are no output either
            check_output(target, [*local_inputs(logs), *local_files([method])], option)
    for note in method.notes():
        click.echo(f"note: {note}", err=True)

    with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
        live = save is None and not serve and has_display()
        if save is not None:
            out = save
        elif serve:
            out = Path(tmp) / default_output(opened).name
        elif live:
            # The viewer reads the file after this command returns, so it outlives tmp.
            out = Path(tempfile.gettempdir()) / default_output(opened).name
        else:
            out = default_output(opened)
        result = replay(opened, method, out, failures_only, seed, cameras)
        click.echo(summary(result.scores))
        if (line := method.report()) is not None:
            click.echo(line)
        if export_path is not None:
            rows = results_frame(result.sessions)
            if failures_only:  # the failures alone, as the recording shows them
                rows = rows[rows.failure != ""]
            click.echo(f"results: {export_results(rows, export_path, logs)}")
        if serve:
            serve_until_interrupted(out, click.echo, web_port, grpc_port)
        elif live:
            open_native(out)
            click.echo(f"opened {out} in the Rerun viewer")
        else:
            click.echo(f"saved {out}")
            if save is None:
                click.echo(
                    f"open it with: rerun {out}   (or replay with --serve for the web "
                    "viewer on 127.0.0.1)"
                )
    return 0
