"""``mhri-replay diff``: compare two models, or a model and the LLM method, on the same logs.

For both (an LLM's failed answers count as wrong): the paper's accuracies by gaze category; the utterances on which
their response decisions differ and which model is right on each; an exact McNemar
test on the paired right/wrong decisions (a two-sided binomial test on the
discordant pairs). A Rerun recording shows both side by side with the disagreements
flagged. ``diff_models()`` does the work; ``diff_command`` parses and prints.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from mhri_replay.apps.options import LLM_HELP, llm_options
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import check_output
from mhri_replay.logs.reader import find_logs
from mhri_replay.sample_logs import FOLDER as SAMPLE_LOGS

if TYPE_CHECKING:
    import pandas as pd

    from mhri_replay.llm.method import LlmMethod
    from mhri_replay.model.checkpoint import LoadedModel

@dataclass(frozen=True)
class McNemar:
    """Exact McNemar test: ``a_only`` pairs where only model a is right, ``b_only`` only b."""

    a_only: int
    b_only: int

    @property
    def p_value(self) -> float:
        from scipy.stats import binomtest

        n = self.a_only + self.b_only
        return 1.0 if n == 0 else float(binomtest(self.a_only, n, 0.5).pvalue)


@dataclass
class DiffResult:
    names: tuple[str, str]
    rows: pd.DataFrame  # one row per scored utterance: truth and both models' decisions
    tables: dict[str, dict[str, Any]]  # name -> table_one
    mcnemar: McNemar

    @property
    def disagreements(self) -> pd.DataFrame:
        return self.rows[self.rows.pred_a != self.rows.pred_b]

    def to_dict(self) -> dict[str, Any]:
        d = self.disagreements
        a, b = self.names
        return {
            "models": list(self.names), "tables": self.tables, "scored": len(self.rows),
            "disagreements": len(d),
            "right": {a: int((d.correct_a & ~d.correct_b).sum()),
                      b: int((d.correct_b & ~d.correct_a).sum()),
                      "neither": int((~d.correct_a & ~d.correct_b).sum())},
            "mcnemar": {"a_only": self.mcnemar.a_only, "b_only": self.mcnemar.b_only,
                        "p_value": self.mcnemar.p_value},
            "utterances": [{"session": r.session, "utterance_id": r.utterance_id,
                            "true": r.response_true, a: r.pred_a, b: r.pred_b,
                            "right": a if r.correct_a else b if r.correct_b else "neither"}
                           for r in d.itertuples()],
        }


def display_names(models: Sequence[LoadedModel | LlmMethod]) -> tuple[str, str]:
    a, b = (m.name for m in models)
    return (a, b) if a != b else (f"{a}-1", f"{b}-2")


def disagreement_text(names: tuple[str, str], true: str | None, a: str, b: str) -> str:
    text = f"{names[0]}: {a}, {names[1]}: {b}"
    if true is None:
        return text
    right = names[0] if a == true else names[1] if b == true else "neither"
    return f"{text}, annotated: {true} — right: {right}"


def diff_models(models: Sequence[LoadedModel | LlmMethod], logs: Sequence[str | Path],
                out: Path | None = None) -> DiffResult:
    """Both models on every log; with ``out``, also the side-by-side recording."""
    import pandas as pd

    from mhri_replay.engine.evaluate import table_one
    from mhri_replay.logs.reader import SessionLog
    from mhri_replay.viz.recording import new_recording, record_diff, save_recording
    from mhri_replay.viz.replayer import replay_session, write_rrd_parts

    names = display_names(models)
    paths = find_logs(logs)
    if not paths:
        raise InputError("no session logs given", "diff", "give .mcap files or folders")
    per_log, recordings = [], []
    for path in paths:
        log = SessionLog(path)
        results = [replay_session(m, log, tsne=False) for m in models]
        (ra, sa), (rb, sb) = results
        diffs = {ua.utterance.id: disagreement_text(names, ua.true_response, ua.response,
                                                    ub.response)
                 for ua, ub in zip(ra.utterances, rb.utterances, strict=True)
                 if ua.response != ub.response}
        recordings.append((ra, rb, diffs))
        if sa is None:
            click.echo(f"note: {log.where}: no annotations; its disagreements are recorded "
                       f"but not scored", err=True)
            continue
        per_log.append(pd.DataFrame({
            "session": sa.session, "utterance_id": sa.utterance_id,
            "gaze_category": sa.gaze_category, "aligned": sa.aligned,
            "response_true": sa.response_true, "pred_a": sa.response_pred,
            "pred_b": sb.response_pred, "correct_a": sa.correct.astype(bool),
            "correct_b": sb.correct.astype(bool)}))
    if not per_log:
        raise InputError("none of the logs has annotations; there is nothing to score",
                         " ".join(map(str, logs)), "diff models on annotated logs")
    rows = pd.concat(per_log, ignore_index=True)
    tables = {name: table_one(rows.assign(correct=rows[col]))
              for name, col in zip(names, ("correct_a", "correct_b"), strict=True)}
    test = McNemar(int((rows.correct_a & ~rows.correct_b).sum()),
                   int((rows.correct_b & ~rows.correct_a).sum()))
    if out is not None:
        def write(part: str, item) -> None:
            ra, rb, diffs = item
            rec = new_recording(f"diff:{ra.recording_id}:{rb.model}")
            save_recording(rec, part, lambda: record_diff(rec, (ra, rb), names, diffs,
                                                          several=len(recordings) > 1))

        write_rrd_parts(recordings, out, write, [*logs, *(m.path for m in models
                                                          if getattr(m, "path", None))])
    return DiffResult(names, rows, tables, test)


def format_report(result: DiffResult) -> str:
    d = result.to_dict()
    a, b = result.names
    cols = ("AC (G != L)", "AC (G = L)", "AC")
    lines = [f"{'model':<24}" + "".join(f"{c:>13}" for c in cols)]
    for name in result.names:
        t = result.tables[name]
        lines.append(f"{name:<24}" + "".join(
            f"{t[c]:12.1f}%" if t[c] is not None else f"{'-':>13}" for c in cols))
    lines.append(f"n = {d['scored']} scored utterances")
    lines.append("")
    lines.append(f"disagreements: {d['disagreements']}  ({a} right: {d['right'][a]}, "
                 f"{b} right: {d['right'][b]}, neither: {d['right']['neither']})")
    for u in d["utterances"]:
        lines.append(f"  {u['session']} {u['utterance_id']}: annotated {u['true']}, "
                     f"{a}: {u[a]}, {b}: {u[b]} — right: {u['right']}")
    m = d["mcnemar"]
    lines.append(f"exact McNemar: {a} only right {m['a_only']}, {b} only right {m['b_only']}, "
                 f"p = {m['p_value']:.4g}")
    return "\n".join(lines)


@click.command("diff", epilog=LLM_HELP)
@click.argument("logs", nargs=-1, type=click.Path(path_type=Path))
@click.option("--model", "models", multiple=True, type=click.Path(path_type=Path),
              help="A model (a .pt file, or 'default' for the one shipped in the package); "
                   "give two, or one with --llm [default with --llm: 'default'].")
@click.option("--save", type=click.Path(path_type=Path), default=None,
              help="Recording of both models side by side (default: diff_A_B.rrd here).")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON.")
@llm_options
def diff_command(logs: tuple[Path, ...], models: tuple[Path, ...], save: Path | None,
                 as_json: bool, llm_config) -> int:
    """Compare two models, or a model and the LLM method, on the same logs (default:
    the bundled sample logs).

    A second model: 'default' is the bundled one; the first example trains another
    on the sample logs in seconds (train on your own logs, or on a corpus from
    'record synth', for one worth comparing).

    \b
    Examples:
      mhri-replay train mhri_replay/sample_logs --epochs 2 --out b.pt   a second model
      mhri-replay diff --model default --model b.pt
      mhri-replay diff --model default --model b.pt corpus/ --save diff.rrd
      mhri-replay diff --model default --model b.pt --json > diff.json
      mhri-replay diff --llm corpus/             the bundled model against the offline LLM
      mhri-replay diff --model a.pt --llm-url http://127.0.0.1:8080/v1 --llm-model smollm2
    """
    from mhri_replay.llm.method import LlmMethod
    from mhri_replay.model.checkpoint import load_checkpoint

    wanted = 1 if llm_config is not None else 2
    if llm_config is not None and not models:
        models = (None,)  # the bundled model against the LLM
    if len(models) != wanted:
        raise InputError(f"{len(models)} models given", "--model",
                         "give exactly two: --model a.pt --model b.pt, or one with --llm")
    if save is not None and save.suffix != ".rrd":
        raise InputError(f"'{save.name}' is not an .rrd file name", "--save",
                         "give a path ending in .rrd")
    if not logs:
        logs = (SAMPLE_LOGS,)
    if save is not None:
        # before minutes of work; None is the bundled model
        check_output(save, [*find_logs(logs), *(m for m in models if m is not None)], "--save")
    loaded: list = [load_checkpoint(m) for m in models]
    if llm_config is not None:
        loaded.append(LlmMethod(llm_config))
    names = display_names(loaded)
    out = save or Path(f"diff_{names[0]}_{names[1]}.rrd".replace(":", "-"))
    result = diff_models(loaded, logs, out)
    if as_json:
        click.echo(json.dumps({**result.to_dict(), "recording": str(out)}, indent=2))
    else:
        click.echo(format_report(result))
        for m in loaded:
            if isinstance(m, LlmMethod):
                click.echo(f"{m.name} ({m.chat.where}): {m.stats.line()}")
        click.echo(f"saved {out}; open it with: rerun {out}")
    return 0


__all__ = ["DiffResult", "McNemar", "diff_command", "diff_models"]
