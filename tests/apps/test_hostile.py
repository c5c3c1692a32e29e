"""Hostile inputs, one case or more for each class of issue 23's table, each run as the
command line runs it, in a subprocess under a memory limit (RLIMIT_AS, as ``ulimit -v``).

The cases run in a few subprocesses (tests/hostile_cli.py runs many command lines in
one), so the suite stays fast. A refused input must give one line (``error: ...``; an
import's problems are the one line and one line a problem), exit code 2 and no
traceback; where the run is meant to go on (an LLM endpoint's bad replies, a damaged
cache, --workers over the CPUs) it must exit 0 with the one-line warnings. A case that
allocates past the limit fails with a MemoryError traceback, and a hang is one too.
"""

from __future__ import annotations

import dataclasses
import http.client
import io
import json
import os
import resource
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import T0_NS, write_log
from hostile import completion, raw_http_server, rewrite_log

from mhri_replay.model.checkpoint import default_model_path

pytestmark = pytest.mark.slow  # hostile files, servers, trainings and transcriptions

HERE = Path(__file__).resolve().parents[1]  # tests/: hostile.py and hostile_cli.py
REAL = HERE / "data" / "real"
MEMORY_LIMIT = 3 << 30  # virtual memory of a case process: torch and a model need ~1.5 GB
SECRET = "s3cr3t-hunter2"


def run_cases(
    cases: list[dict], folder: Path, timeout: float = 600, memory: int = MEMORY_LIMIT
) -> dict[str, dict]:
    """The cases' results by name, run in one subprocess under the memory limit."""
    folder.mkdir(parents=True, exist_ok=True)
    spec, out = folder / "cases.json", folder / "results.json"
    spec.write_text(json.dumps(cases))

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    proc = subprocess.run(
        [sys.executable, str(HERE / "hostile_cli.py"), str(spec), str(out)],
        cwd=HERE.parent,
        preexec_fn=limit,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "TQDM_DISABLE": "1"},
    )
    results = {r["name"]: r for r in json.loads(out.read_text())} if out.exists() else {}
    assert len(results) == len(cases), proc.stderr[-3000:]
    return results


def one_line_error(r: dict, *phrases: str, problems: bool = False) -> None:
    assert r["escaped"] is None, f"{r['name']}: {r['escaped']}"
    lines = r["stderr"].strip().splitlines()
    assert r["rc"] == 2, (r["name"], r["rc"], r["stderr"][-2000:])
    assert "Traceback" not in r["stderr"]
    errors = [x for x in lines if x.startswith("error: ")]
    if problems:  # "error: N problems in the inputs ..." and a line a problem
        assert len(errors) == 1 and lines[0] == errors[0], (r["name"], lines)
        assert all(x.startswith("  ") for x in lines[1:]), (r["name"], lines)
    else:
        assert lines == errors and len(errors) == 1, (r["name"], lines)
    for p in phrases:
        assert p in r["stderr"], (r["name"], p, r["stderr"])


def goes_on(r: dict, phrase: str) -> list[str]:
    """A run that goes on: exit 0, no traceback, ``phrase`` in one-line warnings."""
    assert r["escaped"] is None, f"{r['name']}: {r['escaped']}"
    assert r["rc"] == 0, (r["name"], r["rc"], r["stderr"][-2000:])
    assert "Traceback" not in r["stderr"]
    said = [x for x in r["stderr"].splitlines() if phrase in x]
    assert said, (r["name"], phrase, r["stderr"][-2000:])
    return said


def case(name: str, *argv: str, timeout: float = 60, **env: str) -> dict:
    return {"name": name, "argv": list(argv), "timeout": timeout, "env": env}


# --- inputs ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict:
    """Every hostile file and server of the suite."""
    d = tmp_path_factory.mktemp("hostile")
    w: dict = {"dir": d}
    made = write_log(d / "good.mcap", seconds=4)
    w["good"] = made.path
    w["short"] = write_log(d / "short.mcap", seconds=6.5).path
    # Audio that lies: a rate of 8 kHz with 0.1 s blocks of 48 kHz; a 5-hour gap; one
    # 100 MB block.
    noise = np.random.default_rng(0).normal(0, 800, 4800).astype("<i2").tobytes()
    w["audio_rate"] = rewrite_log(
        made, d / "audio_rate.mcap", [(T0_NS + k * 100_000_000, noise, 8000) for k in range(30)]
    )
    w["audio_gap"] = rewrite_log(
        made,
        d / "audio_gap.mcap",
        [(T0_NS, noise[:3200], 16000), (T0_NS + 5 * 3600 * 10**9, noise[:3200], 16000)],
    )
    w["audio_block"] = rewrite_log(made, d / "audio_block.mcap", [(T0_NS, bytes(100 << 20), 16000)])
    w["no_utterances"] = rewrite_log(made, d / "no_utterances.mcap", utterances=False)
    # Files that are not regular.
    for name in ("fifo.txt", "fifo.yml", "fifo.mp4", "fifo.mcap"):
        os.mkfifo(d / name)
    (d / "zero.eaf").symlink_to("/dev/zero")
    people = d / "people.csv"
    people.write_text("id,role,name\nA,human,woman\nB,human,man\nrobot,robot,robot\n")
    w["people"] = people
    vtt = d / "t.vtt"
    vtt.write_text(
        "WEBVTT\n\n00:00:00.500 --> 00:00:02.000\n<v A>Hello there.\n\n"
        "00:00:02.500 --> 00:00:04.000\n<v B>Hi, how are you?\n"
    )
    w["vtt"] = vtt
    # Corpus list files.
    (d / "nul.txt").write_text(f"{made.path}\nlogs/a\0b.mcap\n")
    (d / "long.txt").write_text("x" * 100_000 + ".mcap\n")
    (d / "devzero.txt").write_text("file:///dev/zero\n")
    (d / "gs.txt").write_text("gs://bucket/day/s0.mcap\n")
    secret = d / "secret.conf"
    secret.write_text(f"password = {SECRET}\napi_key={SECRET}\n")
    (d / "secret.txt").symlink_to(secret)
    # ELAN: a 300-digit TIME_VALUE; a parent cycle (UC3 -> xds@UC3 -> UC3).
    eaf = (REAL / "childproject_example.eaf").read_text(encoding="utf-8")
    (d / "huge_time.eaf").write_text(
        eaf.replace('TIME_VALUE="3150"', f'TIME_VALUE="{"9" * 300}"'), encoding="utf-8"
    )
    (d / "cycle.eaf").write_text(
        eaf.replace(
            'PARTICIPANT="UC3" TIER_ID="UC3"',
            'PARENT_REF="xds@UC3" PARTICIPANT="UC3" TIER_ID="UC3"',
        ),
        encoding="utf-8",
    )
    kids = "".join(f"{s},human,{s}\n" for s in ("CHI", "FA1", "FA2", "UC1", "UC2", "UC3"))
    (d / "kids.csv").write_text("id,role,name\n" + kids)
    # Calibration files.
    cam = {"fx": 500, "fy": 500, "cx": 32, "cy": 24, "position": [0, 0, 1], "look_at": [1, 0, 1]}
    matrix = (
        "%YAML:1.0\nscene:\n  camera_matrix: !!opencv-matrix\n    {}\n"
        "  position: [0, 0, 1]\n  look_at: [1, 0, 1]\n"
    )
    for name, text in {
        "cal_list.json": "[1, 2, 3]",
        "cal_type.json": json.dumps({"scene": {**cam, "fx": "abc"}}),
        "cal_count.yml": matrix.format("rows: 3\n    cols: 3\n    dt: d\n    data: [1, 2, 3]"),
        "cal_20gb.yml": matrix.format("rows: 50000\n    cols: 50000\n    dt: d\n    data: [1]"),
        "cal_nosize.yml": matrix.format("dt: d\n    data: [1, 0, 3, 0, 1, 3, 0, 0, 1]"),
    }.items():
        (d / name).write_text(text)
    # Whisper JSON whose start is a 300-digit integer.
    (d / "whisper.json").write_text(
        '{"segments": [{"start": ' + "9" * 300 + ', "end": 2.0, "text": "hello", "speaker": "A"}]}'
    )
    # Model files: a copy of the shipped model, one claiming huge frames, one of 1e30 weights.
    shutil.copy(default_model_path(), d / "m.pt")
    ckpt = torch.load(default_model_path(), map_location="cpu", weights_only=True)
    torch.save(
        {
            **ckpt,
            "frames": {**ckpt["frames"], "frames_per_camera": 32, "width": 512, "height": 512},
        },
        d / "huge_frames.pt",
    )
    torch.save(
        {
            **ckpt,
            "model": {
                k: torch.full_like(v, 1e30) if v.is_floating_point() else v
                for k, v in ckpt["model"].items()
            },
        },
        d / "weights_1e30.pt",
    )
    # Servers: replies an LLM endpoint must not be trusted with.
    w["bad_status"], _ = raw_http_server(b"HTXP/9 what is this\r\n\r\n")
    w["long_header"], _ = raw_http_server(b"HTTP/1.1 200 OK\r\nX-A: " + b"a" * 70_000 + b"\r\n\r\n")
    w["many_headers"], _ = raw_http_server(
        b"HTTP/1.1 200 OK\r\n" + b"".join(b"X-%d: 1\r\n" % i for i in range(150)) + b"\r\n"
    )
    w["trickle"], _ = raw_http_server(completion('{"respond_to": "none"}'), trickle_s=0.2)
    w["other_host"], w["other_got"] = raw_http_server(completion('{"respond_to": "A"}'))
    w["redirect"], _ = raw_http_server(
        b"HTTP/1.1 302 Found\r\nLocation: http://localhost:%d/v1/chat/completions\r\n"
        b"Content-Length: 0\r\n\r\n" % w["other_host"]
    )
    w["good_llm"], _ = raw_http_server(completion('{"respond_to": "none"}'))
    w["silent"], _ = raw_http_server(None)  # an S3 endpoint that never answers
    return w


