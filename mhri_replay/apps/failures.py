"""Every wrong response decision across a corpus, ranked.

\b
Examples:
    mhri-replay failures corpus/ --model model.pt
    mhri-replay failures mhri_replay/sample_logs/ --out failures.parquet --save worst.rrd --top 5
    mhri-replay failures 'fleet/2026-12-*/*.mcap' day.txt --workers 2
    mhri-replay failures s3://bucket/day/ --ray ray://head:10001

Any method (--model SPEC: a network, a rule, a predictions table, the LLM, your own
class) runs over the corpus like `eval` (a network one session a task, on a local
process pool or on Ray; the others in this process); a failure is a scored utterance whose response
decision is not the
annotated one. They are ranked with the confident mistakes first: by the probability
the method gave its wrong decision, highest first (ties: the lowest probability of the
right one). The table lists the first `--top`; `--out` writes them all (Parquet);
`--save` writes one Rerun recording of the worst `--top`, to open with `rerun`: one
step of its `failure` timeline a failure, in the order listed (across sessions), each
with its card, both cameras at its decision, the transcript around it and the response
probabilities of its window.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import click

from mhri_replay.apps.options import BY_HELP, MODEL_HELP, run_options
from mhri_replay.core.errors import InputError
from mhri_replay.engine.failures import MAX_TOP, format_table, rank_failures
from mhri_replay.engine.runner import RunConfig


@click.command("failures", help=__doc__)
@click.argument("corpus", nargs=-1, required=True)
@click.option("--model", "model_spec", default=None, metavar="SPEC", help=MODEL_HELP)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    help="Write every failure, ranked, to this .parquet file.",
)
@click.option(
    "--top",
    type=int,
    default=20,
    show_default=True,
    help="Failures listed, and recorded with --save.",
)
@click.option(
    "--save",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the worst --top failures, with their context, to this .rrd.",
)
@click.option("--by", "by", multiple=True, metavar="KEY", help=BY_HELP)
@run_options
def failures_command(corpus, model_spec, out, top, save, by, run: RunConfig) -> int:
    import pyarrow.parquet as pq

    from mhri_replay.apps.tables import print_slices
    from mhri_replay.core.outputs import atomic_path, check_output
    from mhri_replay.engine.corpus_eval import ROWS_ARE, score_methods
    from mhri_replay.engine.methods import local_files, resolve_methods, spec_files
    from mhri_replay.engine.results import check_slices
    from mhri_replay.logs.corpus import local_inputs

    if not 1 <= top <= MAX_TOP:
        raise InputError(
            f"--top {top} (1 to {MAX_TOP})", "--top", "give how many of the worst failures to list"
        )
    if out is not None and out.suffix != ".parquet":
        raise InputError(
            f"'{out.name}' is not a .parquet file name", "--out", "give a path ending in .parquet"
        )
    if save is not None and save.suffix != ".rrd":
        raise InputError(
            f"'{save.name}' is not an .rrd file name", "--save", "give a path ending in .rrd"
        )
    check_slices(by)
    by = tuple(dict.fromkeys(by))
    inputs = local_inputs(corpus, *spec_files([model_spec]))
    for target, where in ((out, "--out"), (save, "--save")):
        if target is not None:
            check_output(target, inputs, where=where)
    method = resolve_methods([model_spec])[0]
    inputs = [*inputs, *local_files([method])]
    with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
        rows = Path(tmp) / "rows.parquet"
        report, table = score_methods([method], list(corpus), rows, run, by=by)
        if report is not None:
            click.echo(report.line(ROWS_ARE), err=True)
        done = table["logs"]
        ranked = rank_failures(rows, method.name)
    n_scored = table["methods"][method.name]["n"]
    click.echo(
        f"{ranked.num_rows} failures of {method.name} in {n_scored} scored utterances "
        f"of {done} sessions; the {min(top, ranked.num_rows)} most confident:"
    )
    click.echo(format_table(ranked, top))
    if by:
        table["slices"] = [r for r in table["slices"] if r["method"] == method.name]
        print_slices(table)
    if (line := method.report()) is not None:
        click.echo(line)
    if out is not None:
        with atomic_path(out, inputs, where="--out") as tmp_out:
            pq.write_table(ranked, tmp_out)
        click.echo(f"wrote {out}")
    if save is not None and ranked.num_rows:
        from mhri_replay.engine.failures import replay_worst
        from mhri_replay.logs.corpus import is_uri
        from mhri_replay.viz.replayer import write_worst

        worst = ranked.slice(0, top)
        logs = [e for e in dict.fromkeys(worst.column("log").to_pylist()) if not is_uri(e)]
        with replay_worst(method, worst) as failures:
            click.echo(f"saved {write_worst(failures, save, logs)}")
    return 0


__all__ = ["failures_command"]
