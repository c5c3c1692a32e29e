"""``mhri-replay SESSION.mcap``: replay session logs through the model in Rerun.

The command parses its options and calls ``mhri_replay.viz.replayer.replay``, which
does the work and returns the .rrd path.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import click

from mhri_replay.apps.options import LLM_HELP, MODEL_HELP, llm_options
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import check_output
from mhri_replay.llm.method import LlmMethod
from mhri_replay.logs.corpus import local_inputs
from mhri_replay.model.checkpoint import LoadedModel, load_checkpoint
from mhri_replay.viz.replayer import (
    RESULT_SUFFIXES,
    default_output,
    export_results,
    open_logs,
    replay,
    results_frame,
    summary,
)
from mhri_replay.viz.video import CAMERA_FORMATS


@click.command("replay", epilog=LLM_HELP)
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--model", "model_path", type=click.Path(path_type=Path), default=None,
              help=MODEL_HELP)
@click.option("--save", type=click.Path(path_type=Path), default=None,
              help="Write the recording to this .rrd file.")
@click.option("--serve", is_flag=True, help="Serve the web viewer on 127.0.0.1.")
@click.option("--web-port", type=click.IntRange(1, 65535), default=9090, show_default=True,
              help="Port of the web viewer (--serve).")
@click.option("--grpc-port", type=click.IntRange(1, 65535), default=9876, show_default=True,
              help="Port the web viewer reads the recording from (--serve).")
@click.option("--export", "export_path", type=click.Path(path_type=Path), default=None,
              help="Write per-utterance results (.parquet or .csv).")
@click.option("--failures-only", is_flag=True,
              help="Log only the failure cases and the utterance before each; with "
                   "--export, export only the failures.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the t-SNE placement.")
@click.option("--cameras", type=click.Choice(CAMERA_FORMATS), default="auto", show_default=True,
              help="The cameras in the recording: an H.264 stream a camera (small, quick to "
                   "open), the log's JPEG frames as they are, or auto: video for frames of "
                   "320x240 and larger, JPEG below (encoding small frames costs more time "
                   "than it saves).")
@llm_options
def replay_command(logs: tuple[Path, ...], model_path: Path | None, save: Path | None,
                   serve: bool, web_port: int, grpc_port: int, export_path: Path | None,
                   failures_only: bool, seed: int, cameras: str, llm_config) -> int:
    """Replay session logs through a model (or the LLM method) in Rerun.

    \b
    Examples:
      mhri-replay mhri_replay/sample_logs/task_01.mcap
      mhri-replay mhri_replay/sample_logs/ --model default --save replay.rrd
      mhri-replay session.mcap --serve            web viewer on 127.0.0.1:9090
      mhri-replay mhri_replay/sample_logs/task_02.mcap --export results.csv --failures-only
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
        raise InputError(f"'{save.name}' is not an .rrd file name", "--save",
                         "give a path ending in .rrd")
    if export_path is not None and export_path.suffix not in RESULT_SUFFIXES:
        raise InputError(f"cannot export to '{export_path.suffix}'", "--export",
                         f"use a file name ending in {' or '.join(RESULT_SUFFIXES)}")
    if serve:
        check_ports(web_port, grpc_port)  # before minutes of work
    for target, option in ((save, "--save"), (export_path, "--export")):
        if target is not None:
            check_output(target, local_inputs(logs, model_path), option)
    opened = open_logs(logs)  # logs first: a wrong path is cheaper to report than a model load
    if llm_config is not None:
        if model_path is not None:
            raise InputError("both --model and an LLM option given", "--model",
                             "replay one method at a time; `mhri-replay diff --model "
                             f"{model_path} --llm` shows both side by side")
        model: LoadedModel | LlmMethod = LlmMethod(llm_config)
    else:
        model = load_checkpoint(model_path)
    if isinstance(model, LoadedModel) and not model.reference:
        click.echo(f"note: {model.path}: the checkpoint has no t-SNE reference map; the "
                   f"replay has no t-SNE views", err=True)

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
        result = replay(opened, model, out, failures_only, seed, cameras)
        click.echo(summary(result.scores))
        if isinstance(model, LlmMethod):
            click.echo(f"{model.name} ({model.chat.where}): {model.stats.line()}")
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
                click.echo(f"open it with: rerun {out}   (or replay with --serve for the web "
                           "viewer on 127.0.0.1)")
    return 0
