"""A corpus in an S3-compatible object store: Moto's S3 server on 127.0.0.1, read
through pyarrow's S3 filesystem; the logs are fetched and read by the project's reader,
in this process or by the workers of a real local Ray cluster."""

from __future__ import annotations

import os

import pyarrow.fs as pafs
import pyarrow.parquet as pq
import pytest
from conftest import write_log
from moto.server import ThreadedMotoServer
from test_corpus import assert_same_rows

from mhri_replay.cli import main
from mhri_replay.logs.corpus import resolve_corpus

pytestmark = pytest.mark.slow  # an S3 server for the module

TIMES = ["model_seconds", "total_seconds"]
AWS = {
    "AWS_ACCESS_KEY_ID": "test",
    "AWS_SECRET_ACCESS_KEY": "test",
    "AWS_EC2_METADATA_DISABLED": "true",
}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    local = tmp_path_factory.mktemp("s3")
    before = {k: os.environ.get(k) for k in AWS}
    os.environ.update(AWS)
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    query = f"endpoint_override={host}:{port}&scheme=http&region=us-east-1"
    fs = pafs.S3FileSystem(
        endpoint_override=f"{host}:{port}",
        scheme="http",
        region="us-east-1",
        allow_bucket_creation=True,
    )
    fs.create_dir("fleet")
    for k in (0, 2):
        made = write_log(local / f"s{k}.mcap", seconds=8, seed=60 + k, utterance_s=1.0)
        with fs.open_output_stream(f"fleet/day/s{k}.mcap") as f:
            f.write(made.path.read_bytes())
    with fs.open_output_stream("fleet/day/s1_damaged.mcap") as f:
        f.write(b"\x89MCAP0\r\n" + b"\x07" * 300)
    with fs.open_output_stream("fleet/lists/day.txt") as f:
        f.write(b"../day/s2.mcap\n# a comment\n../day/s0.mcap\n")
    yield local, query
    server.stop()
    for k, v in before.items():
        os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


def test_folder_glob_and_list_file_in_the_store(store):
    _, q = store
    day = [f"s3://fleet/day/{n}.mcap?{q}" for n in ("s0", "s1_damaged", "s2")]
    assert resolve_corpus([f"s3://fleet/day/?{q}"]) == day
    assert resolve_corpus([f"s3://fleet/day/s[02].mcap?{q}"]) == [day[0], day[2]]
    assert resolve_corpus([f"s3://fleet/lists/day.txt?{q}"]) == [day[2], day[0]]


def test_eval_of_the_store_equals_eval_of_the_same_logs_on_disk(store, tmp_path, capsys):
    local, q = store
    assert (
        main(
            [
                "eval",
                f"s3://fleet/day/?{q}",
                "--workers",
                "0",
                "--predictions",
                str(tmp_path / "s3.parquet"),
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert [line.split(": ")[0] for line in err.splitlines() if line.startswith("skipped")] == [
        f"skipped s3://fleet/day/s1_damaged.mcap?{q}"
    ]
    assert (
        main(
            [
                "eval",
                str(local / "s0.mcap"),
                str(local / "s2.mcap"),
                "--workers",
                "0",
                "--predictions",
                str(tmp_path / "disk.parquet"),
            ]
        )
        == 0
    )
    a = pq.read_table(tmp_path / "s3.parquet").drop_columns(["log", *TIMES])
    b = pq.read_table(tmp_path / "disk.parquet").drop_columns(["log", *TIMES])
    assert a.num_rows > 0 and a.equals(b)


def test_ray_workers_fetch_the_logs_from_the_store(store, tmp_path, capsys):
    """``--ray``: the command names the logs, each Ray task fetches its own from the store
    (the cluster's workers get the store's credentials from the environment)."""
    local, q = store
    assert (
        main(
            ["eval", f"s3://fleet/day/?{q}", "--predictions", str(tmp_path / "s3.parquet"), "--ray"]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "on Ray at 127.0.0.1:" in err
    assert [line.split(": ")[0] for line in err.splitlines() if line.startswith("skipped")] == [
        f"skipped s3://fleet/day/s1_damaged.mcap?{q}"
    ]
    assert (
        main(
            [
                "eval",
                str(local / "s0.mcap"),
                str(local / "s2.mcap"),
                "--workers",
                "0",
                "--predictions",
                str(tmp_path / "disk.parquet"),
            ]
        )
        == 0
    )
    a = pq.read_table(tmp_path / "s3.parquet")
    assert a.column("log").unique().to_pylist() == [f"s3://fleet/day/s{k}.mcap?{q}" for k in (0, 2)]
    b = pq.read_table(tmp_path / "disk.parquet")
    assert_same_rows(*(t.drop_columns(["log", *TIMES]) for t in (a, b)))
