"""The LLM method beside the model: Table I and the time a decision, in one run.

    python bench/bench_llm.py --logs out/heldout/ [--sessions 10]
                              [--mpgt tests/data/real/mpgt --conversations 29]
                              [--llm-url http://127.0.0.1:8080/v1 --llm-model smollm2]
                              [--model m.pt] [--history 10] [--free] [--json out.json]

For each set of logs (simulated ones, and the real mpgt hospital conversations
imported as dialogue transcripts with ``--respond-from-next-turn``), the model and the
LLM decide every utterance, one log after the other in the same process; printed: AC
(G != L), AC (G = L), AC, the LLM's answers that named no class ("no decision"), and
the median and p99 seconds a decision of each (the model: its streaming step with
feature extraction; the LLM: the answer, with building the prompt), with their ratio,
and the exact McNemar test of the two on the same utterances (as ``diff`` does).
Answers are not cached unless ``--cache`` is given, so the times are measured here.
Without ``--llm-url`` the offline model runs in this process (one torch thread).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from mhri_replay.cli import main as cli
from mhri_replay.engine.compare import McNemar
from mhri_replay.engine.evaluate import evaluate_logs
from mhri_replay.llm.method import LlmConfig, LlmMethod
from mhri_replay.logs.reader import find_logs
from mhri_replay.model.checkpoint import load_checkpoint

MPGT_PEOPLE = "id,role,name,aliases\nA,human,left,LP;LC\nB,human,right,RP;RC\nrobot,robot,ARI,\n"


def import_mpgt(folder: Path, n: int, out: Path) -> list[Path]:
    """The first ``n`` conversations (convo1, convo2, ...) as logs, with the dialogue
    importer (docs/import.md): 2.5 s turns, 0.5 s gaps, responses from the next turn."""
    people = out / "mpgt_people.csv"
    people.write_text(MPGT_PEOPLE)
    logs = []
    for k in range(1, n + 1):
        src, dst = folder / f"convo{k}.txt", out / f"convo{k}.mcap"
        rc = cli(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "640x480@10",
                "-t",
                str(src),
                "--respond-from-next-turn",
                "--scenario",
                "task",
                "-o",
                str(dst),
            ]
        )
        if rc != 0:
            raise SystemExit(f"{src}: import failed ({rc})")
        logs.append(dst)
    return logs


def mcnemar(df, a: str, b: str) -> McNemar:
    """The exact McNemar test of ``diff`` on the paired decisions of methods a and b."""
    df = df[df["scored"].astype(bool)]
    ra = df[df["method"] == a].set_index(["session", "utterance_id"])["correct"]
    rb = df[df["method"] == b].set_index(["session", "utterance_id"])["correct"]
    ra, rb = ra.astype(bool), rb.reindex(ra.index).astype(bool)
    return McNemar(int((ra & ~rb).sum()), int((rb & ~ra).sum()))


def report(
    title: str,
    table: dict,
    model: str,
    llm: str,
    wall_s: float,
    test: McNemar,
) -> None:
    rows = table["methods"]
    print(
        f"\n{title} ({rows[model]['n']} scored utterances, {rows[model]['n (G != L)']} "
        f"G != L; {wall_s:.0f} s wall)"
    )
    print(
        f"{'method':<22}{'AC (G != L)':>12}{'AC (G = L)':>12}{'AC':>8}{'no decision':>13}"
        f"{'median s':>11}{'p99 s':>9}"
    )
    for name, row in rows.items():

        def pct(key: str, row=row) -> str:
            return f"{row[key]:.1f}" if row.get(key) is not None else "-"

        med = row.get("total ms (median)")
        p99 = row.get("total ms (p99)")
        print(
            f"{name:<22}{pct('AC (G != L)'):>12}{pct('AC (G = L)'):>12}{pct('AC'):>8}"
            f"{row.get('no decision', '-'):>13}"
            f"{'-' if med is None else f'{med / 1e3:.4f}':>11}"
            f"{'-' if p99 is None else f'{p99 / 1e3:.3f}':>9}"
        )
    ratio = rows[llm]["total ms (median)"] / rows[model]["total ms (median)"]
    print(
        f"LLM / model, median time a decision: {ratio:.0f}x; LLM answers: {table['llm']['answers']}"
    )
    print(
        f"exact McNemar: model only right {test.a_only}, LLM only right {test.b_only}, "
        f"p = {test.p_value:.3g}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", default=None, help="simulated (annotated) logs")
    ap.add_argument("--sessions", type=int, default=10, help="the first N logs of --logs")
    ap.add_argument("--mpgt", default=None, help="the mpgt conversations folder")
    ap.add_argument("--conversations", type=int, default=29)
    ap.add_argument("--model", default=None)
    ap.add_argument("--llm-url", default=None)
    ap.add_argument("--llm-model", default="smollm2")
    ap.add_argument("--history", type=int, default=LlmConfig.history)
    ap.add_argument("--free", action="store_true", help="no JSON schema: free-text answers")
    ap.add_argument("--cache", action="store_true", help="reuse cached answers")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    lm = load_checkpoint(args.model)
    cfg = LlmConfig(
        url=args.llm_url,
        model=args.llm_model,
        history=args.history,
        constrain=not args.free,
        cache=args.cache,
        timeout_s=120,
        slow_s=30,
    )
    out = {}
    with tempfile.TemporaryDirectory(prefix="bench-llm-") as tmp:
        sets = []
        if args.logs:
            sets.append(("simulated", [str(p) for p in find_logs([args.logs])[: args.sessions]]))
        if args.mpgt:
            sets.append(
                (
                    "mpgt",
                    [str(p) for p in import_mpgt(Path(args.mpgt), args.conversations, Path(tmp))],
                )
            )
        for name, paths in sets:
            llm = LlmMethod(cfg)  # fresh answer counts for each set
            t0 = time.perf_counter()
            df, table = evaluate_logs(lm, paths, llm)
            report(
                f"{name}: {len(paths)} logs, model {lm.name} and {llm.name} "
                f"({llm.chat.where}, prompt {llm.template.name}, history {cfg.history}, "
                f"{'free text' if args.free else 'JSON schema'})",
                table,
                lm.name,
                llm.name,
                time.perf_counter() - t0,
                mcnemar(df, lm.name, llm.name),
            )
            out[name] = table
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
