"""Every wrong response decision across a corpus, ranked.

\b
Examples:
    mhri-replay failures corpus/ --model model.pt
    mhri-replay failures mhri_replay/sample_logs/ --out failures.parquet --save worst.rrd --top 5
    mhri-replay failures 'fleet/2026-12-*/*.mcap' day.txt --workers 2
    mhri-replay failures s3://bucket/day/ --ray ray://head:10001

The model runs over the corpus like `eval` (one session a task, on a local process
pool or on Ray); a failure is a scored utterance whose response decision is not the
annotated one. They are ranked with the confident mistakes first: by the probability
the model gave its wrong decision, highest first (ties: the lowest probability of the
right one). The table lists the first `--top`; `--out` writes them all (Parquet);
`--save` writes one Rerun recording of the worst `--top`, each session with only
those failures and the utterance before each (what led to it), to open with `rerun`.
"""

from __future__ import annotations

import tempfile
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

import click
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from mhri_replay.apps.options import MODEL_HELP, run_options
from mhri_replay.core.errors import InputError
from mhri_replay.core.vocabulary import GAZE_CATEGORY_NAMES, failure_kind
from mhri_replay.engine.runner import LOG_COLUMN, RunConfig

COLUMNS = ("rank", LOG_COLUMN, "session", "utterance_id", "index", "start_s", "end_s", "text",
           "kind", "gaze_category", "response_true", "response_pred", "response_p",
           "response_true_p", "failure")
MAX_TOP = 10_000  # recordings of more failures than this are no longer looked at


def rank_failures(rows: str | Path, method: str) -> pa.Table:
    """The wrong response decisions of ``method`` in a runner's table, ranked (see the
    module docstring), with their ``rank`` (1 = worst) and ``kind``. Only the failures
    are read into memory."""
    read = [c for c in COLUMNS if c not in ("rank", "kind")]
    t = pq.read_table(rows, columns=read,
                      filters=(pc.field("method") == method) & (pc.field("correct") == False))  # noqa: E712
    t = t.sort_by([("response_p", "descending"), ("response_true_p", "ascending"),
                   (LOG_COLUMN, "ascending"), ("index", "ascending")])
    kinds = [failure_kind(tr, pr) for tr, pr in zip(t.column("response_true").to_pylist(),
                                                    t.column("response_pred").to_pylist(),
                                                    strict=True)]
    t = t.add_column(0, "rank", pa.array(range(1, t.num_rows + 1), pa.int64()))
    t = t.append_column("kind", pa.array(kinds, pa.string()))
    return t.select(list(COLUMNS))


def format_table(t: pa.Table, top: int) -> str:
    head = t.slice(0, top).to_pylist()
    lines = [f"{'rank':>5} {'session':<16} {'utterance':<10} {'kind':<30} {'gaze':<15} "
             f"{'conf':>5} {'annotated -> decided':<22} text"]
    for r in head:
        gaze = GAZE_CATEGORY_NAMES.get(r["gaze_category"], r["gaze_category"] or "-")
        text = r["text"] if len(r["text"]) <= 40 else r["text"][:39] + "…"
        lines.append(f"{r['rank']:>5} {r['session'][:16]:<16} {r['utterance_id'][:10]:<10} "
                     f"{r['kind']:<30} {gaze:<15} {r['response_p']:5.2f} "
                     f"{r['response_true'] + ' -> ' + r['response_pred']:<22} {text}")
    return "\n".join(lines)


def save_worst(lm, worst: pa.Table, out: Path) -> Path:
    """One .rrd of the sessions of ``worst``, each holding only its failures of ``worst``
    and the utterance before each (``SessionReplay.context``), worst session first."""
    from mhri_replay.core.outputs import atomic_path
    from mhri_replay.logs.corpus import is_uri, local_log
    from mhri_replay.logs.reader import SessionLog
    from mhri_replay.viz.replayer import replay_session, write_rrd

    chosen: dict[str, set[str]] = {}
    for entry, uid in zip(worst.column(LOG_COLUMN).to_pylist(),
                          worst.column("utterance_id").to_pylist(), strict=True):
        chosen.setdefault(entry, set()).add(uid)
    with ExitStack() as stack:
        replays = []
        for entry, uids in chosen.items():
            log = SessionLog(stack.enter_context(local_log(entry)))
            r, _ = replay_session(lm, log)
            r.utterances = [u if u.utterance.id in uids else replace(u, failure="")
                            for u in r.utterances]
            replays.append(r)
        with atomic_path(out, inputs=[e for e in chosen if not is_uri(e)],
                         where="--save") as tmp:
            write_rrd(replays, tmp, failures_only=True)
    return out


@click.command("failures", help=__doc__)
@click.argument("corpus", nargs=-1, required=True)
@click.option("--model", "model_path", type=click.Path(dir_okay=False), help=MODEL_HELP)
@click.option("--out", type=click.Path(path_type=Path),
              help="Write every failure, ranked, to this .parquet file.")
@click.option("--top", type=int, default=20, show_default=True,
              help="Failures listed, and recorded with --save.")
@click.option("--save", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the worst --top failures, with their context, to this .rrd.")
@run_options
def failures_command(corpus, model_path, out, top, save, run: RunConfig) -> int:
    from mhri_replay.core.outputs import atomic_path, check_output
    from mhri_replay.engine.corpus_eval import score_corpus
    from mhri_replay.logs.corpus import local_inputs
    from mhri_replay.model.checkpoint import load_checkpoint

    if not 1 <= top <= MAX_TOP:
        raise InputError(f"--top {top} (1 to {MAX_TOP})", "--top",
                         "give how many of the worst failures to list")
    if out is not None and out.suffix != ".parquet":
        raise InputError(f"'{out.name}' is not a .parquet file name", "--out",
                         "give a path ending in .parquet")
    if save is not None and save.suffix != ".rrd":
        raise InputError(f"'{save.name}' is not an .rrd file name", "--save",
                         "give a path ending in .rrd")
    inputs = local_inputs(corpus, model_path)
    for target, where in ((out, "--out"), (save, "--save")):
        if target is not None:
            check_output(target, inputs, where=where)
    lm = load_checkpoint(model_path)
    with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
        rows = Path(tmp) / "rows.parquet"
        report, table = score_corpus(lm, list(corpus), rows, run)
        ranked = rank_failures(rows, lm.name)
    n_scored = table["methods"][lm.name]["n"]
    click.echo(report.line(), err=True)
    click.echo(f"{ranked.num_rows} failures of model {lm.name} in {n_scored} scored utterances "
               f"of {report.done} sessions; the {min(top, ranked.num_rows)} most confident:")
    click.echo(format_table(ranked, top))
    if out is not None:
        with atomic_path(out, inputs, where="--out") as tmp_out:
            pq.write_table(ranked, tmp_out)
        click.echo(f"wrote {out}")
    if save is not None and ranked.num_rows:
        click.echo(f"saved {save_worst(lm, ranked.slice(0, top), save)}")
    return 0


__all__ = ["failures_command", "rank_failures"]
