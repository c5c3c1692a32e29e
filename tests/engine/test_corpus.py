"""The corpus runner: folder, glob and list file; one process, a local pool and a real
local Ray cluster (2 CPUs on 127.0.0.1) give the same table row for row; a damaged log
and a worker that dies are reported and skipped, and the rest is kept."""

from __future__ import annotations

import shutil

import corpus_tasks
import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import write_log

from mhri_replay.core.errors import InputError
from mhri_replay.engine.corpus_eval import SCHEMA, EvalTask, tally_parquet
from mhri_replay.engine.evaluate import TableOne, session_rows
from mhri_replay.engine.runner import LOG_COLUMN, RunConfig, import_ray, run_corpus, skipped_of
from mhri_replay.logs.corpus import local_log, resolve_corpus
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import load_checkpoint

# Decision times differ between any two runs; everything else must be equal, the model's
# probabilities to float32 rounding: Ray starts its workers with OMP_NUM_THREADS=1, and
# torch started that way sums some products in another order than torch set to one
# thread later (the decisions, and every other column, are equal bit for bit).
TIMES = ("model_seconds", "total_seconds")
PROBABILITIES = ("response_p", "response_true_p")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    logs = root / "logs"
    logs.mkdir()
    for k in range(3):
        write_log(logs / f"s{k}.mcap", seconds=8, seed=k, utterance_s=1.0)
    (logs / "s1_damaged.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x07" * 500)  # a header, then junk
    shutil.copy(logs / "s2.mcap", logs / "s2_die.mcap")
    return root, logs


@pytest.fixture(scope="module")
def cluster():
    """One real local Ray cluster for the module: 2 CPUs, loopback only, no dashboard
    (import_ray before any other import of ray: it keeps the cluster on 127.0.0.1)."""
    r = import_ray(local=True)
    r.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    r.cloudpickle.register_pickle_by_value(corpus_tasks)
    yield r
    r.shutdown()


def model_path() -> str:
    return str(load_checkpoint(None).path)


def rows_of(path):
    return pq.read_table(path).drop_columns(list(TIMES))


def assert_same_rows(a, b) -> None:
    """Row for row: every column equal, the probabilities within float32 rounding."""
    assert a.num_rows == b.num_rows and a.schema == b.schema
    assert a.drop_columns(list(PROBABILITIES)).equals(b.drop_columns(list(PROBABILITIES)))
    for col in PROBABILITIES:
        x, y = (np.asarray(t.column(col).to_numpy(zero_copy_only=False)) for t in (a, b))
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)


def test_corpus_is_a_folder_a_glob_or_a_list_file(corpus, tmp_path):
    root, logs = corpus
    folder = resolve_corpus([str(logs)])
    assert [p.rsplit("/", 1)[1] for p in folder] == [
        "s0.mcap",
        "s1.mcap",
        "s1_damaged.mcap",
        "s2.mcap",
        "s2_die.mcap",
    ]
    assert resolve_corpus([str(logs / "s?.mcap")]) == [str(logs / f"s{k}.mcap") for k in range(3)]
    listing = tmp_path / "day.txt"
    listing.write_text(
        f"# two logs\n{logs / 's2.mcap'}\n\n../{root.name}/logs/s0.mcap  # again\n".replace(
            f"../{root.name}", str(root)
        )
    )
    assert resolve_corpus([str(listing), str(logs / "s0.mcap")]) == [
        str(logs / "s2.mcap"),
        str(logs / "s0.mcap"),
    ]
    rel = logs / "rel.list"
    rel.write_text("s0.mcap\n")
    assert resolve_corpus([str(rel)]) == [str(logs / "s0.mcap")]
    rel.unlink()
    for bad in (str(tmp_path / "missing"), str(tmp_path / "*.nothing"), "nosuch://x/y"):
        with pytest.raises(InputError):
            resolve_corpus([bad])


def test_a_uri_is_fetched_through_pyarrow_and_read_by_the_project_reader(corpus):
    _, logs = corpus
    uri = (logs / "s0.mcap").as_uri()  # file:// goes through pyarrow.fs like s3:// would
    assert resolve_corpus([logs.as_uri()])[0] == "file://" + str(logs / "s0.mcap")
    with local_log(uri) as path:
        assert path != logs / "s0.mcap" and path.read_bytes() == (logs / "s0.mcap").read_bytes()
        fetched = path
    assert not fetched.exists()
    lm = load_checkpoint(None)
    with local_log(uri) as path:
        assert (
            session_rows(lm, SessionLog(path))
            .drop(columns=[*TIMES, "log"])
            .equals(session_rows(lm, SessionLog(logs / "s0.mcap")).drop(columns=[*TIMES, "log"]))
        )


