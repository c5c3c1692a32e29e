"""``mhri-replay eval``: a model (and the LLM method) scored on logs (``engine.evaluate``
and ``engine.corpus_eval``): Table I, per-utterance rows as CSV or Parquet."""

from __future__ import annotations

from pathlib import Path

import click

from mhri_replay.apps.options import BY_HELP, LLM_HELP, MODEL_HELP, llm_options, run_options
from mhri_replay.apps.tables import (
    PREDICTION_SUFFIXES,
    count,
    print_slices,
    print_table,
    write_predictions_csv,
)
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import check_output, json_text, write_text
from mhri_replay.engine.runner import RunConfig
from mhri_replay.logs.corpus import local_inputs

EVAL_HELP = (
    """Evaluate a model on logs: the paper's Table I.

\b
Examples:
    mhri-replay eval corpus/ --model model.pt
    mhri-replay eval mhri_replay/sample_logs/ --json table.json --predictions preds.csv
    mhri-replay eval convo*.mcap --hide-speaker      speaker unknown to the model
    mhri-replay eval 'fleet/*/*.mcap' day.txt --workers 2 --predictions rows.parquet
    mhri-replay eval s3://bucket/day/ --ray                 a local Ray cluster
    mhri-replay eval s3://bucket/day/ --ray=ray://head:10001
    mhri-replay eval corpus/ --llm                 the model and the offline LLM, side by side
    mhri-replay eval mhri_replay/sample_logs/ --model rule:text --by scenario
    mhri-replay eval mhri_replay/sample_logs/ --model predictions:preds.csv
                                                   a table written before, scored again
    mhri-replay eval corpus/ --model default --model python:mymethods:Mine
    mhri-replay eval corpus/ --llm-url http://127.0.0.1:8080/v1 --llm-model smollm2

--model SPEC takes any method (docs/methods.md); a single network runs on the corpus
runner below, other methods and several methods run in this process. --by KEY breaks
Table I down by scenario, group_size, transcript, video, gaze_category or any
session-metadata key, with the counts. A table of predictions (predictions:FILE) keeps
the times it holds: Table I marks them as the file's (*), not measured in this run.

The corpus is folders, globs, list files (.txt: one log a line) and logs, local or as
URIs pyarrow understands (s3://...). One session a task on a local process pool (one
worker a CPU unless --workers says; a corpus of fewer than two logs a worker runs in
this process unless --workers or --ray is given) or on Ray; the result rows stream into
one Parquet table: a row an utterance and method (every utterance for the method, the
scored ones for each baseline). A damaged log, or a worker that dies, is reported in one line and
skipped; the rest is scored. With the LLM method the logs run in this process, the
model and the LLM one log after the other, so both are timed in the same run.

A scored utterance is a human utterance with an annotation. AC (G != L) is the
response accuracy on misaligned ones (Look w/o Speak, Speak w/o Look), AC (G = L) on
aligned ones (Consistency), AC on all scored utterances: an average over utterances,
not the mean of the two columns. A decision is right when it names exactly the
annotated set (or "none"). The table also has the gaze if-then rule and the majority
class of the training set, speaker accuracy and listener F1 of the scene recognition,
and the median and 99th percentile time a decision (model: the network's step, total:
with feature extraction; for an LLM: the answer's round trip, total: with building the
prompt), all measured in the same run.
"""
    + LLM_HELP
)


@click.command("eval", help=EVAL_HELP)
@click.argument("corpus", nargs=-1, required=True)
@click.option(
    "--model",
    "model_specs",
    multiple=True,
    metavar="SPEC",
    help=MODEL_HELP + " Repeat it to score several side by side.",
)
@click.option("--json", "json_path", type=click.Path(), help="Write the table.")
@click.option(
    "--predictions",
    type=click.Path(),
    help="Write the per-utterance result table (.csv or .parquet; "
    "docs/results.md), which --model predictions:FILE reads back.",
)
@click.option(
    "--hide-speaker",
    is_flag=True,
    help="Leave the transcript's speaker out of the model's inputs (as if the "
    "transcript did not say who spoke).",
)
@click.option("--by", "by", multiple=True, metavar="KEY", help=BY_HELP)
@run_options
@llm_options
def eval_command(
    corpus, model_specs, json_path, predictions, hide_speaker, by, run: RunConfig, llm_config
) -> int:
    import tempfile

    from mhri_replay.engine.corpus_eval import ROWS_ARE, score_methods
    from mhri_replay.engine.methods import local_files, resolve_methods, spec_files
    from mhri_replay.engine.results import check_slices

    if predictions and not predictions.endswith(PREDICTION_SUFFIXES):
        raise InputError(
            f"unknown predictions format: {predictions}",
            "--predictions",
            "end the file name in .csv or .parquet",
        )
    check_slices(by)
    by = tuple(dict.fromkeys(by))
    inputs = local_inputs(corpus, *spec_files(model_specs))  # none may be an output
    for target, where in ((json_path, "--json"), (predictions, "--predictions")):
        if target:
            check_output(target, inputs, where=where)
    methods = resolve_methods(model_specs or [None], llm_config, hide_speaker)
    for target, where in ((json_path, "--json"), (predictions, "--predictions")):
        if target:
            check_output(target, [*inputs, *local_files(methods)], where=where)
    title = " and ".join(m.name for m in methods)
    with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
        direct = predictions is not None and predictions.endswith(".parquet")
        rows = Path(predictions) if direct else Path(tmp) / "rows.parquet"
        report, table = score_methods(methods, list(corpus), rows, run, hide_speaker, by)
        if report is not None:
            click.echo(report.line(ROWS_ARE), err=True)
        print_table(table, f"{title} on {count(table['logs'], 'log')}")
        for m in methods:
            if (line := m.report()) is not None:
                click.echo(line)
        if json_path:
            write_text(json_path, json_text(table), where="--json")
            click.echo(f"wrote {json_path}")
        if predictions and not direct:
            write_predictions_csv(rows, predictions)
        if predictions:
            click.echo(f"wrote {predictions}")
        if table.get("slices"):
            print_slices(table)
    return 0
