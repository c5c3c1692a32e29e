"""``mhri-replay diff``: compare two or more methods on the same logs.

The comparison (``engine.compare``): accuracies side by side, pairwise exact McNemar
tests, the turns where the methods disagree and who is right; the recording
(``viz.replayer.write_diff``): every method's decision and probabilities against the
truth on one timeline.
"""

from __future__ import annotations

from pathlib import Path

import click

from mhri_replay.apps.options import BY_HELP, LLM_HELP, MODEL_HELP, llm_options
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import check_output, json_text
from mhri_replay.logs.reader import find_logs
from mhri_replay.sample_logs import FOLDER as SAMPLE_LOGS

MAX_NAME_BYTES = 255  # a file name's longest on ext4, XFS, APFS and NTFS


def default_recording(names: list[str]) -> Path:
    """``diff_A_B.rrd`` in this folder; the number of methods where the names would make
    a file name past ``MAX_NAME_BYTES`` (20 methods do)."""
    name = ("diff_" + "_".join(names) + ".rrd").replace(":", "-").replace("/", "-")
    if len(name.encode("utf-8", "surrogateescape")) > MAX_NAME_BYTES:
        name = f"diff_{len(names)}_methods.rrd"
    return Path(name)


@click.command("diff", epilog=LLM_HELP)
@click.argument("logs", nargs=-1, type=click.Path(path_type=Path))
@click.option(
    "--model",
    "models",
    multiple=True,
    metavar="SPEC",
    help=MODEL_HELP + " Give two or more, or one with --llm [default with --llm: 'default'].",
)
@click.option(
    "--save",
    type=click.Path(path_type=Path),
    default=None,
    help="Recording of the methods side by side (default: diff_A_B.rrd here).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON.")
@click.option("--by", "by", multiple=True, metavar="KEY", help=BY_HELP)
@llm_options
def diff_command(
    logs: tuple[Path, ...],
    models: tuple[str, ...],
    save: Path | None,
    as_json: bool,
    by: tuple[str, ...],
    llm_config,
) -> int:
    """Compare two or more methods on the same logs (default: the bundled sample logs).

    A second model: 'default' is the bundled one; the first example trains another
    on the sample logs in seconds (train on your own logs, or on a corpus from
    'record synth', for one worth comparing).

    \b
    Examples:
      mhri-replay train mhri_replay/sample_logs --epochs 2 --out b.pt   a second model
      mhri-replay diff --model default --model b.pt
      mhri-replay diff --model default --model rule:text --model predictions:preds.csv
      mhri-replay diff --model default --model b.pt corpus/ --save diff.rrd --by scenario
      mhri-replay diff --model default --model b.pt --json > diff.json
      mhri-replay diff --llm corpus/             the bundled model against the offline LLM
      mhri-replay diff --model a.pt --llm-url http://127.0.0.1:8080/v1 --llm-model smollm2
    """
    from mhri_replay.engine.compare import compare_methods, display_names, format_report
    from mhri_replay.engine.methods import local_files, resolve_methods, spec_files
    from mhri_replay.engine.results import check_slices
    from mhri_replay.viz.replayer import write_diff

    check_slices(by)
    asked = llm_config is not None and llm_config.asked  # --llm, --llm-url, --llm-model
    if asked and not models:
        models = ("default",)  # the bundled model against the LLM
    wanted = 1 if asked else 2
    if len(models) < wanted:
        n = len(models)
        raise InputError(
            f"{n} method{'' if n == 1 else 's'} given",
            "--model",
            "give two or more: --model default --model rule:text, or one with --llm",
        )
    if save is not None and save.suffix != ".rrd":
        raise InputError(
            f"'{save.name}' is not an .rrd file name", "--save", "give a path ending in .rrd"
        )
    if not logs:
        logs = (SAMPLE_LOGS,)
    if save is not None:  # before minutes of work
        check_output(save, [*find_logs(logs), *spec_files(models)], "--save")
    methods = resolve_methods(models, llm_config)
    names = display_names(methods)
    out = save or default_recording(names)
    inputs = [*find_logs(logs), *local_files(methods)]
    check_output(out, inputs, "--save")
    result = compare_methods(methods, logs, tuple(dict.fromkeys(by)), echo=click.echo)
    write_diff(result, out, inputs)
    if as_json:
        click.echo(json_text({**result.to_dict(), "recording": str(out)}))
    else:
        click.echo(format_report(result))
        if result.slices is not None:
            from mhri_replay.engine.slices import format_slices

            click.echo(format_slices(result.slices, list(dict.fromkeys(by))))
        for m in methods:
            if (line := m.report()) is not None:
                click.echo(line)
        click.echo(f"saved {out}; open it with: rerun {out}")
    return 0


__all__ = ["diff_command"]