@pytest.mark.slow
def test_ray_table_equals_the_one_process_table_and_damage_is_skipped(
    corpus, cluster, tmp_path, monkeypatch
):
    import mhri_replay.engine.runner

    _, logs = corpus
    entries = [e for e in resolve_corpus([str(logs)]) if "die" not in e]
    task = EvalTask.of(model_path())
    seen: list[tuple[str, str]] = []
    # one row group a session in one process, the default (one for all) on Ray
    monkeypatch.setattr(mhri_replay.engine.runner, "ROW_GROUP_BYTES", 1)
    one = run_corpus(
        entries,
        task,
        tmp_path / "one.parquet",
        RunConfig(workers=0, progress=False),
        on_skip=lambda e, why: seen.append((e, why)),
    )
    monkeypatch.undo()
    on_ray = run_corpus(
        entries,
        task,
        tmp_path / "ray.parquet",
        RunConfig(ray="local", progress=False),
        on_skip=lambda e, why: None,
    )
    assert pq.ParquetFile(tmp_path / "one.parquet").num_row_groups == one.done == 3
    assert pq.ParquetFile(tmp_path / "ray.parquet").num_row_groups == 1
    assert on_ray.where.startswith("Ray at 127.0.0.1:") and "2 CPUs" in on_ray.where
    a, b = rows_of(tmp_path / "one.parquet"), rows_of(tmp_path / "ray.parquet")
    assert a.num_rows == one.rows == on_ray.rows > 0
    assert_same_rows(a, b)
    assert a.schema.names == [LOG_COLUMN, *(n for n in SCHEMA.names if n not in TIMES)]
    # the damaged log: one line naming it, skipped by both, in the table's metadata
    assert [e for e, _ in seen] == [str(logs / "s1_damaged.mcap")]
    assert "s1_damaged.mcap" in seen[0][1] and "\n" not in seen[0][1]
    assert skipped_of(tmp_path / "ray.parquet") == skipped_of(tmp_path / "one.parquet") == seen
    # the rest is kept: every other session, in corpus order, and Table I of the table
    # equals Table I of the sessions' rows
    assert a.column(LOG_COLUMN).unique().to_pylist() == [e for e in entries if "damaged" not in e]
    lm = load_checkpoint(None)
    direct: dict[str, TableOne] = {}
    for e in entries:
        if "damaged" not in e:
            for m, g in session_rows(lm, SessionLog(e)).groupby("method", sort=False):
                direct.setdefault(m, TableOne()).add(g)
    assert but_times(tally_parquet(tmp_path / "ray.parquet")) == but_times(direct)


def but_times(tally: dict[str, TableOne]) -> dict:
    return {m: {k: v for k, v in t.row().items() if " ms " not in k} for m, t in tally.items()}


@pytest.mark.slow
@pytest.mark.parametrize("where", ["pool", "ray"])
def test_a_worker_that_dies_costs_its_session_only(corpus, cluster, tmp_path, where):
    _, logs = corpus
    entries = resolve_corpus([str(logs)])
    cfg = (
        RunConfig(workers=2, progress=False)
        if where == "pool"
        else RunConfig(ray="local", progress=False)
    )
    seen: list[tuple[str, str]] = []
    report = run_corpus(
        entries,
        corpus_tasks.DyingEvalTask.of(model_path()),
        tmp_path / "rows.parquet",
        cfg,
        on_skip=lambda e, w: seen.append((e, w)),
    )
    skipped = dict(seen)
    assert sorted(skipped) == [str(logs / "s1_damaged.mcap"), str(logs / "s2_die.mcap")]
    assert skipped[str(logs / "s2_die.mcap")].startswith("the worker died")
    kept = pq.read_table(tmp_path / "rows.parquet").column(LOG_COLUMN).unique().to_pylist()
    assert kept == [str(logs / f"s{k}.mcap") for k in range(3)]
    assert report.done == 3 and report.skipped == seen