def cli_cases(w: dict) -> list[dict]:
    d, good = w["dir"], str(w["good"])
    imp = ["record", "import", "-p", str(w["people"]), "--blank-video", "64x48@5"]
    llm = [
        "eval",
        str(w["short"]),
        "--workers",
        "0",
        "--llm-model",
        "m",
        "--llm-timeout",
        "3",
        "--no-llm-cache",
        "--llm-url",
    ]
    return [
        # audio in a log
        case("audio_rate", "record", "transcribe", str(w["audio_rate"]), "-o", str(d / "o1.mcap")),
        case("audio_gap", "record", "transcribe", str(w["audio_gap"]), "-o", str(d / "o2.mcap")),
        case(
            "audio_block", "record", "transcribe", str(w["audio_block"]), "-o", str(d / "o3.mcap")
        ),
        # files that are not regular
        case("fifo_list", "eval", str(d / "fifo.txt"), "--workers", "0"),
        case(
            "fifo_calibration",
            *imp,
            "-t",
            str(w["vtt"]),
            "--calibration",
            str(d / "fifo.yml"),
            "-o",
            str(d / "o4.mcap"),
        ),
        case(
            "devzero_eaf",
            "record",
            "annotate",
            good,
            "-a",
            str(d / "zero.eaf"),
            "-o",
            str(d / "o5.mcap"),
        ),
        case(
            "fifo_scene",
            "record",
            "import",
            "-p",
            str(w["people"]),
            "--scene",
            str(d / "fifo.mp4"),
            "--blank-video",
            "64x48@5",
            "-t",
            str(w["vtt"]),
            "-o",
            str(d / "o6.mcap"),
        ),
        case(
            "fifo_train",
            "train",
            str(d / "fifo.mcap"),
            "--out",
            str(d / "o7.pt"),
            "--epochs",
            "1",
            "--no-progress",
        ),
        # corpus list entries
        *(
            case(f"list_{n}", "eval", str(d / f"{n}.txt"), "--workers", "0")
            for n in ("nul", "long", "devzero", "gs")
        ),
        case("uri_devzero", "eval", "file:///dev/zero", "--workers", "0"),
        case("uri_gs", "eval", "gs://bucket/day/", "--workers", "0"),
        # ELAN time values and tier parents
        case(
            "eaf_huge_time",
            "record",
            "import",
            "-p",
            str(d / "kids.csv"),
            "--blank-video",
            "16x16@1",
            "-a",
            str(d / "huge_time.eaf"),
            "-o",
            str(d / "o8.mcap"),
        ),
        case(
            "eaf_cycle",
            "record",
            "import",
            "-p",
            str(d / "kids.csv"),
            "--blank-video",
            "16x16@1",
            "-a",
            str(d / "cycle.eaf"),
            "-o",
            str(d / "o9.mcap"),
        ),
        # camera calibration files
        *(
            case(
                f"calibration_{n}",
                *imp,
                "-t",
                str(w["vtt"]),
                "--calibration",
                str(d / f"cal_{n}"),
                "-o",
                str(d / f"cal_{n}.mcap"),
            )
            for n in ("list.json", "type.json", "count.yml", "20gb.yml", "nosize.yml")
        ),
        # the LLM endpoint's replies; a redirect to another host, with a key
        *(
            case(f"llm_{n}", *llm, f"http://127.0.0.1:{w[n]}/v1", timeout=120)
            for n in ("bad_status", "long_header", "many_headers")
        ),
        # a byte every 0.2 s: cut at a 0.5-s deadline for the whole answer (each one waits
        # it), which no wait for a packet would reach
        case(
            "llm_trickle",
            *llm,
            f"http://127.0.0.1:{w['trickle']}/v1",
            "--llm-timeout",
            "0.5",
            timeout=120,
        ),
        case("llm_redirect", *llm, f"http://127.0.0.1:{w['redirect']}/v1", MHRI_LLM_API_KEY=SECRET),
        # output onto an input
        case(
            "eval_json_onto_model",
            "eval",
            good,
            "--workers",
            "0",
            "--model",
            str(d / "m.pt"),
            "--json",
            str(d / "m.pt"),
        ),
        case(
            "train_out_onto_init",
            "train",
            good,
            "--init",
            str(d / "m.pt"),
            "--out",
            str(d / "m.pt"),
            "--no-progress",
        ),
        case(
            "train_json_onto_init",
            "train",
            good,
            "--init",
            str(d / "m.pt"),
            "--folds",
            "2",
            "--json",
            str(d / "m.pt"),
            "--no-progress",
        ),
        case(
            "eval_json_onto_listed_log",
            "eval",
            str(d / "listed.txt"),
            "--workers",
            "0",
            "--json",
            good,
        ),
        # corpus list file: a symlink to a secret file
        case("list_secret", "eval", str(d / "secret.txt"), "--workers", "0"),
        # an S3 endpoint that accepts the connection and never answers
        case(
            "s3_silent",
            "eval",
            f"s3://bucket/day/s0.mcap?endpoint_override=127.0.0.1:"
            f"{w['silent']}&scheme=http&region=us-east-1",
            "--workers",
            "0",
            MHRI_REMOTE_TIMEOUT="0.5",
            AWS_ACCESS_KEY_ID="x",
            AWS_SECRET_ACCESS_KEY="y",
            AWS_EC2_METADATA_DISABLED="true",
        ),
        # --workers 1000 on this machine
        case("workers_1000", "eval", good, str(w["short"]), "--workers", "1000", timeout=180),
        # training
        case(
            "train_no_utterances",
            "train",
            str(w["no_utterances"]),
            good,
            "--out",
            str(d / "o10.pt"),
            "--epochs",
            "1",
            "--no-progress",
            timeout=180,
        ),
        case(
            "train_only_empty",
            "train",
            str(w["no_utterances"]),
            "--out",
            str(d / "o11.pt"),
            "--epochs",
            "1",
            "--no-progress",
        ),
        case(
            "init_huge_frames",
            "train",
            good,
            "--init",
            str(d / "huge_frames.pt"),
            "--out",
            str(d / "o12.pt"),
            "--no-progress",
        ),
        case(
            "init_1e30",
            "train",
            good,
            "--init",
            str(d / "weights_1e30.pt"),
            "--out",
            str(d / "o13.pt"),
            "--epochs",
            "1",
            "--no-progress",
        ),
        # the two old cases
        case("whisper_300_digits", *imp, "-t", str(d / "whisper.json"), "-o", str(d / "o14.mcap")),
        case("save_proc", good, "--save", "/proc/o.rrd"),
        # caches for test_damaged_caches_...: a decoded session and LLM answers
        case("seed_session", *seed_train(w), MHRI_CACHE=str(d / "seed")),
        case("seed_llm", *seed_llm(w), MHRI_CACHE=str(d / "seed")),
    ]


def seed_train(w: dict) -> list[str]:
    return [
        "train",
        str(w["good"]),
        "--out",
        str(w["dir"] / "seed.pt"),
        "--epochs",
        "1",
        "--no-progress",
    ]


def seed_llm(w: dict) -> list[str]:
    return [
        "eval",
        str(w["good"]),
        "--workers",
        "0",
        "--llm-model",
        "m",
        "--llm-url",
        f"http://127.0.0.1:{w['good_llm']}/v1",
    ]


@pytest.fixture(scope="module")
def results(world, tmp_path_factory) -> dict[str, dict]:
    (world["dir"] / "listed.txt").write_text(f"{world['good']}\n")
    cache = tmp_path_factory.mktemp("cache")
    cases = cli_cases(world)
    for c in cases:
        c["env"].setdefault("MHRI_CACHE", str(cache))
    return run_cases(cases, tmp_path_factory.mktemp("run"))


def test_audio_that_lies_is_one_line(results):
    one_line_error(results["audio_rate"], "sample rate is wrong")
    one_line_error(results["audio_gap"], "samples")
    one_line_error(results["audio_block"])


def test_files_that_are_not_regular_are_one_line(results):
    one_line_error(results["fifo_list"], "FIFO")
    one_line_error(results["fifo_calibration"], "FIFO")
    one_line_error(results["devzero_eaf"], "a device", problems=True)
    one_line_error(results["fifo_scene"], "FIFO", problems=True)
    one_line_error(results["fifo_train"], "FIFO")


def test_corpus_list_entries_and_uris_are_one_line(results):
    for name in ("list_nul", "list_long"):
        one_line_error(
            results[name],
            "line 2 of the list file is not the path"
            if name == "list_nul"
            else "line 1 of the list file is not the path",
        )
    one_line_error(results["list_devzero"], "line 1 of the list file is not the path")
    one_line_error(results["list_gs"], "gs.txt: line 1", "'gs' is not supported")
    one_line_error(results["uri_devzero"], "not a regular file")
    one_line_error(results["uri_gs"], "'gs' is not supported")
    assert results["uri_gs"]["seconds"] < 10


def test_elan_times_and_hierarchy_are_clear_errors(results):
    one_line_error(results["eaf_huge_time"], problems=True)
    one_line_error(results["eaf_cycle"], "cycle (UC3 -> xds@UC3 -> UC3)", problems=True)


