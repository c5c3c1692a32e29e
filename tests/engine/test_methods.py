"""Any method in every command: the network, the rules, a table of predictions, a user's
class, through one ``--model SPEC``; diff over N methods, read back with Rerun's reader."""

from __future__ import annotations

import ast
import json
import re
from collections import defaultdict
from pathlib import Path

import pandas as pd
import pytest
from conftest import recordings_panel

from mhri_replay.cli import main
from mhri_replay.sample_logs import FOLDER as SAMPLE_LOGS

REPO = Path(__file__).resolve().parents[2]
SAMPLES = sorted(Path(SAMPLE_LOGS).glob("*.mcap"))


def table_of(capsys, args: list[str], tmp: Path, name: str) -> dict:
    out = tmp / f"{name}.json"
    assert main([*args, "--json", str(out)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    return json.loads(out.read_text())["methods"]


def one_line_error(capsys, args: list[str]) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """Table I of the default model on the sample logs, and its result tables as
    eval --predictions writes them (CSV through the corpus runner, Parquet directly)."""
    tmp = tmp_path_factory.mktemp("methods")
    out = {}
    for suffix in (".csv", ".parquet"):
        rows = tmp / f"preds{suffix}"
        assert (
            main(
                [
                    "eval",
                    str(SAMPLE_LOGS),
                    "--workers",
                    "0",
                    "--no-progress",
                    "--predictions",
                    str(rows),
                    "--json",
                    str(tmp / f"t{suffix}.json"),
                ]
            )
            == 0
        )
        out[suffix] = rows
    table = json.loads((tmp / "t.csv.json").read_text())["methods"]
    out["tables"] = {
        s: json.loads((tmp / f"t{s}.json").read_text())["methods"] for s in (".csv", ".parquet")
    }
    return tmp, table, out


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_predictions_table_read_back_gives_the_same_table_one(written, capsys, suffix):
    tmp, table, rows = written
    again = table_of(
        capsys,
        ["eval", str(SAMPLE_LOGS), "--model", f"predictions:{rows[suffix]}"],
        tmp,
        f"again{suffix}",
    )
    name = f"predictions:{rows[suffix].stem}"
    assert list(again) == [name, "gaze_rule", "text_rule", "majority"]
    table = rows["tables"][suffix]  # the run that wrote this table
    # every column, the times (marked as the table's) and listener F1 too
    assert again[name].pop("times from") == str(rows[suffix])
    assert again[name] == table["default"]
    for base in ("gaze_rule", "text_rule", "majority"):
        assert again[base] == table[base]
    assert table["default"]["n"] > 50 and table["default"]["speaker accuracy"] is not None


def test_the_one_table_has_the_documented_columns(written):
    from mhri_replay.engine.results import COLUMN_NAMES
    from mhri_replay.logs.reader import SessionLog

    _, _, rows = written
    schema = json.loads((REPO / "docs" / "results.schema.json").read_text())
    documented = list(schema["items"]["properties"])
    assert documented == list(COLUMN_NAMES)
    doc = (REPO / "docs" / "results.md").read_text()
    assert all(f"`{c}`" in doc for c in COLUMN_NAMES)
    for path in (rows[".csv"], rows[".parquet"]):
        df = pd.read_csv(path) if path.suffix == ".csv" else pd.read_parquet(path)
        assert list(df.columns) == list(COLUMN_NAMES)
        assert set(schema["items"]["required"]) <= set(df.columns)
        # every utterance of every log, the robot's own turns as unscored rows
        model = df[df.method == "default"]
        n_utts = sum(len(SessionLog(p).utterances) for p in SAMPLES)
        assert len(model) == n_utts and not model.scored.all()


def test_replay_export_writes_the_same_table(written, tmp_path, capsys):
    """replay --export and eval --predictions: one schema, the same decisions."""
    _, _, rows = written
    export = tmp_path / "replay.csv"
    log = SAMPLES[0]
    assert (
        main(
            [
                str(log),
                "--save",
                str(tmp_path / "r.rrd"),
                "--cameras",
                "jpeg",
                "--export",
                str(export),
            ]
        )
        == 0
    )
    capsys.readouterr()
    a = pd.read_csv(export)
    b = pd.read_csv(rows[".csv"])
    b = b[(b.method == "default") & (b.session == a.session.iloc[0])]
    assert list(a.columns) == list(b.columns)
    assert list(a.utterance_id) == list(b.utterance_id)
    assert list(a.response_pred) == list(b.response_pred)
    assert a.response_p.to_numpy() == pytest.approx(b.response_p.to_numpy(), abs=1e-6)


def test_rules_as_methods_equal_the_baselines(written, capsys):
    tmp, table, _ = written
    for rule, base in (("gaze", "gaze_rule"), ("text", "text_rule"), ("majority", "majority")):
        t = table_of(
            capsys, ["eval", str(SAMPLE_LOGS), "--model", f"rule:{rule}"], tmp, f"rule-{rule}"
        )
        for col in ("AC (G != L)", "AC (G = L)", "AC", "respond acc.", "n"):
            assert t[f"rule:{rule}"][col] == table[base][col], (rule, col)
    never = table_of(capsys, ["eval", str(SAMPLE_LOGS), "--model", "rule:never"], tmp, "never")
    none_share = never["rule:never"]["AC"]
    assert 0 < none_share < 100  # right exactly where the annotation is "none"


def test_a_python_method_from_a_test_module(written, capsys):
    from mhri_replay.engine.methods import resolve_methods
    from mhri_replay.logs.reader import SessionLog

    tmp, _, _ = written
    method = resolve_methods(["python:method_example:make"])[0]
    assert method.name == "questions-only"
    log = SessionLog(SAMPLES[0])
    preds = list(method.predictions(log))
    utts, _ = log.labels()
    assert [p.utterance_id for p in preds] == [u.id for u in utts]
    for p, u in zip(preds, utts, strict=True):  # what the class computes, no other
        asked = u.speaker != "robot" and u.text.rstrip().endswith("?")
        assert p.respond_to == ((u.speaker,) if asked else ())
    t = table_of(
        capsys, ["eval", str(SAMPLE_LOGS), "--model", "python:method_example:make"], tmp, "python"
    )
    assert list(t)[0] == "questions-only" and t["questions-only"]["n"] > 50
    # only when asked this way: a module path is never a model file
    err = one_line_error(
        capsys, ["eval", str(SAMPLE_LOGS), "--model", "python:method_example:broken"]
    )
    assert "broken() failed" in err and "this factory fails" in err
    err = one_line_error(
        capsys, ["eval", str(SAMPLE_LOGS), "--model", "python:no_such_module_here:make"]
    )
    assert "cannot import no_such_module_here" in err


def test_diff_of_a_network_a_rule_and_a_table(written, tmp_path, capsys):
    """diff default, rule:text and a predictions table (of rule:gaze, written by eval) on
    the sample logs: the numbers against a direct computation, the recording read back
    holds every method's decisions and probabilities against the truth."""
    from rerun.chunk import RrdReader

    from mhri_replay.engine.results import scored_rows
    from mhri_replay.logs.reader import SessionLog

    tmp, table, _ = written
    gaze = tmp_path / "gaze.parquet"
    assert main(["eval", str(SAMPLE_LOGS), "--model", "rule:gaze", "--predictions", str(gaze)]) == 0
    capsys.readouterr()
    rrd = tmp_path / "diff3.rrd"
    assert (
        main(
            [
                "diff",
                "--model",
                "default",
                "--model",
                "rule:text",
                "--model",
                f"predictions:{gaze}",
                "--save",
                str(rrd),
                "--json",
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    names = ["default", "rule:text", "predictions:gaze"]
    assert d["models"] == names
    assert d["tables"]["default"]["AC"] == pytest.approx(table["default"]["AC"])
    assert d["tables"]["rule:text"]["AC"] == pytest.approx(table["text_rule"]["AC"])
    assert d["tables"]["predictions:gaze"]["AC"] == pytest.approx(table["gaze_rule"]["AC"])
    assert [(p["a"], p["b"]) for p in d["pairs"]] == [
        (names[0], names[1]),
        (names[0], names[2]),
        (names[1], names[2]),
    ]
    # the disagreements and McNemar against the eval tables' rows
    rows = scored_rows(pd.read_parquet(gaze))
    by_key = {
        m: dict(zip(zip(g.session, g.utterance_id, strict=True), g.response_pred, strict=True))
        for m, g in rows.groupby("method")
    }
    text, gz = by_key["text_rule"], by_key["rule:gaze"]
    true = dict(
        zip(zip(rows.session, rows.utterance_id, strict=True), rows.response_true, strict=True)
    )
    for u in d["utterances"]:
        k = (u["session"], u["utterance_id"])
        assert u["rule:text"] == text[k] and u["predictions:gaze"] == gz[k]
        assert len({u[n] for n in names}) > 1
        assert u["right"] == ([n for n in names if u[n] == true[k]] or ["neither"])
    pair = next(p for p in d["pairs"] if p["a"] == "rule:text")
    assert pair["a_only"] == sum(text[k] == true[k] != gz[k] for k in true)
    assert pair["b_only"] == sum(gz[k] == true[k] != text[k] for k in true)

    reader = RrdReader(rrd)
    stores = reader.recordings()
    titles, _ = recordings_panel(rrd)  # "<log stem> (...): default vs rule:text vs ..."
    assert len(stores) == len(titles) == len(SAMPLES)
    assert all(t.endswith(": " + " vs ".join(names)) for t in titles)
    by_stem = {p.stem: p for p in SAMPLES}
    for store, title in zip(stores, titles, strict=True):
        n = len(SessionLog(by_stem[title.split(" ")[0]]).utterances)
        counts: dict[str, int] = defaultdict(int)
        for chunk in reader.stream(store=store):
            counts[chunk.entity_path] += chunk.num_rows
        for name in ("default", "rule_text", "predictions_gaze"):
            assert counts[f"/models/{name}/decision"] == n, (name, dict(counts))
            assert counts[f"/models/{name}/utterance"] == n
            assert any(k.startswith(f"/models/{name}/scores/response/") for k in counts)
        assert any(k.startswith("/truth/response/") for k in counts)
    decisions = []
    for chunk in reader.stream(store=stores[0]):
        if chunk.entity_path == "/models/rule_text/decision":
            decisions += chunk.to_record_batch().to_pandas()["TextLog:text"].tolist()
    assert len(decisions) == len(SessionLog(by_stem[titles[0].split(" ")[0]]).utterances)
    lines = [str(t[0]) for t in decisions]  # one text a row
    assert all(re.match(r"\[u\d+\] (none|[AB])( |$)", t) for t in lines), lines[:3]
    assert any("annotated" in t for t in lines)


def bad_table(tmp: Path, rows: Path, name: str, edit) -> Path:
    df = pd.read_csv(rows, dtype=str, keep_default_na=False)
    df = edit(df[df.method == "default"].copy())
    out = tmp / f"{name}.csv"
    df.to_csv(out, index=False)
    return out


@pytest.mark.parametrize(
    "case", ["missing column", "unknown utterance", "wrong participant", "no key", "not json"]
)
def test_a_bad_table_is_one_line_and_exit_2(written, tmp_path, capsys, case):
    _, _, rows = written

    def unknown(df):
        df.loc[df.index[3], "utterance_id"] = "u999"
        df.loc[df.index[5], "utterance_id"] = "zz1"
        return df

    def stranger(df):
        df.loc[df.index[df.scored == "True"][0], "response_pred"] = "Z"
        return df

    def not_json(df):
        df.loc[df.index[1], "response_probs"] = "{not json"
        return df

    edit, expected = {
        "missing column": (lambda df: df.drop(columns=["response_pred"]), "'response_pred'"),
        "unknown utterance": (unknown, "utterances of the table are not in the log"),
        "wrong participant": (stranger, "'Z', who is not a human of the session"),
        "no key": (lambda df: df.drop(columns=["session", "log"]), "session (or log)"),
        "not json": (not_json, "response_probs is not a JSON object"),
    }[case]
    table = bad_table(tmp_path, rows[".csv"], case.replace(" ", "_"), edit)
    for command in (
        ["eval", str(SAMPLE_LOGS)],
        ["diff", "--model", "default"],
        ["failures", str(SAMPLE_LOGS), "--workers", "0"],
    ):
        err = one_line_error(capsys, [*command, "--model", f"predictions:{table}"])
        assert expected in err, err
        assert str(table) in err or table.name in err
    if case == "unknown utterance":
        assert "u999" in err and "zz1" in err  # listed


def test_utterances_without_a_prediction_are_no_decision_and_counted(written, tmp_path, capsys):
    tmp, table, rows = written

    def drop_some(df):
        human = df.index[(df.scored == "True")]
        return df.drop(index=human[:4])

    partial = bad_table(tmp_path, rows[".csv"], "partial", drop_some)
    out = tmp_path / "partial.json"
    assert (
        main(["eval", str(SAMPLE_LOGS), "--model", f"predictions:{partial}", "--json", str(out)])
        == 0
    )
    text = capsys.readouterr().out
    assert "4 human turns of 1 logs have no prediction" in text
    t = json.loads(out.read_text())["methods"]["predictions:partial"]
    assert t["n"] == table["default"]["n"] and t["no decision"] == 4
    assert t["AC"] <= table["default"]["AC"]


def test_slices_by_session_metadata_and_gaze_with_counts(written, capsys):
    tmp, table, _ = written
    out = tmp / "sliced.json"
    assert (
        main(
            [
                "eval",
                str(SAMPLE_LOGS),
                "--workers",
                "0",
                "--no-progress",
                "--by",
                "scenario",
                "--by",
                "gaze_category",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "slices by scenario, gaze_category" in text
    slices = json.loads(out.read_text())["slices"]
    mine = [s for s in slices if s["method"] == "default"]
    assert sum(s["n"] for s in mine) == table["default"]["n"]
    assert {s["scenario"] for s in mine} == {"task", "casual"}
    # a session-metadata key of its own, in diff and in failures
    assert (
        main(
            [
                "diff",
                "--model",
                "default",
                "--model",
                "rule:never",
                "--by",
                "source",
                "--by",
                "video",
                "--json",
                "--save",
                str(tmp / "s.rrd"),
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    assert {s["source"] for s in d["slices"]} == {"simulated"}
    assert sum(s["n"] for s in d["slices"] if s["method"] == "rule:never") == d["scored"]
    assert main(["failures", str(SAMPLE_LOGS), "--model", "rule:text", "--by", "transcript"]) == 0
    text = capsys.readouterr().out
    assert "slices by transcript" in text
    failed = int(re.search(r"(\d+) failures of rule:text", text).group(1))
    row = next(x for x in text.splitlines() if x.startswith("rule:text") and "manual" in x)
    assert int(row.split()[3]) == failed  # the wrong decisions of the slice: every failure
    assert "not a slice" in one_line_error(capsys, ["eval", str(SAMPLE_LOGS), "--by", "text"])


def test_failures_of_a_rule_and_of_a_table(written, capsys):
    _, _, rows = written
    assert (
        main(
            [
                "failures",
                str(SAMPLE_LOGS),
                "--model",
                f"predictions:{rows['.parquet']}",
                "--top",
                "3",
            ]
        )
        == 0
    )
    a = capsys.readouterr().out
    assert main(["failures", str(SAMPLE_LOGS), "--workers", "0", "--top", "3"]) == 0
    b = capsys.readouterr().out
    count = re.compile(r"(\d+) failures of \S+ in (\d+) scored")
    assert count.search(a).groups() == count.search(b).groups()  # the same mistakes
    ranked = re.compile(r"^\s+\d+ ")
    top_a = [x for x in a.splitlines() if ranked.match(x)]
    assert len(top_a) == 3 and top_a == [x for x in b.splitlines() if ranked.match(x)]


def test_llm_specs_resolve_as_the_options_do():
    from mhri_replay.engine.methods import resolve_methods
    from mhri_replay.llm.method import LlmConfig

    m = resolve_methods(["llm:http://127.0.0.1:9/v1#smollm2"])[0]
    assert (m.cfg.url, m.cfg.model) == ("http://127.0.0.1:9/v1", "smollm2")
    base = LlmConfig(url="http://127.0.0.1:9/v1", model="x", timeout_s=3.0, cache=False)
    both = resolve_methods(["default"], base)
    assert [x.name for x in both][0] == "default" and both[1].cfg == base
    again = resolve_methods(["llm:http://127.0.0.1:8/v1#y"], base)
    assert len(again) == 1 and again[0].cfg.timeout_s == 3.0 and again[0].cfg.model == "y"


def test_no_isinstance_dispatch_on_methods_in_the_commands():
    """The commands ask the protocol; none of them tests which kind of method it holds,
    and apps/tables.py (train, eval) draws nothing."""
    kinds = {
        "LoadedModel",
        "LlmMethod",
        "NetworkMethod",
        "RuleMethod",
        "PredictionsMethod",
        "UserMethod",
        "Method",
        "MethodBase",
    }
    for path in sorted((REPO / "mhri_replay" / "apps").glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "isinstance":
                named = {n.id for n in ast.walk(node.args[1]) if isinstance(n, ast.Name)}
                assert not named & kinds, f"{path.name}:{node.lineno}"
    tables = ast.parse((REPO / "mhri_replay" / "apps" / "tables.py").read_text())
    imported = {n.module for n in ast.walk(tables) if isinstance(n, ast.ImportFrom)}
    assert not any(m and m.startswith("mhri_replay.viz") for m in imported)


@pytest.mark.slow
def test_voice_activity_is_computed_once_a_replay_and_carried_on_the_records(tmp_path, monkeypatch):
    """A model that reads audio cues, on a session with a real microphone: the replay runs
    Silero VAD once, the decisions read it and the recording draws the same segments."""
    from conftest import REAL

    import mhri_replay.inputs.vad as vad
    import mhri_replay.model.predict as predict
    from mhri_replay.apps.replay import replay
    from mhri_replay.logs.reader import SessionLog
    from mhri_replay.model.checkpoint import load_checkpoint

    corpus = tmp_path / "corpus"
    assert (
        main(
            [
                "record",
                "synth",
                "--sessions",
                "1",
                "--seed",
                "5",
                "--config",
                "fps=4",
                "--config",
                "request_blocks=1,1",
                "--config",
                "casual_questions=1,1",
                "--mic",
                str(REAL / "pyannote_sample.wav"),
                "--out",
                str(corpus),
            ]
        )
        == 0
    )
    model = tmp_path / "cues.pt"
    assert (
        main(
            [
                "train",
                str(corpus),
                "--out",
                str(model),
                "--epochs",
                "1",
                "--threads",
                "1",
                "--audio-cues",
                "--no-progress",
            ]
        )
        == 0
    )
    lm = load_checkpoint(model)
    assert lm.config.audio_cues
    calls = []
    real = vad.speech_activity

    def counted(log):
        calls.append(log.where)
        return real(log)

    monkeypatch.setattr(vad, "speech_activity", counted)
    monkeypatch.setattr(predict, "speech_activity", counted)
    path = corpus / "session_000.mcap"
    result = replay([path], lm, tmp_path / "r.rrd", cameras="jpeg")
    assert len(calls) == 1  # once: the method and the recording share it
    speech = result.sessions[0].speech
    assert speech is not None and len(speech.segments_ns)
    # the decisions are those of the model given its own voice activity
    direct = list(predict.predict_log(lm, SessionLog(path), speech=real(SessionLog(path))))
    assert [u.response for u in result.sessions[0].utterances] == [
        "+".join(sorted(p.respond_to)) or "none" for p in direct
    ]
    from rerun.chunk import RrdReader

    reader = RrdReader(tmp_path / "r.rrd")
    points = sum(
        c.num_rows
        for c in reader.stream(store=reader.recordings()[0])
        if c.entity_path == "/speech"
    )
    assert points >= 2 * len(speech.segments_ns)  # a rise and a fall a segment


def test_a_rule_replays_as_a_method_in_its_own_right(tmp_path, capsys):
    """replay --model rule:text: its decisions drawn as the response plot (1 on the
    decided class, 0 on the others), its failures, no t-SNE map; read back."""
    from conftest import write_log
    from rerun.chunk import RrdReader

    from mhri_replay.engine.methods import resolve_methods
    from mhri_replay.logs.reader import SessionLog

    made = write_log(tmp_path / "s.mcap", seconds=8, seed=3, utterance_s=1.0)
    rrd = tmp_path / "rule.rrd"
    assert (
        main(
            [
                str(made.path),
                "--model",
                "rule:text",
                "--save",
                str(rrd),
                "--cameras",
                "jpeg",
                "--export",
                str(tmp_path / "rule.csv"),
            ]
        )
        == 0
    )
    capsys.readouterr()
    log = SessionLog(made.path)
    preds = list(resolve_methods(["rule:text"])[0].predictions(log))
    decided = {p.utterance_id: "+".join(p.respond_to) or "none" for p in preds}
    reader = RrdReader(rrd)
    values: dict[str, list[float]] = defaultdict(list)
    paths = set()
    for chunk in reader.stream(store=reader.recordings()[0]):
        paths.add(chunk.entity_path)
        if chunk.entity_path.startswith("/scores/response/"):
            df = chunk.to_record_batch().to_pandas()
            if "Scalars:scalars" in df:
                cls = chunk.entity_path.rsplit("/", 1)[1]
                values[cls] += [float(v[0]) for v in df["Scalars:scalars"].dropna()]
    assert values, sorted(paths)
    for cls, vs in values.items():  # one value an utterance, 1 where it decided cls
        assert len(vs) == len(preds) and set(vs) <= {0.0, 1.0}
        assert sum(vs) == sum(d == cls for d in decided.values())
    assert not any(p.startswith("/tsne") for p in paths)
    rows = pd.read_csv(tmp_path / "rule.csv")
    assert list(rows.method.unique()) == ["rule:text"]
    assert dict(zip(rows.utterance_id, rows.response_pred, strict=True)) == decided


def test_the_registry_of_kinds_is_the_help_of_every_command():
    """Each kind of --model is one entry of engine.methods.KINDS, and the --model help of
    the four commands that take a method is written from it."""
    from mhri_replay.apps.diff import diff_command
    from mhri_replay.apps.eval import eval_command
    from mhri_replay.apps.failures import failures_command
    from mhri_replay.apps.replay import replay_command
    from mhri_replay.engine import methods

    assert set(methods.KINDS) == {"", "rule", "llm", "predictions", "python"}
    assert not hasattr(methods, "SPEC_HELP")
    for command in (replay_command, diff_command, eval_command, failures_command):
        help_text = next(p.help for p in command.params if p.name.startswith("model"))
        for kind in methods.KINDS.values():
            assert f"{kind.usage} ({kind.help})" in help_text, (command.name, kind.prefix)
        # and the kind of each spec it names is that entry
    for spec, prefix in (
        ("default", ""),
        ("m.pt", ""),
        ("C:/m.pt", ""),
        ("rule:text", "rule"),
        ("llm", "llm"),
        ("llm:http://127.0.0.1:9/v1#m", "llm"),
        ("predictions:p.csv", "predictions"),
        ("python:method_example:make", "python"),
    ):
        assert methods.kind_of(spec)[0].prefix == prefix, spec


def test_spec_files_finds_the_files_of_each_kind(tmp_path, capsys):
    from mhri_replay.engine.methods import KINDS, kind_of, spec_files

    cases = {
        "default": [],
        "m.pt": [Path("m.pt")],
        "a/m.safetensors": [Path("a/m.safetensors")],
        "rule:gaze": [],
        "llm:http://127.0.0.1:9/v1#m": [],
        "predictions:t.csv#default": [Path("t.csv")],
        "python:method_example:make": [],
    }
    assert {kind_of(s)[0].prefix for s in cases} == set(KINDS)  # every kind
    for spec, files in cases.items():
        assert spec_files([spec]) == files, spec
    assert spec_files([None, "rule:text"]) == []
    # a table given as --model is no output of the same command, before any work
    table = tmp_path / "t.csv"
    table.write_text("session,utterance_id,response_pred\n")
    err = one_line_error(
        capsys,
        ["failures", str(SAMPLE_LOGS), "--model", f"predictions:{table}", "--out", str(table)],
    )
    assert "--out" in err


def test_a_python_method_is_given_the_logs_voice_activity(make_log, tmp_path):
    """docs/methods.md: predictions(log, speech) gets the log's voice activity where the
    caller computed it (a replay computes it once, for the method and the recording)."""
    import method_example

    from mhri_replay.engine.methods import resolve_methods
    from mhri_replay.engine.replay import replay_session
    from mhri_replay.inputs.vad import SpeechActivity
    from mhri_replay.logs.reader import SessionLog

    made = make_log(tmp_path, audio=True, seconds=3.0)
    method = resolve_methods(["python:method_example:speech_seen"])[0]
    method_example.SpeechSeen.SEEN.clear()
    replay, _ = replay_session(method, SessionLog(made.path), tsne=False)
    assert len(method_example.SpeechSeen.SEEN) == 1
    given = method_example.SpeechSeen.SEEN[0]
    assert isinstance(given, SpeechActivity) and given is replay.speech