@pytest.mark.slow
@pytest.mark.parametrize("where", ["pool", "ray"])
def test_workers_run_torch_and_blas_on_one_thread_and_their_cpu_is_counted(
    corpus, cluster, tmp_path, where
):
    import torch

    _, logs = corpus
    entries = resolve_corpus([str(logs)])
    cfg = (
        RunConfig(workers=2, progress=False)
        if where == "pool"
        else RunConfig(ray="local", progress=False)
    )
    threads = torch.get_num_threads()
    report = run_corpus(entries, corpus_tasks.WorkerTask(), tmp_path / "rows.parquet", cfg)
    t = pq.read_table(tmp_path / "rows.parquet")
    assert t.column(LOG_COLUMN).to_pylist() == entries
    assert set(t.column("threads").to_pylist()) == {1}  # the workers are the parallelism
    assert set(t.column("blas_threads").to_pylist()) == {1}  # BLAS too, not only torch
    assert torch.get_num_threads() == threads  # and this process is left as it was
    assert report.worker_cpu_s >= len(entries) * corpus_tasks.WorkerTask.BUSY_S
    assert report.driver_cpu_s > 0 and "CPU s a session: " in report.line()


def test_bad_run_settings_are_one_line_errors():
    with pytest.raises(InputError, match="--workers"):
        RunConfig(workers=-1)
    with pytest.raises(InputError, match="--workers"):
        RunConfig(workers=0, ray="local")


@pytest.mark.slow
def test_eval_command_on_a_corpus_with_a_damaged_log(corpus, cluster, tmp_path, capsys):
    import json

    from mhri_replay.cli import main
    from mhri_replay.engine.evaluate import evaluate_logs

    _, logs = corpus
    listing = tmp_path / "corpus.txt"  # every log but the one that kills its worker
    listing.write_text("".join(f"{logs / n}.mcap\n" for n in ("s0", "s1", "s1_damaged", "s2")))
    outs = {}
    for name, opts in (("one", ["--workers", "0"]), ("ray", ["--ray"])):
        rc = main(
            [
                "eval",
                str(listing),
                "--json",
                str(tmp_path / f"{name}.json"),
                "--predictions",
                str(tmp_path / f"{name}.parquet"),
                *opts,
            ]
        )
        assert rc == 0
        err = capsys.readouterr().err
        skipped = [line for line in err.splitlines() if line.startswith("skipped ")]
        assert len(skipped) == 1 and "s1_damaged.mcap" in skipped[0]
        outs[name] = json.loads((tmp_path / f"{name}.json").read_text())
    assert_same_rows(rows_of(tmp_path / "one.parquet"), rows_of(tmp_path / "ray.parquet"))
    good = [str(logs / f"s{k}.mcap") for k in range(3)]
    _, direct = evaluate_logs(load_checkpoint(None), good)
    for table in outs.values():
        assert table["logs"] == 3 and [s[0] for s in table["skipped"]] == [
            str(logs / "s1_damaged.mcap")
        ]
        for method, row in direct["methods"].items():
            assert {k: v for k, v in table["methods"][method].items() if " ms " not in k} == {
                k: v for k, v in row.items() if " ms " not in k
            }
    assert (
        main(["eval", str(listing), "--predictions", str(tmp_path / "rows.csv"), "--workers", "0"])
        == 0
    )
    import pandas as pd

    assert len(pd.read_csv(tmp_path / "rows.csv")) == rows_of(tmp_path / "one.parquet").num_rows


def test_without_ray_the_hint_names_the_extra(corpus, tmp_path, monkeypatch):
    import sys

    _, logs = corpus
    monkeypatch.setitem(sys.modules, "ray", None)  # what an install without the extra sees
    with pytest.raises(InputError, match=r"pip install 'mhri-replay\[ray\]'"):
        run_corpus(
            resolve_corpus([str(logs)]),
            EvalTask.of(model_path()),
            tmp_path / "rows.parquet",
            RunConfig(ray="local", progress=False),
        )
    assert not (tmp_path / "rows.parquet").exists()


def test_a_corpus_path_after_ray_is_not_taken_for_an_address(corpus):
    _, logs = corpus
    with pytest.raises(InputError, match="--ray=ADDRESS"):
        RunConfig(ray=str(logs))