def test_calibration_files_are_one_line_without_opencv_errors(results):
    for name, phrase in (
        ("list.json", "not a map"),
        ("type.json", "not a number"),
        ("count.yml", "9 numbers"),
        ("20gb.yml", "50000x50000"),
        ("nosize.yml", "rows"),
    ):
        r = results[f"calibration_{name}"]
        one_line_error(r, phrase)
        assert "cv2" not in r["stderr"]


def test_bad_llm_replies_are_no_decision_and_the_run_goes_on(results):
    for name, phrase in (
        ("bad_status", "malformed HTTP reply (BadStatusLine"),
        ("long_header", "malformed HTTP reply (LineTooLong"),
        ("many_headers", "more than 100 headers"),
        ("trickle", "timed out"),
    ):
        r = results[f"llm_{name}"]
        said = goes_on(r, phrase)
        assert len(said) == 4 and all(x.startswith("warning: ") for x in said), said
    # --llm-timeout 0.5 is a deadline for the whole answer: 4 answers, not 4 x 90 s
    assert results["llm_trickle"]["seconds"] < 60


def test_a_redirect_is_not_followed_and_the_key_stays(results, world):
    said = goes_on(results["llm_redirect"], "redirects are not followed")
    assert len(said) == 4
    assert not world["other_got"], world["other_got"]
    assert SECRET not in results["llm_redirect"]["stderr"]


def test_no_output_onto_an_input(results, world):
    before = default_model_path().read_bytes()
    for name in (
        "eval_json_onto_model",
        "train_out_onto_init",
        "train_json_onto_init",
        "eval_json_onto_listed_log",
    ):
        one_line_error(results[name], "is also an input")
    assert (world["dir"] / "m.pt").read_bytes() == before
    assert world["good"].stat().st_size > 0


def test_a_list_file_is_not_echoed(results):
    r = results["list_secret"]
    one_line_error(r, "not shown")
    assert SECRET not in r["stderr"] + r["stdout"]


def test_a_silent_store_has_a_deadline(results):
    one_line_error(results["s3_silent"])
    assert results["s3_silent"]["seconds"] < 30


def test_workers_are_capped(results):
    said = goes_on(results["workers_1000"], "--workers 1000 capped to")
    assert len(said) == 1


def test_training_refuses_what_it_cannot_learn_from(results):
    said = goes_on(results["train_no_utterances"], "no utterances")
    assert len(said) == 1 and said[0].startswith("skipped "), said
    one_line_error(results["train_only_empty"], "none of the logs has an utterance")
    one_line_error(results["init_huge_frames"], "over the")
    one_line_error(results["init_1e30"], "not finite or over")


def test_the_two_old_cases(results):
    one_line_error(results["whisper_300_digits"], problems=True)
    one_line_error(results["save_proc"], "/proc/o.rrd")


# --- caches ---------------------------------------------------------------------------------
def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _huge_header(entry: bytes) -> bytes:
    """The entry with its 'video' array's header claiming 10^18 bytes (a valid header)."""
    import zipfile

    src = zipfile.ZipFile(io.BytesIO(entry))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "video.npy":
                header = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    header, {"descr": "|u1", "fortran_order": False, "shape": (10**6,) * 3}
                )
                data = header.getvalue() + data[128:]
            dst.writestr(info.filename, data)
    return buf.getvalue()


def _bomb(size: int = 3 << 30) -> bytes:
    """A zip of one 'video.npy' member that inflates to ``size`` bytes of zeros (an
    honest header, CRC and sizes) in a few MB. The deflate stream is one fully flushed
    64 MiB block repeated, so it is built in a second, not by compressing 3 GB."""
    import struct
    import zlib

    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "|u1", "fortran_order": False, "shape": (size,)}
    )
    head = header.getvalue()
    block = bytes(64 << 20)
    n, rest = divmod(size, len(block))
    c = zlib.compressobj(1, zlib.DEFLATED, -15)
    first = c.compress(head) + c.flush(zlib.Z_FULL_FLUSH)
    c2 = zlib.compressobj(1, zlib.DEFLATED, -15)
    repeat = c2.compress(block) + c2.flush(zlib.Z_FULL_FLUSH)
    tail = c2.compress(bytes(rest)) + c2.flush(zlib.Z_FINISH)
    data = first + repeat * n + tail
    crc = zlib.crc32(head)
    for _ in range(n):
        crc = zlib.crc32(block, crc)
    crc = zlib.crc32(bytes(rest), crc)
    name, total = b"video.npy", len(head) + size
    local = (
        struct.pack(
            "<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, 8, 0, 0, crc, len(data), total, len(name), 0
        )
        + name
    )
    central = (
        struct.pack(
            "<4sHHHHHHIIIHHHHHII",
            b"PK\x01\x02",
            20,
            20,
            0,
            8,
            0,
            0,
            crc,
            len(data),
            total,
            len(name),
            0,
            0,
            0,
            0,
            0,
            0,
        )
        + name
    )
    end = struct.pack(
        "<4sHHHHIIH", b"PK\x05\x06", 0, 0, 1, 1, len(central), len(local) + len(data), 0
    )
    return local + data + central + end


def _beside(bomb: bytes, entry: bytes) -> bytes:
    """The bomb as the 'video' member of an entry otherwise whole (``entry``'s other
    arrays appended)."""
    import zipfile

    buf = io.BytesIO(bomb)
    with zipfile.ZipFile(io.BytesIO(entry)) as src, zipfile.ZipFile(buf, "a") as dst:
        for info in src.infolist():
            if info.filename != "video.npy":
                dst.writestr(info.filename, src.read(info))
    return buf.getvalue()


