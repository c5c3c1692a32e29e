"""``mhri-replay eval``: a model (and the LLM method) scored on logs (``engine.evaluate``
and ``engine.corpus_eval``): Table I, per-utterance rows as CSV or Parquet."""

from __future__ import annotations

import json
from pathlib import Path

import click

from mhri_replay.apps.options import LLM_HELP, MODEL_HELP, llm_options, run_options
from mhri_replay.apps.tables import (
    PREDICTION_SUFFIXES,
    print_table,
    write_outputs,
    write_predictions_csv,
)
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import check_output, write_text
from mhri_replay.engine.evaluate import evaluate_logs
from mhri_replay.engine.runner import RunConfig
from mhri_replay.llm.method import LlmMethod
from mhri_replay.logs.corpus import local_inputs
from mhri_replay.model.checkpoint import load_checkpoint

EVAL_HELP = """Evaluate a model on logs: the paper's Table I.

\b
Examples:
    mhri-replay eval corpus/ --model model.pt
    mhri-replay eval mhri_replay/sample_logs/ --json table.json --predictions preds.csv
    mhri-replay eval convo*.mcap --hide-speaker      speaker unknown to the model
    mhri-replay eval 'fleet/*/*.mcap' day.txt --workers 2 --predictions rows.parquet
    mhri-replay eval s3://bucket/day/ --ray                 a local Ray cluster
    mhri-replay eval s3://bucket/day/ --ray=ray://head:10001
    mhri-replay eval corpus/ --llm                 the model and the offline LLM, side by side
    mhri-replay eval corpus/ --llm-url http://127.0.0.1:8080/v1 --llm-model smollm2

The corpus is folders, globs, list files (.txt: one log a line) and logs, local or as
URIs pyarrow understands (s3://...). One session a task on a local process pool (one
worker a CPU unless --workers says) or on Ray; the per-utterance rows stream into one
Parquet table. A damaged log, or a worker that dies, is reported in one line and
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
""" + LLM_HELP


@click.command("eval", help=EVAL_HELP)
@click.argument("corpus", nargs=-1, required=True)
@click.option("--model", "model_path", type=click.Path(dir_okay=False), help=MODEL_HELP)
@click.option("--json", "json_path", type=click.Path(), help="Write the table.")
@click.option("--predictions", type=click.Path(),
              help="Write per-utterance predictions (.csv or .parquet).")
@click.option("--hide-speaker", is_flag=True,
              help="Leave the transcript's speaker out of the model's inputs (as if the "
                   "transcript did not say who spoke).")
@run_options
@llm_options
def eval_command(corpus, model_path, json_path, predictions, hide_speaker, run: RunConfig,
                 llm_config) -> int:
    import tempfile

    from mhri_replay.engine.corpus_eval import score_corpus

    if predictions and not predictions.endswith(PREDICTION_SUFFIXES):
        raise InputError(f"unknown predictions format: {predictions}", "--predictions",
                         "end the file name in .csv or .parquet")
    inputs = local_inputs(corpus, model_path)  # none may be an output
    for target, where in ((json_path, "--json"), (predictions, "--predictions")):
        if target:
            check_output(target, inputs, where=where)
    lm = load_checkpoint(model_path)
    if llm_config is not None:
        # The LLM beside the model, in this process: both timed in the same run, and one
        # loaded language model (or one endpoint) serves every log.
        llm = LlmMethod(llm_config)
        df, table = evaluate_logs(lm, list(corpus), llm, hide_speaker)
        print_table(table, f"model {lm.name} and {llm.name} on {table['logs']} logs")
        click.echo(f"{llm.name} ({llm.chat.where}, prompt {llm.template.name}): "
                   f"{llm.stats.line()}")
        write_outputs(table, df, json_path, predictions)
        return 0
    with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
        direct = predictions is not None and predictions.endswith(".parquet")
        rows = Path(predictions) if direct else Path(tmp) / "rows.parquet"
        report, table = score_corpus(lm, list(corpus), rows, run, hide_speaker)
        click.echo(report.line(), err=True)
        print_table(table, f"model {lm.name} on {table['logs']} logs")
        if json_path:
            write_text(json_path, json.dumps(table, indent=2), where="--json")
            click.echo(f"wrote {json_path}")
        if predictions and not direct:
            write_predictions_csv(rows, predictions)
        if predictions:
            click.echo(f"wrote {predictions}")
    return 0