def test_damaged_caches_are_rebuilt_with_one_warning(results, world, tmp_path):
    """A decoded-session entry and LLM answers, written by the first run (``results``),
    are damaged in every way the issue lists, and a second run (each case with its own
    damage) warns once, rebuilds and exits 0."""
    assert results["seed_session"]["rc"] == results["seed_llm"]["rc"] == 0, results["seed_llm"]
    seed = world["dir"] / "seed"
    train, llm = seed_train(world), seed_llm(world)
    (entry,) = (seed / "session").glob("*.npz")
    answers = sorted((seed / "llm").rglob("*.json"))
    assert answers
    data = entry.read_bytes()
    with np.load(entry) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    damage = {
        "truncated": data[: len(data) // 2],
        "huge_shape": _huge_header(data),
        "wrong_shape": _npz_bytes({**arrays, "timing": arrays["timing"][:, :1]}),
        "wrong_meta_types": _npz_bytes(
            {**arrays, "meta": np.array(json.dumps({**meta, "ids": 7, "texts": {"a": 1}}))}
        ),
        "deep_meta": _npz_bytes({**arrays, "meta": np.array("[" * 100_000 + "]" * 100_000)}),
        "zip_bomb": _beside(_bomb(), data),
        # well-formed, every value in range, but its labels are not the log's
        "contradicting_labels": _npz_bytes(
            {
                **arrays,
                "speaker": np.where(
                    arrays["speaker"] >= 0,
                    (arrays["speaker"] + 1) % len(meta["ids"]),
                    arrays["speaker"],
                ),
            }
        ),
    }
    cases = []
    for name, blob in damage.items():
        cache = tmp_path / name
        shutil.copytree(seed, cache)
        (cache / "session" / entry.name).write_bytes(blob)
        cases.append(case(f"session_{name}", *train, MHRI_CACHE=str(cache)))
    for name in ("fifo", "devzero", "garbage", "deep"):
        cache = tmp_path / f"llm_{name}"
        shutil.copytree(seed, cache)
        for a in cache.joinpath("llm").rglob("*.json"):
            a.unlink()
            if name == "fifo":
                os.mkfifo(a)
            elif name == "devzero":
                a.symlink_to("/dev/zero")
            else:
                a.write_text("[" * 30_000 if name == "deep" else "\x00\xff" * 20_000)
        cases.append(case(f"llm_cache_{name}", *llm, MHRI_CACHE=str(cache)))
    second = run_cases(cases, tmp_path / "second")
    for name in damage:
        said = goes_on(second[f"session_{name}"], "damaged cache entry")
        assert len(said) == 1 and said[0].startswith("warning: "), said
    assert "contradict the log's" in second["session_contradicting_labels"]["stderr"]
    with np.load(tmp_path / "contradicting_labels" / "session" / entry.name) as z:
        assert np.array_equal(z["speaker"], arrays["speaker"])  # rebuilt from the log
    for name in ("fifo", "devzero", "garbage", "deep"):
        said = goes_on(second[f"llm_cache_{name}"], "damaged answer cache entry")
        assert len(said) == len(answers), said


# --- llm-server -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def server(llm_server) -> int:
    """The run's one ``mhri-replay llm-server`` (conftest), under the memory limit; its port."""
    return llm_server[1]


def _ask(port: int, body: bytes, headers: dict[str, str], timeout: float = 60):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        conn.request("POST", "/v1/chat/completions", body, headers)
        r = conn.getresponse()
        return r.status, json.loads(r.read())
    finally:
        conn.close()


def test_the_server_holds_its_ground(server):
    port = server
    msgs = [{"role": "user", "content": "A says: robot, where is the lift? Whom do you answer?"}]
    ok = json.dumps({"messages": msgs, "max_tokens": 4}).encode()
    js = {"Content-Type": "application/json"}
    # A prompt of about 8k tokens (a body near 1 MB) is refused before generating, at once.
    long = json.dumps(
        {"messages": [{"role": "user", "content": "word " * 8000}], "max_tokens": 4}
    ).encode()
    t0 = time.monotonic()
    status, d = _ask(port, long, js)
    assert status == 413 and "tokens" in d["error"]["message"]
    huge = json.dumps({"messages": [{"role": "user", "content": "w" * 900_000}]}).encode()
    assert _ask(port, huge, js)[0] == 413
    assert time.monotonic() - t0 < 30
    # ... and the next normal request is answered.
    assert _ask(port, ok, js, timeout=60)[0] == 200
    # A web page: text/plain, another Host (DNS rebinding), another Origin.
    assert _ask(port, ok, {"Content-Type": "text/plain"})[0] == 415
    assert _ask(port, ok, {**js, "Host": f"evil.example:{port}"})[0] == 403
    assert _ask(port, ok, {**js, "Origin": "http://evil.example"})[0] == 403
    assert _ask(port, ok, {**js, "Origin": f"http://localhost:{port}"})[0] == 200


def _trickle(port: int, every_s: float, limit_s: float) -> float:
    """Seconds until the server closes a connection that sends its request a byte every
    ``every_s`` (bounded: gives up after ``limit_s``)."""
    body = json.dumps({"messages": [{"role": "user", "content": "hi"}]}).encode()
    req = (
        f"POST /v1/chat/completions HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
    ).encode() + body
    t0 = time.monotonic()
    with socket.create_connection(("127.0.0.1", port), timeout=limit_s) as s:
        for k in range(len(req)):
            if time.monotonic() - t0 > limit_s:
                break
            try:
                s.sendall(req[k : k + 1])
            except OSError:
                break  # closed by the server
            s.settimeout(every_s)
            try:
                if s.recv(1, socket.MSG_PEEK) == b"":
                    break
            except TimeoutError:
                pass
            except OSError:
                break
    return time.monotonic() - t0


def test_the_server_bounds_a_request_however_it_is_sent(server, llm_server_read_s):
    """Issue 32: a request trickled a byte a second is cut at the read deadline (its
    --read-timeout, 3 s here; 10 s by default), not a time-out a packet; a schema of 150
    nested objects is refused at once, and a normal request is answered after both."""
    port = server
    took = _trickle(port, 1.0, 40)
    assert llm_server_read_s - 1 < took < llm_server_read_s + 5, took
    schema: dict = {"type": "string", "enum": [f"v{k}" for k in range(50)]}
    for k in range(150):
        schema = {"type": "object", "properties": {f"p{k}": schema}}
    body = json.dumps(
        {
            "messages": [{"role": "user", "content": "hi"}],
            "max_tokens": 4,
            "response_format": {"type": "json_schema", "json_schema": {"schema": schema}},
        }
    ).encode()
    t0 = time.monotonic()
    status, d = _ask(port, body, {"Content-Type": "application/json"})
    assert status == 400 and time.monotonic() - t0 < 10, (status, d)
    enum = json.dumps(
        {
            "messages": [{"role": "user", "content": "hi"}],
            "max_tokens": 4,
            "response_format": {
                "type": "json_schema",
                "json_schema": {
                    "schema": {"type": "string", "enum": [f"v{k}" for k in range(5000)]}
                },
            },
        }
    )
    assert _ask(port, enum.encode(), {"Content-Type": "application/json"})[0] == 413
    msgs = [{"role": "user", "content": "Whom do you answer?"}]
    assert (
        _ask(
            port,
            json.dumps({"messages": msgs, "max_tokens": 4}).encode(),
            {"Content-Type": "application/json"},
        )[0]
        == 200
    )


# --- the one opener -------------------------------------------------------------------------
def test_the_opener_bounds_every_read(tmp_path):
    """Sized before reading, and a file that grows past its limit while it is read is an
    error, not a read past the limit (the opener is what every reader above uses)."""
    from mhri_replay.core.errors import InputError
    from mhri_replay.core.files import open_input, read_input

    f = tmp_path / "t.txt"
    f.write_bytes(b"x" * 100)
    assert read_input(f, "transcript", 100) == b"x" * 100
    with pytest.raises(InputError, match="is 100 bytes, over the 99 byte limit"):
        read_input(f, "transcript", 99)
    with open_input(f, "transcript", 150) as r:
        f.write_bytes(b"y" * 400)  # the same inode, grown
        with pytest.raises(InputError, match="grew while it was read"):
            r.read()
    with pytest.raises(InputError, match="a folder"):
        read_input(tmp_path, "transcript", 100)
    with pytest.raises(InputError, match="NUL|null"):
        read_input(str(f) + "\0", "transcript", 100)


# --- the fourth round: weights files, face topics, Whisper folders, video, the race ----------
def _weights_with(
    path: Path, meta_change=None, arrays_change=None, raw_meta: str | None = None
) -> Path:
    """A copy of the shipped weights-only file with its metadata or arrays changed."""
    from safetensors import safe_open
    from safetensors.numpy import save_file

    from mhri_replay.model.checkpoint import default_weights_path
    from mhri_replay.model.weights import META_KEY

    with safe_open(str(default_weights_path()), "numpy") as f:
        meta = json.loads(f.metadata()[META_KEY])
        arrays = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - not a dict
    if meta_change:
        meta_change(meta)
    if arrays_change:
        arrays_change(arrays)
    save_file(arrays, str(path), metadata={META_KEY: raw_meta or json.dumps(meta)})
    return path


def _jpeg_of(width: int, height: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", np.zeros((height, width, 3), np.uint8))
    return buf.tobytes()


@pytest.fixture(scope="module")
def round4(tmp_path_factory) -> dict:
    """The fourth round's hostile files."""
    from hostile import face_message

    d = tmp_path_factory.mktemp("round4")
    w: dict = {"dir": d}
    made = write_log(d / "good.mcap", seconds=4)
    w["good"] = made.path
    u = made.utterances[0]
    mid = (u.start_ns + u.end_ns) // 2
    box = [(10.0, 10.0), (30.0, 10.0), (30.0, 30.0), (10.0, 30.0)]
    marks = [(15.0, 15.0), (25.0, 15.0), (20.0, 20.0), (16.0, 26.0), (24.0, 26.0)]
    # 2: landmarks at +-1e308 (finite, but the head pose overflows); values at the bound
    w["faces_1e308"] = rewrite_log(
        made,
        d / "faces_1e308.mcap",
        faces=[("scene", mid, face_message(mid, box, "A", [(1e308, -1e308)] * 5))],
    )
    w["faces_edge"] = rewrite_log(
        made,
        d / "faces_edge.mcap",
        faces=[
            (
                "scene",
                mid + k,
                face_message(
                    mid + k,
                    [
                        (-16000.0, -16000.0),
                        (16000.0, -16000.0),
                        (16000.0, 16000.0),
                        (-16000.0, 16000.0),
                    ],
                    "A",
                    [(16000.0, -16000.0)] * 5,
                ),
            )
            for k in range(3)
        ],
    )
    # 5: 30,000 faces messages in one utterance (a 4 MB log)
    one = face_message(mid, box, "A", marks)
    w["faces_many"] = rewrite_log(
        made,
        d / "faces_many.mcap",
        faces=[("scene", u.start_ns + k * 20_000, one) for k in range(30_000)],
    )
    # 5: frames of 8000x8000 (inside the 8192 limit a side) replayed as H.264
    big = _jpeg_of(8000, 8000)
    cams = tuple(
        dataclasses.replace(c, width=8000, height=8000, cx=4000, cy=4000) for c in made.info.cameras
    )
    info = dataclasses.replace(made.info, cameras=cams)
    w["frames_8000"] = rewrite_log(
        type(made)(
            made.path,
            info,
            [(c, t, big) for c, t, _ in made.frames],
            made.utterances,
            made.annotations,
            [],
        ),
        d / "frames_8000.mcap",
    )
    # 1: a planted 'default' in the working folder: a checkpoint, a FIFO, a folder
    for name in ("planted", "fifo", "folder", "clean"):
        (d / name).mkdir()
    ckpt = torch.load(default_model_path(), map_location="cpu", weights_only=True)
    torch.save(
        {**ckpt, "model": {k: torch.zeros_like(v) for k, v in ckpt["model"].items()}},
        d / "planted" / "default",
    )
    os.mkfifo(d / "fifo" / "default")
    (d / "folder" / "default").mkdir()
    # 2, 6, 7: weights files
    _weights_with(
        d / "w_3e38.safetensors",
        arrays_change=lambda a: a.__setitem__(
            "step.w_feat1", np.full_like(a["step.w_feat1"], 3e38)
        ),
    )
    _weights_with(d / "w_deep.safetensors", raw_meta="[" * 100_000 + "]" * 100_000)
    _weights_with(
        d / "w_hashed.safetensors",
        meta_change=lambda m: m.__setitem__("text_encoder", "hashed:" + "9" * 5000),
    )
    _weights_with(
        d / "w_name.safetensors",
        meta_change=lambda m: m.__setitem__("name", "\x1b]0;pwned\x07\nINJECTED \x1b[2J"),
    )
    # 4: Whisper folders (the packaged model's files, damaged)
    from importlib.util import find_spec

    from mhri_replay.recorders.asr import PACKAGED_WHISPER

    pkg = (
        Path(next(iter(find_spec(PACKAGED_WHISPER["whisper-base"][1]).submodule_search_locations)))
        / "data"
    )
    for name in ("fw_fifo", "fw_notok", "fw_deep", "hf_deep", "hf_sparse"):
        (d / name).mkdir()
        for f in pkg.glob("*.json"):
            shutil.copy(f, d / name / f.name)
        (d / name / "model.bin").write_bytes(b"\0" * 1024)
    (d / "fw_fifo" / "config.json").unlink()
    os.mkfifo(d / "fw_fifo" / "config.json")
    (d / "fw_notok" / "tokenizer.json").unlink()
    for name in ("fw_deep", "hf_deep"):
        (d / name / "config.json").write_text("[" * 100_000 + "]" * 100_000)
    with open(d / "hf_sparse" / "model.safetensors", "wb") as f:
        f.truncate(100 << 30)  # 100 GiB, sparse
    w["audio_log"] = write_log(d / "audio.mcap", seconds=3, audio=True).path
    # 10: a key file given as a dialogue transcript; 11: a leftover of a killed --in-place
    (d / "key.txt").write_text(f"api_key={SECRET}\npassword = {SECRET}\n")
    people = d / "people.csv"
    people.write_text("id,role,name\nA,human,woman\nB,human,man\nrobot,robot,robot\n")
    w["people"] = people
    shutil.copy(made.path, d / "inplace.mcap")
    dead = subprocess.Popen(["true"])
    dead.wait()
    w["leftover"] = d / f".inplace.{dead.pid}-0123abcd.tmp.mcap"
    w["leftover"].write_bytes(b"half a log")
    w["live_leftover"] = d / f".inplace.{os.getpid()}-4567cdef.tmp.mcap"
    w["live_leftover"].write_bytes(b"a writer still at work")
    vtt = d / "t.vtt"
    vtt.write_text("WEBVTT\n\n00:00:00.500 --> 00:00:02.000\n<v A>Hello there.\n")
    w["vtt"] = vtt
    return w


def round4_cases(w: dict) -> list[dict]:
    d, good = w["dir"], str(w["good"])
    ev = ["eval", good, "--workers", "0"]
    tr = ["record", "transcribe", str(w["audio_log"]), "-o"]
    return [
        # 1
        {
            **case("planted_default", *ev, "--predictions", str(d / "p_planted.csv")),
            "cwd": str(d / "planted"),
        },
        {
            **case("clean_default", *ev, "--predictions", str(d / "p_clean.csv")),
            "cwd": str(d / "clean"),
        },
        {**case("fifo_default", *ev), "cwd": str(d / "fifo")},
        {**case("folder_default", *ev), "cwd": str(d / "folder")},
        {**case("dot_slash_fifo", *ev, "--model", "./default"), "cwd": str(d / "fifo")},
        case("unknown_bundled", *ev, "--model", "nosuchmodel"),
        # 2
        case("faces_1e308", "eval", str(w["faces_1e308"]), "--workers", "0"),
        case(
            "faces_edge",
            "eval",
            str(w["faces_edge"]),
            "--workers",
            "0",
            "--predictions",
            str(d / "p_edge.csv"),
        ),
        case("weights_3e38", *ev, "--model", str(d / "w_3e38.safetensors")),
        # 5
        case("faces_many", "eval", str(w["faces_many"]), "--workers", "0", timeout=120),
        case(
            "faces_many_replay", str(w["faces_many"]), "--save", str(d / "o_many.rrd"), timeout=120
        ),
        case(
            "frames_8000_video",
            str(w["frames_8000"]),
            "--cameras",
            "video",
            "--save",
            str(d / "o8000.rrd"),
            timeout=120,
        ),
        # 6
        case("weights_deep", *ev, "--model", str(d / "w_deep.safetensors")),
        case("weights_hashed", *ev, "--model", str(d / "w_hashed.safetensors")),
        case("model_passwd", *ev, "--model", "/etc/passwd"),
        # 7
        case("weights_name", *ev, "--model", str(d / "w_name.safetensors")),
        # 4
        *(
            case(
                f"whisper_{n}",
                *tr,
                str(d / f"o_{n}.mcap"),
                "--engine",
                f"{'faster-whisper' if n.startswith('fw') else 'whisper'}:{d / n}",
            )
            for n in ("fw_fifo", "fw_notok", "fw_deep", "hf_deep", "hf_sparse")
        ),
        # 10
        case(
            "dialogue_key",
            "record",
            "import",
            "-p",
            str(w["people"]),
            "--blank-video",
            "16x16@1",
            "-t",
            str(d / "key.txt"),
            "-o",
            str(d / "o_key.mcap"),
        ),
        # 11
        case(
            "inplace",
            "record",
            "annotate",
            str(d / "inplace.mcap"),
            "-t",
            str(w["vtt"]),
            "--in-place",
        ),
    ]


@pytest.fixture(scope="module")
def results4(round4, tmp_path_factory) -> dict[str, dict]:
    cache = tmp_path_factory.mktemp("cache4")
    cases = round4_cases(round4)
    for c in cases:
        c["env"].setdefault("MHRI_CACHE", str(cache))
    # The video case in a process of its own, under the 4 GB (a replay's viewer
    # threads reserve more address space than 3 GB leaves them beside torch).
    alone = [c for c in cases if c["name"] == "frames_8000_video"]
    rest = [c for c in cases if c not in alone]
    return {
        **run_cases(rest, tmp_path_factory.mktemp("run4")),
        **run_cases(alone, tmp_path_factory.mktemp("run4v"), memory=4 << 30),
    }


def _response_p(path: Path) -> np.ndarray:
    import csv

    with open(path, newline="") as f:
        # a row an utterance and method: the model's scored rows (the rules beside it give
        # decisions without probabilities)
        return np.array(
            [
                float(r["response_p"])
                for r in csv.DictReader(f)
                if r["scored"] == "True" and r["response_p"] != ""
            ]
        )


def test_a_bundled_name_is_never_a_file_of_the_working_folder(results4, round4):
    d = round4["dir"]
    for name in ("planted_default", "clean_default", "fifo_default", "folder_default"):
        r = results4[name]
        assert r["escaped"] is None and r["rc"] == 0, (name, r["stderr"][-2000:])
    # the planted checkpoint (all weights zero) would predict otherwise
    planted, clean = _response_p(d / "p_planted.csv"), _response_p(d / "p_clean.csv")
    assert len(clean) and np.array_equal(planted, clean)
    scores = [
        [line.split()[:8] for line in results4[n]["stdout"].splitlines()[:5]]
        for n in ("planted_default", "clean_default")
    ]
    assert scores[0] == scores[1], scores
    one_line_error(results4["dot_slash_fifo"], "FIFO")
    one_line_error(results4["unknown_bundled"], "nor a bundled model", "./NAME")


def test_face_values_and_weights_give_finite_results_or_one_line(results4, round4):
    one_line_error(results4["faces_1e308"], "landmarks", "within")
    r = results4["faces_edge"]
    assert r["escaped"] is None and r["rc"] == 0, r["stderr"][-2000:]
    p = _response_p(round4["dir"] / "p_edge.csv")
    assert len(p) and np.isfinite(p).all(), p
    one_line_error(results4["weights_3e38"], "step.w_feat1", "over 10000")


def test_memory_from_small_logs_is_one_line(results4):
    for name in ("faces_many", "faces_many_replay"):
        one_line_error(results4[name], "20,000 camera frames and faces messages")
    one_line_error(results4["frames_8000_video"], "8000x8000", "--cameras jpeg")


def test_crafted_weights_metadata_is_one_line(results4):
    one_line_error(results4["weights_deep"], "nested deeper")
    one_line_error(results4["weights_hashed"], "at most 6 digits")
    one_line_error(results4["model_passwd"], "not a mhri-replay checkpoint")


def test_a_name_from_a_weights_file_reaches_the_terminal_printable(results4):
    r = results4["weights_name"]
    assert r["escaped"] is None and r["rc"] == 0, r["stderr"][-2000:]
    out = r["stdout"] + r["stderr"]
    assert "\x1b" not in out and "\x07" not in out
    assert not any(line.startswith("INJECTED") for line in out.splitlines())
    assert "\\x1b]0;pwned" in out


def test_whisper_folders_are_one_line(results4):
    one_line_error(results4["whisper_fw_fifo"], "FIFO")
    one_line_error(results4["whisper_fw_notok"], "no tokenizer.json")
    for name in ("whisper_fw_deep", "whisper_hf_deep"):
        one_line_error(results4[name], "nested deeper")
    one_line_error(results4["whisper_hf_sparse"], "over the")


def test_a_dialogue_transcript_is_not_echoed(results4):
    r = results4["dialogue_key"]
    one_line_error(r, "key.txt:1", "not shown", problems=True)
    assert SECRET not in r["stderr"] + r["stdout"]


def test_in_place_leftovers_of_a_killed_run_are_removed(results4, round4):
    r = results4["inplace"]
    assert r["escaped"] is None and r["rc"] == 0, r["stderr"][-2000:]
    assert not round4["leftover"].exists()
    assert round4["live_leftover"].exists()  # a writer that still runs keeps its file
    assert not [p for p in round4["dir"].glob(".inplace.*") if p != round4["live_leftover"]]


@pytest.mark.slow
def test_the_whisper_cache_is_rebuilt_with_one_warning(round4, tmp_path, monkeypatch):
    """A FIFO in the tool's own Whisper cache, and a damaged model.bin in it: each run
    warns once, rebuilds the cache and transcribes. The cache is the one `record
    transcribe` makes, joined here in this process (no transcription needed for it)."""
    from mhri_replay.recorders.asr import packaged_whisper

    seed = tmp_path / "seed"
    monkeypatch.setenv("MHRI_CACHE", str(seed))
    packaged_whisper("whisper-base")
    (folder,) = (seed / "whisper").iterdir()
    cases = []
    for name in ("fifo", "model_bin", "cut"):
        cache = tmp_path / name
        shutil.copytree(seed, cache)
        f = cache / "whisper" / folder.name
        if name == "fifo":
            (f / "vocabulary.json").unlink()
            os.mkfifo(f / "vocabulary.json")
        elif name == "model_bin":
            st = (f / "model.bin").stat()
            with open(f / "model.bin", "r+b") as out:
                out.write(b"\xff" * 100)
            os.utime(f / "model.bin", ns=(st.st_atime_ns, st.st_mtime_ns))  # hide it
        else:
            os.truncate(f / "model.bin", 1000)
        cases.append(
            case(
                name,
                "record",
                "transcribe",
                str(round4["audio_log"]),
                "-o",
                str(tmp_path / f"o_{name}.mcap"),
                MHRI_CACHE=str(cache),
                timeout=300,
            )
        )
    second = run_cases(cases, tmp_path / "second")
    for name in ("fifo", "model_bin", "cut"):
        said = goes_on(second[name], "damaged Whisper cache")
        assert len(said) == 1 and said[0].startswith("warning: "), said


@pytest.mark.slow
def test_a_path_swapped_for_a_fifo_never_hangs(round4, tmp_path):
    """The race of issue 32: while the commands run, a thread swaps each input between a
    regular file and a FIFO (rename, as fast as it can). Every run ends, with its result
    or one line, never waiting on the FIFO: each library gets the descriptor checked."""
    import threading

    from mhri_replay.model.checkpoint import default_weights_path

    d = tmp_path
    swapped = {
        "model.safetensors": default_weights_path().read_bytes(),
        "good.mcap": round4["good"].read_bytes(),
        "scene.avi": _avi(d / "made.avi"),
    }
    for name, data in swapped.items():
        (d / f"real.{name}").write_bytes(data)
        shutil.copy(d / f"real.{name}", d / name)
        os.mkfifo(d / f"fifo.{name}")
    stop = threading.Event()

    def swap() -> None:
        k = 0
        while not stop.is_set():
            for name in swapped:  # a new link to the file or the FIFO, renamed over the path
                tmp = d / f".swap.{name}"
                os.link(d / f"{'fifo' if k % 2 else 'real'}.{name}", tmp)
                os.replace(tmp, d / name)
            k += 1
            time.sleep(0.002)

    cases = []
    for k in range(6):
        cases.append(
            case(
                f"weights_{k}",
                "eval",
                str(round4["good"]),
                "--workers",
                "0",
                "--model",
                str(d / "model.safetensors"),
                timeout=60,
            )
        )
        cases.append(
            case(
                f"annotate_{k}",
                "record",
                "annotate",
                str(d / "good.mcap"),
                "-t",
                str(round4["vtt"]),
                "-o",
                str(d / f"a{k}.mcap"),
                timeout=60,
            )
        )
        cases.append(
            case(
                f"scene_{k}",
                "record",
                "import",
                "-p",
                str(round4["people"]),
                "--scene",
                str(d / "scene.avi"),
                "-t",
                str(round4["vtt"]),
                "-o",
                str(d / f"s{k}.mcap"),
                timeout=60,
            )
        )
    t = threading.Thread(target=swap, daemon=True)
    t.start()
    try:
        got = run_cases(cases, d / "run", timeout=900)
    finally:
        stop.set()
        t.join()
    for name, r in got.items():
        assert r["escaped"] is None, (name, r["escaped"])  # a hang is "hang"
        assert "Traceback" not in r["stderr"]
        if r["rc"] != 0:
            errors = [x for x in r["stderr"].splitlines() if x.startswith("error: ")]
            assert r["rc"] == 2 and len(errors) == 1, (name, r["stderr"][-1500:])


def _avi(path: Path) -> bytes:
    import cv2

    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for i in range(30):
        w.write(np.full((48, 64, 3), i * 8, np.uint8))
    w.release()
    return path.read_bytes()


# --- the fifth round: methods from outside (tables, plug-ins, endpoints) -------------------
ESC = "\x1b]0;pwned\x07"  # sets a terminal's title
FORGED = "\nFORGED 1 row"  # a newline that would start a table row of its own
FORMULA = "=cmd|' /C calc'!A0"

PLUGIN = """
from mhri_replay.engine.methods import decision


class Base:
    name = "plug"

    def predictions(self, log):
        utts, _ = log.labels()
        return [decision(u.id, i) for i, u in enumerate(utts)]


class Notes(Base):
    def notes(self):
        return ["NOTE-FROM-THE-PLUGIN"]

    def describe(self):
        return {"plugin": {"said": "DESCRIBED-BY-THE-PLUGIN"}}

    def majority(self, ids):
        return "none"


class CheckRaises(Base):
    def check(self, log):
        raise KeyError("no such thing")


class ReportRaises(Base):
    def report(self):
        raise ValueError("report broke")


class NameRaises(Base):
    @property
    def name(self):
        raise RuntimeError("name broke")


class WrongTypes(Base):
    def predictions(self, log):
        ps = super().predictions(log)
        ps[0].response_probs = "not a map"
        return ps


class Short(Base):
    def predictions(self, log):
        return super().predictions(log)[:3]


class Unknown(Base):
    def predictions(self, log):
        return super().predictions(log) + [decision("u999-nobody", 99)]


class Twice(Base):
    def predictions(self, log):
        ps = super().predictions(log)
        return ps + ps[:1]


class Stranger(Base):
    def predictions(self, log):
        utts, _ = log.labels()
        return [decision(u.id, i, ("robot",)) for i, u in enumerate(utts)]
"""


def _table(path: Path, made, edit=None, fmt: str = "csv") -> Path:
    """A predictions table of ``made``'s log (every utterance 'none'), changed by
    ``edit(rows)``."""
    import pandas as pd

    rows = [
        {
            "session": made.info.session_id,
            "utterance_id": u.id,
            "response_pred": "none",
            "response_probs": json.dumps({"none": 0.7, "A": 0.2, "B": 0.1}),
            "model_seconds": 0.01,
            "total_seconds": 0.02,
        }
        for u in made.utterances
    ]
    if edit:
        edit(rows)
    df = pd.DataFrame(rows)
    if fmt == "csv":
        df.to_csv(path, index=False)
    else:
        df.to_parquet(path, index=False)
    return path


def _crafted(made, path: Path) -> Path:
    """``made`` with a crafted session id, metadata value, utterance ids and texts."""
    from mhri_replay.logs.format import Utterance  # noqa: F401 - the records replaced

    info = dataclasses.replace(
        made.info,
        session_id="s" + ESC + FORGED,
        extra={**made.info.extra, "site": "lab" + ESC + FORGED},
    )
    utts, anns = [], {}
    for k, u in enumerate(made.utterances):
        uid = f"u{k}{ESC}" if k % 2 else u.id
        text = [FORMULA, ESC + "hello" + FORGED, "+1 plus", "@SUM(A1)", "-2", "'=quoted"][k % 6]
        utts.append(dataclasses.replace(u, id=uid, text=text))
        anns[uid] = dataclasses.replace(made.annotations[u.id], utterance_id=uid)
    return rewrite_log(type(made)(made.path, info, made.frames, utts, anns, []), path)


@pytest.fixture(scope="module")
def round5(tmp_path_factory) -> dict:
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = tmp_path_factory.mktemp("hostile5")
    w: dict = {"dir": d}
    made = write_log(d / "good.mcap", seconds=8)
    w["made"], w["good"] = made, made.path
    w["crafted"] = _crafted(made, d / "crafted.mcap")
    people = d / "people.csv"
    people.write_text("id,role,name\nA,human,Person A\nB,human,Person B\nrobot,robot,Robot\n")
    w["people"] = people
    # 5: tables that are not regular files, and tables that ask for more than they hold
    os.mkfifo(d / "fifo.csv")
    (d / "folder.parquet").mkdir()
    (d / "zero.csv").symlink_to("/dev/zero")
    with open(d / "sparse.csv", "wb") as f:
        f.truncate(1 << 30)  # 1 GiB, sparse
    (d / "wide.csv").write_text(",".join(f"c{k}" for k in range(5000)) + "\n")
    big = "x" * (1 << 20)  # one megabyte, 2,000 times: a dictionary page and indices
    pq.write_table(
        pa.table(
            {
                "session": [made.info.session_id] * 2000,
                "utterance_id": [f"u{k}" for k in range(2000)],
                "response_pred": pa.array([big] * 2000).dictionary_encode(),
            }
        ),
        d / "bomb.parquet",
        compression="zstd",
        use_dictionary=True,
    )
    w["bomb_size"] = (d / "bomb.parquet").stat().st_size
    # 6, 7: impossible values
    first = lambda key, value: lambda rows: rows[1].__setitem__(key, value)  # noqa: E731
    bad = {
        "nan": first("response_probs", '{"none": NaN, "A": 0.5, "B": 0.5}'),
        "inf": first("response_probs", '{"none": Infinity, "A": 0.0, "B": 0.0}'),
        "negative": first("response_probs", '{"none": -0.5, "A": 1.0, "B": 0.5}'),
        "huge": first("response_probs", '{"none": 1e308, "A": 0.0, "B": 0.0}'),
        "sum": first("response_probs", '{"none": 0.2, "A": 0.2, "B": 0.2}'),
        "timing": first("model_seconds", -1e300),
        "twice": first("response_pred", "A+A"),
        "robot": first("response_pred", "robot"),
        "deep": first("response_probs", "[" * 30_000 + "]" * 30_000),
    }
    for name, edit in bad.items():
        _table(d / f"t_{name}.csv", made, edit)
    _table(d / "t_good.csv", made)
    # 8, 9: python: methods
    (d / "plugins").mkdir()
    (d / "plugins" / "hostile_plugins.py").write_text(PLUGIN)
    # 10: a video that states 100,000 frames a second
    import cv2

    vw = cv2.VideoWriter(str(d / "fast.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 100_000, (64, 48))
    for i in range(20):
        vw.write(np.full((48, 64, 3), i * 8, np.uint8))
    vw.release()
    vtt = d / "t.vtt"
    vtt.write_text("WEBVTT\n\n00:00:00.000 --> 00:00:00.000\n<v A>Hi.\n")
    w["vtt"] = vtt
    # 13: 100,000 faces messages in a small log
    from hostile import face_message

    u = made.utterances[1]
    one = face_message(
        u.start_ns, [(4.0, 4.0), (20.0, 4.0), (20.0, 20.0), (4.0, 20.0)], "A", [(10.0, 10.0)] * 5
    )
    w["faces_100k"] = rewrite_log(
        made,
        d / "faces_100k.mcap",
        faces=[("scene", u.start_ns + k * 2_000, one) for k in range(100_000)],
    )
    # 1, 3, 4, 12: endpoints
    w["escape_llm"], _ = raw_http_server(
        b"HTTP/1.1 500 " + ESC.encode() + b"\r\nContent-Type: text/plain\r\nContent-Length: 30"
        b"\r\nConnection: close\r\n\r\n" + (ESC + "\nFORGED body...").encode()[:30]
    )
    w["silent"], _ = raw_http_server(None)
    w["counting"], w["counted"] = raw_http_server(completion('{"respond_to": "none"}'))
    w["secret_llm"], w["secret_got"] = raw_http_server(
        b"HTTP/1.1 503 Busy\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
    )
    body = json.dumps(
        {
            "choices": [
                {"index": 0, "message": {"role": "assistant", "content": '{"respond_to": "none"}'}}
            ]
        }
    ).encode()
    w["slow_body"], _ = _headers_then_trickle(
        b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: "
        + str(len(body)).encode()
        + b"\r\nConnection: close\r\n\r\n",
        body,
        0.2,
    )
    return w


def _headers_then_trickle(head: bytes, body: bytes, every_s: float) -> tuple[int, list]:
    """A server that sends ``head`` at once, then ``body`` a byte each ``every_s``."""
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)

    def answer(conn: socket.socket) -> None:
        with conn:
            try:
                conn.settimeout(30)
                conn.recv(1 << 16)
                conn.sendall(head)
                for b in body:
                    conn.sendall(bytes([b]))
                    time.sleep(every_s)
            except OSError:
                pass

    def loop() -> None:
        while True:
            conn, _ = srv.accept()
            threading.Thread(target=answer, args=(conn,), daemon=True).start()

    threading.Thread(target=loop, daemon=True).start()
    return srv.getsockname()[1], []


def round5_cases(w: dict) -> list[dict]:
    d, good, crafted = w["dir"], str(w["good"]), str(w["crafted"])
    ev = ["eval", good, "--workers", "0"]
    url = "http://127.0.0.1:{}/v1"
    plug = str(d / "plugins")

    def py(name: str, *argv: str, cls: str) -> dict:
        return {
            **case(name, *argv, "--model", f"python:hostile_plugins:{cls}"),
            "pythonpath": [plug],
        }

    return [
        # 1: escapes from a log and from a peer
        case(
            "esc_failures",
            "failures",
            crafted,
            "--workers",
            "0",
            "--model",
            "rule:never",
            "--by",
            "site",
        ),
        case(
            "esc_diff",
            "diff",
            crafted,
            "--model",
            "rule:never",
            "--model",
            "rule:text",
            "--save",
            str(d / "o_diff.rrd"),
            "--by",
            "site",
        ),
        case("esc_eval_by", "eval", crafted, "--workers", "0", "--by", "site"),
        case(
            "esc_llm",
            *ev,
            "--llm-url",
            url.format(w["escape_llm"]),
            "--llm-model",
            "m",
            "--no-llm-cache",
            "--llm-timeout",
            "5",
        ),
        # 2: formulas into every CSV writer; and back
        case("csv_eval", "eval", crafted, "--workers", "0", "--predictions", str(d / "o_eval.csv")),
        case(
            "csv_replay",
            crafted,
            "--export",
            str(d / "o_replay.csv"),
            "--save",
            str(d / "o_replay.rrd"),
            "--cameras",
            "jpeg",
        ),
        case(
            "csv_export", "record", "export", crafted, "--to", "csv", "-o", str(d / "o_export.csv")
        ),
        # 3: --model llm:URL#MODEL takes --llm-timeout and --no-llm-cache
        case(
            "llm_timeout",
            *ev,
            "--model",
            f"llm:{url.format(w['silent'])}#m",
            "--llm-timeout",
            "0.5",
            "--no-llm-cache",
            timeout=120,
        ),
        case("llm_cache_seed", *ev, "--model", f"llm:{url.format(w['counting'])}#m"),
        case(
            "llm_no_cache", *ev, "--model", f"llm:{url.format(w['counting'])}#m", "--no-llm-cache"
        ),
        # 4: credentials in the URL
        case(
            "llm_secret",
            *ev,
            "--model",
            f"llm:http://user:{SECRET}@127.0.0.1:{w['secret_llm']}/v1#m",
            "--json",
            str(d / "o_secret.json"),
            MHRI_CACHE=str(d / "cache_secret"),
        ),
        # 5: tables
        *(
            case(f"table_{n}", *ev, "--model", f"predictions:{d / n}")
            for n in (
                "fifo.csv",
                "folder.parquet",
                "zero.csv",
                "sparse.csv",
                "wide.csv",
                "bomb.parquet",
            )
        ),
        # 6, 7: impossible values; --json of a method without probabilities
        *(
            case(f"values_{n}", *ev, "--model", f"predictions:{d / f't_{n}.csv'}")
            for n in ("nan", "inf", "negative", "huge", "sum", "timing", "twice", "robot", "deep")
        ),
        case("json_valid", *ev, "--model", "rule:never", "--json", str(d / "o_valid.json")),
        # 8, 9: python: methods
        *(
            py(f"py_{cls}", *ev, cls=cls)
            for cls in (
                "CheckRaises",
                "ReportRaises",
                "NameRaises",
                "WrongTypes",
                "Short",
                "Unknown",
                "Twice",
                "Stranger",
            )
        ),
        py("py_notes_json", *ev, "--json", str(d / "o_notes.json"), cls="Notes"),
        py(
            "py_notes_replay",
            good,
            "--save",
            str(d / "o_notes.rrd"),
            "--cameras",
            "jpeg",
            cls="Notes",
        ),
        # 10: a video of 100,000 frames a second
        case(
            "video_100k_fps",
            "record",
            "import",
            "-p",
            str(w["people"]),
            "--scene",
            str(d / "fast.avi"),
            "--blank-video",
            "64x48@5",
            "-t",
            str(w["vtt"]),
            "-o",
            str(d / "o_fast.mcap"),
            "--force",
        ),
        # 12: 20 methods without --save; a body cut at the deadline
        {
            **case(
                "diff_20",
                "diff",
                good,
                *(a for _ in range(20) for a in ("--model", "rule:majority")),
            ),
            "cwd": str(d),
        },
        case(
            "llm_slow_body",
            *ev,
            "--llm-url",
            url.format(w["slow_body"]),
            "--llm-model",
            "m",
            "--no-llm-cache",
            "--llm-timeout",
            "0.5",
            timeout=120,
        ),
        # 13: 100,000 faces messages
        case("faces_100k", "eval", str(w["faces_100k"]), "--workers", "0"),
    ]


@pytest.fixture(scope="module")
def results5(round5, tmp_path_factory) -> dict[str, dict]:
    cache = tmp_path_factory.mktemp("cache5")
    cases = round5_cases(round5)
    for c in cases:
        c["env"].setdefault("MHRI_CACHE", str(cache))
    # The cases that write a recording in a process of their own, under the 4 GB
    # (Rerun's threads reserve more address space than 3 GB leaves them beside torch).
    rec = {"esc_diff", "csv_replay", "py_notes_replay", "diff_20", "video_100k_fps"}
    out = run_cases([c for c in cases if c["name"] not in rec], tmp_path_factory.mktemp("run5"))
    for c in cases:  # one a process: a process's recordings add up
        if c["name"] in rec:
            out.update(run_cases([c], tmp_path_factory.mktemp("run5r"), memory=4 << 30))
    return out


def _clean(r: dict) -> str:
    """A case's output, checked to hold no terminal control and no forged line."""
    out = r["stdout"] + r["stderr"]
    assert "\x1b" not in out and "\x07" not in out, (r["name"], out[-1500:])
    assert not any(line.startswith("FORGED") for line in out.splitlines()), r["name"]
    return out


def test_what_a_log_or_a_peer_says_is_printed_printable(results5):
    for name in ("esc_failures", "esc_diff", "esc_eval_by", "esc_llm"):
        r = results5[name]
        assert r["escaped"] is None and r["rc"] == 0, (name, r["stderr"][-2000:])
        assert "Traceback" not in r["stderr"]
        out = _clean(r)
        assert "\\x1b]0;pwned\\x07" in out, (name, out[-2000:])
    said = goes_on(results5["esc_llm"], "HTTP 500")
    assert len(said) >= 4 and all(x.startswith("warning: ") for x in said), said


def test_no_csv_writer_writes_a_formula_and_import_reads_the_text_back(results5, round5, tmp_path):
    import csv

    d = round5["dir"]
    for name in ("csv_eval", "csv_replay", "csv_export"):
        r = results5[name]
        assert r["escaped"] is None and r["rc"] == 0, (name, r["stderr"][-2000:])
    for out in ("o_eval.csv", "o_replay.csv", "o_export.csv"):
        with open(d / out, newline="", encoding="utf-8") as f:
            cells = [c for row in csv.reader(f) for c in row]
        assert cells and not [
            c
            for c in cells
            if c[:1] in ("=", "+", "@", "\t", "\r") or (c[:1] == "-" and not _number(c))
        ], (out, cells[:40])
    # the export imports back to the same texts (the neutralising undone)
    again = run_cases(
        [
            case(
                "import_back",
                "record",
                "import",
                "-p",
                str(round5["people"]),
                "--blank-video",
                "64x48@5",
                "-a",
                str(d / "o_export.csv"),
                "-o",
                str(tmp_path / "again.mcap"),
            )
        ],
        tmp_path / "run",
    )
    r = again["import_back"]
    assert r["rc"] == 0, r["stderr"][-2000:]
    from mhri_replay.logs.reader import SessionLog

    texts = [u.text for u in SessionLog(tmp_path / "again.mcap").labels()[0]]
    want = [u.text for u in SessionLog(round5["crafted"]).labels()[0]]
    # every neutralised text exactly (a text with a newline is another matter: the import
    # reads a CSV line by line)
    assert len(texts) == len(want)
    assert [t for t, x in zip(texts, want, strict=True) if "\n" not in x] == [
        x for x in want if "\n" not in x
    ]
    assert FORMULA in texts and "'=quoted" in texts and "+1 plus" in texts


def _number(cell: str) -> bool:
    try:
        float(cell)
        return True
    except ValueError:
        return False


def test_llm_specs_take_the_llm_options(results5, round5):
    r = results5["llm_timeout"]
    said = goes_on(r, "within 0.5 s")
    assert r["seconds"] < 60, r["seconds"]  # 6 utterances at 0.5 s, not at 60
    assert len(said) >= 4
    seeded = results5["llm_cache_seed"]
    assert seeded["rc"] == 0, seeded["stderr"][-2000:]
    r = results5["llm_no_cache"]
    assert r["rc"] == 0, r["stderr"][-2000:]
    # each human turn asked by the first run, and again by the second (none from the cache)
    humans = sum(u.speaker != "robot" for u in round5["made"].utterances)
    assert humans and len(round5["counted"]) == 2 * humans, (humans, len(round5["counted"]))


def test_credentials_in_an_endpoint_url_are_never_shown_or_stored(results5, round5):
    r = results5["llm_secret"]
    goes_on(r, "HTTP 503")
    assert SECRET not in r["stdout"] + r["stderr"]
    assert SECRET not in (round5["dir"] / "o_secret.json").read_text()
    cached = [f for f in (round5["dir"] / "cache_secret").rglob("*") if f.is_file()]
    assert not [f for f in cached if SECRET in f.read_text(errors="replace") + str(f)]
    sent = b"".join(round5["secret_got"])
    assert b"Authorization: Basic " in sent and SECRET.encode() not in sent.split(b"\r\n")[0]


def test_predictions_tables_are_opened_checked_and_bounded(results5, round5):
    one_line_error(results5["table_fifo.csv"], "FIFO")
    one_line_error(results5["table_folder.parquet"], "a folder")
    one_line_error(results5["table_zero.csv"], "a device")
    one_line_error(results5["table_sparse.csv"], "over the 268,435,456 byte limit")
    one_line_error(results5["table_wide.csv"], "5,000 columns")
    assert round5["bomb_size"] < 100_000
    one_line_error(results5["table_bomb.parquet"], "byte")
    for name in ("table_sparse.csv", "table_bomb.parquet"):
        assert results5[name]["seconds"] < 20, (name, results5[name]["seconds"])


def test_impossible_values_are_refused_and_json_is_json(results5, round5):
    for name, phrase in (
        ("nan", "not a number in [0, 1]"),
        ("inf", "not a number in [0, 1]"),
        ("negative", "not a number in [0, 1]"),
        ("huge", "not a number in [0, 1]"),
        ("sum", "sum to 0.6"),
        ("timing", "model_seconds is -1e+300"),
        ("twice", "one human twice"),
        ("robot", "'robot', who is not a human"),
        ("deep", "nested deeper"),
    ):
        one_line_error(results5[f"values_{name}"], phrase)
    r = results5["json_valid"]
    assert r["rc"] == 0, r["stderr"][-2000:]

    def bare(token: str) -> None:
        raise AssertionError(f"bare {token} in --json")

    json.loads((round5["dir"] / "o_valid.json").read_text(), parse_constant=bare)


def test_python_methods_fail_in_one_line_and_their_output_is_checked(results5):
    for name, phrase in (
        ("CheckRaises", "check() failed (KeyError"),
        ("ReportRaises", "report() failed (ValueError: report broke)"),
        ("NameRaises", "name failed (RuntimeError: name broke)"),
        ("WrongTypes", "response_probs is a str"),
        ("Unknown", "'u999-nobody' is not in the log"),
        ("Twice", "two decisions for utterance"),
        ("Stranger", "'robot', who is not a human"),
    ):
        one_line_error(results5[f"py_{name}"], phrase, "--model python:hostile_plugins:")
    r = results5["py_Short"]
    assert r["rc"] == 0 and r["escaped"] is None, r["stderr"][-2000:]
    assert "got no prediction from the method: scored as no decision" in r["stdout"]


def test_a_python_methods_notes_and_describe_reach_the_output(results5, round5):
    r = results5["py_notes_json"]
    assert r["rc"] == 0, r["stderr"][-2000:]
    table = json.loads((round5["dir"] / "o_notes.json").read_text())
    assert table["plugin"] == {"said": "DESCRIBED-BY-THE-PLUGIN"}
    r = results5["py_notes_replay"]
    assert r["rc"] == 0, r["stderr"][-2000:]
    assert "note: NOTE-FROM-THE-PLUGIN" in r["stderr"]


def test_a_video_of_100000_fps_is_refused_naming_the_video(results5):
    r = results5["video_100k_fps"]
    one_line_error(r, "fast.avi", problems=r["stderr"].count("\n") > 1)
    assert ".tmp.mcap" not in r["stderr"]


def test_the_minor_ones(results5, round5):
    r = results5["diff_20"]
    assert r["rc"] == 0, r["stderr"][-2000:]
    assert (round5["dir"] / "diff_20_methods.rrd").exists()
    said = goes_on(results5["llm_slow_body"], "timed out")
    assert not any("not JSON" in x for x in said), said


def test_faces_messages_are_counted_before_they_are_decoded(results5):
    r = results5["faces_100k"]
    one_line_error(r, "100,000 faces messages")
    assert r["seconds"] < 10, r["seconds"]


def test_the_server_shares_its_connection_slots(server):
    """Issue 40: 40 connections that send nothing (all 32 slots and more) do not keep a
    normal request out: idle slots are reclaimed for it; a 503 says when to come back;
    an answer of 256 characters is within the schema's limit."""
    from mhri_replay.llm.server import MAX_CHOICE_CHARS

    port = server
    idle = [socket.create_connection(("127.0.0.1", port), timeout=10) for _ in range(40)]
    try:
        time.sleep(0.5)
        msgs = [{"role": "user", "content": "Whom do you answer?"}]
        t0 = time.monotonic()
        for _ in range(3):
            status, _ = _ask(
                port,
                json.dumps({"messages": msgs, "max_tokens": 2}).encode(),
                {"Content-Type": "application/json"},
                timeout=60,
            )
            assert status == 200
        assert time.monotonic() - t0 < 60
    finally:
        for s in idle:
            s.close()
    enum = {"type": "string", "enum": ["a" * MAX_CHOICE_CHARS, "b"]}
    body = json.dumps(
        {
            "messages": msgs,
            "max_tokens": 2,
            "response_format": {"type": "json_schema", "json_schema": {"schema": enum}},
        }
    ).encode()
    assert _ask(port, body, {"Content-Type": "application/json"})[0] == 200


def test_a_connection_that_finds_no_slot_gets_503_with_retry_after():
    """The slots of ``llm.server.ChatServer`` (no model needed: nothing is generated).
    Busy connections are never closed for a newcomer: one past the slots gets 503 with
    Retry-After; a peer over its share gives way with its own idle connection."""
    import threading

    from mhri_replay.llm.server import MAX_CONNECTIONS, MAX_PEER_CONNECTIONS, ChatServer

    srv = ChatServer(None, 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    port = srv.server_address[1]
    held = []
    try:
        for _ in range(MAX_CONNECTIONS):
            held.append(socket.create_connection(("127.0.0.1", port), timeout=10))
        deadline = time.monotonic() + 10
        while len(srv.slots) < MAX_PEER_CONNECTIONS and time.monotonic() < deadline:
            time.sleep(0.05)
        # one peer (this process) holds its share; its longest idle gave way to the rest
        assert len(srv.slots) == MAX_PEER_CONNECTIONS, len(srv.slots)
        for slot in list(srv.slots.values()):
            slot.idle_since = None  # busy: answering a request
        late = socket.create_connection(("127.0.0.1", port), timeout=10)
        reply = late.recv(4096).decode()
        assert reply.startswith("HTTP/1.1 503"), reply
        assert "Retry-After: 1" in reply
        late.close()
    finally:
        for s in held:
            s.close()
        srv.shutdown()
        srv.server_close()
