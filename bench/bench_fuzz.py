"""Fuzzing the readers of untrusted files: logs (info, replay, eval), the caches and
corpus list files; and what a cut-off log keeps.

\b
    python bench/bench_fuzz.py --cases 10000              # the full run
    python bench/bench_fuzz.py --cases 500 --cuts 120     # a quick one

Cases, drawn with a seed, in one process with a per-case watchdog (SIGALRM):
- hostile: a well-formed log with extreme contents (tests/hostile.py: escape sequences
  in names, 12,000-character utterances, 520 utterances, fx of 1e12 or Infinity, a JPEG
  header claiming 65000x65000, log times near 2^64, format version 99, only robot
  turns annotated, respond_to naming one id twice, 0 to 8 humans, ...);
- mutated: a small valid log with 1-16 bytes overwritten at random;
- cut: a small valid log cut off at a random byte;
- cache: the decoded-session cache entry of a valid log damaged (bytes overwritten, cut
  off, arrays of another shape or dtype, an array missing or added, metadata of other
  types or deeply nested, values out of range, a FIFO or /dev/zero in its place), or an
  LLM answer cache entry damaged the same ways;
- list: a corpus list file of random lines (log paths, NUL bytes, very long lines, URIs
  of any scheme, comments, invalid UTF-8, binary), resolved as a corpus;
- faces: a valid log with face topics of drawn values (within the frame, at the bounds,
  1e308, NaN, infinities), counts (0 to 200 annotations a frame, up to 25,000 messages
  in one utterance) and sizes (0 to 12 points an annotation, track ids and scores of any
  text), run as a log case;
- weights: the shipped weights-only file damaged: its header JSON (bytes, the length,
  nesting, a name with escapes, the text encoder's size, types), an array's shape, dtype
  or values (3e38, NaN); loaded (load_checkpoint) and, when it loads, run on a log;
- whisper: a Whisper folder (the packaged model's JSON files) with a FIFO, /dev/zero, a
  file missing, a nested or damaged JSON file, a 100 GiB sparse model file, a garbage
  model.bin; loaded by load_engine (faster-whisper:FOLDER and whisper:FOLDER);
- frames: a log of JPEG frames of drawn sizes (up to 8000 x 8000) and headers that lie,
  encoded as H.264 as ``--cameras video`` does (viz.video.H264Stream);
- table: a predictions table of the base log with drawn cells (decisions such as A+A or
  robot, NaN/inf/negative/1e308 probabilities, deep JSON, timings of -1e300, escapes,
  formulas, 70,000-character cells), rows dropped or repeated, as CSV or Parquet, bytes
  overwritten; read by ``--model predictions:FILE``, checked and scored;
- plugin: a ``python:`` method whose parts (check, name, report, notes, describe,
  majority, class_names) raise or return the wrong types, and whose predictions carry
  unknown or repeated ids, strangers, wrong-typed fields, impossible values;
- endpoint: the LLM method against a local endpoint whose answers are drawn (contents,
  mutated or cut bodies, lengths that lie, bad status lines, 120 headers, escapes in the
  reason phrase, a trickle past the deadline); every warning line must be printable.
Each log case runs ``info`` (inspect_log), replay (replay_session, t-SNE placement
included) and eval (evaluate_logs) with a tiny model, as the commands do; a faces case
also with the shipped model (which reads the face features), and its probabilities
must be finite. A cache case
loads the session (load_session) or the answer (AnswerCache.get): it must come back
rebuilt (the log's own utterances) or absent, with at most one warning line. A list case
runs resolve_corpus. A case ends normally or in an MhriError; anything else is a
traceback, a case past --timeout seconds is a hang. Peak memory is the process's maximum
resident set (ru_maxrss).

The cut-off measure writes one --cut-seconds log with the project's writer and cuts it
at --cuts evenly spaced bytes. A cut stands for a recorder stopped while it wrote the
chunk holding that byte; the loss is the time from that chunk's last message back to
the last message the reader gets (the target: under a second, the writer's chunk).
"""

from __future__ import annotations

import collections
import contextlib
import io
import json
import os
import resource
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

import click
import numpy as np

os.environ.setdefault("TQDM_DISABLE", "1")  # the cases are counted here, not shown
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_case(path: Path, model, steps: collections.Counter) -> None:
    from mhri_replay.apps.info import inspect_log
    from mhri_replay.engine.evaluate import evaluate_logs
    from mhri_replay.engine.replay import replay_session
    from mhri_replay.logs.reader import SessionLog

    inspect_log(path)
    steps["info"] += 1
    log = SessionLog(path)
    replay_session(model, log, seed=0)
    steps["replay"] += 1
    if log.has_annotations:
        evaluate_logs(model, [str(path)])
        steps["eval"] += 1


def damaged(base: bytes, rng: np.random.Generator, kind: str) -> bytes:
    data = bytearray(base)
    if kind == "cut":
        return bytes(data[: int(rng.integers(1, len(data)))])
    for _ in range(int(rng.integers(1, 17))):
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
    return bytes(data)


def damaged_entry(
    data: bytes,
    arrays: dict[str, np.ndarray],
    rng: np.random.Generator,
) -> bytes | str:
    """A damaged copy of a decoded-session cache entry (its bytes ``data``, its arrays);
    "fifo" or "devzero" for an entry that is not a regular file."""
    kind = str(
        rng.choice(
            [
                "bytes",
                "cut",
                "shape",
                "dtype",
                "missing",
                "extra",
                "meta_types",
                "meta_deep",
                "values",
                "fifo",
                "devzero",
            ]
        )
    )
    if kind in ("bytes", "cut"):
        return damaged(data, rng, "cut" if kind == "cut" else "mutated")
    if kind in ("fifo", "devzero"):
        return kind
    out = dict(arrays)
    name = str(rng.choice(sorted(k for k in arrays if k != "meta")))
    meta = json.loads(str(arrays["meta"]))
    if kind == "shape":
        out[name] = np.zeros(
            (int(rng.integers(0, 40)),) + arrays[name].shape[1:], arrays[name].dtype
        )
    elif kind == "dtype":
        out[name] = arrays[name].astype(str(rng.choice(["<f8", "<i4", "u1", "<U3"])))
    elif kind == "missing":
        del out[name]
    elif kind == "extra":
        out["evil"] = np.zeros(3)
    elif kind == "meta_types":
        key = str(rng.choice(sorted(meta)))
        meta[key] = [None, 7, "x", {"a": [1]}, [[1]], 1e308][int(rng.integers(6))]
        out["meta"] = np.array(json.dumps(meta))
    elif kind == "meta_deep":
        depth = int(rng.integers(9, 200_000))
        out["meta"] = np.array("[" * depth + "]" * depth)
    else:  # values out of range: a slot past the participants, NaN
        v = arrays[name].copy()
        if v.size:
            v.reshape(-1)[0] = np.nan if v.dtype.kind == "f" else 99
        out[name] = v
    buf = io.BytesIO()
    np.savez(buf, **out)
    return buf.getvalue()


def put_entry(path: Path, blob: bytes | str) -> None:
    path.unlink(missing_ok=True)
    if blob == "fifo":
        os.mkfifo(path)
    elif blob == "devzero":
        path.symlink_to("/dev/zero")
    else:
        path.write_bytes(blob)


def cache_case(rng: np.random.Generator, cache: dict, steps: collections.Counter) -> None:
    """One damaged cache entry read back: the session rebuilt, or the answer absent."""
    from mhri_replay.inputs.dataset import load_session
    from mhri_replay.llm.cache import AnswerCache, CachedAnswer

    err = io.StringIO()
    if rng.random() < 0.7:
        put_entry(cache["entry"], damaged_entry(cache["data"], cache["arrays"], rng))
        with contextlib.redirect_stderr(err):
            got = load_session(cache["log"])
        if len(got) != cache["utterances"]:
            raise AssertionError(f"rebuilt with {len(got)} utterances, not {cache['utterances']}")
        steps["session cache"] += 1
    else:
        answers = AnswerCache(cache["llm_root"])
        key = "ab" + "0" * 62
        answers.put(key, CachedAnswer('{"respond_to": "A"}', 0.5), {"model": "m"})
        blob = answers.path(key).read_bytes()
        kind = int(rng.integers(4))
        put_entry(
            answers.path(key),
            [
                "fifo",
                "devzero",
                damaged(blob, rng, "mutated"),
                ("[" * int(rng.integers(1, 100_000))).encode(),
            ][kind],
        )
        with contextlib.redirect_stderr(err):
            answers.get(key)
        steps["answer cache"] += 1
    warned = err.getvalue().splitlines()
    if len(warned) > 1 or any(not x.startswith("warning: ") for x in warned):
        raise AssertionError(f"not one warning line: {warned[:3]}")
    steps["cache warnings"] += len(warned)


LIST_LINES = [
    "{log}",
    "relative.mcap",
    "../../etc/passwd",
    "a\0b.mcap",
    "x" * 5000 + ".mcap",
    "file:///dev/zero",
    "gs://bucket/x.mcap",
    "s3://bucket/day/x.mcap",
    "http://example.com/x.mcap",
    "# a comment",
    "   ",
    "\x1b[31mred.mcap",
    "C:\\logs\\x.mcap",
    "~/x.mcap",
    "/dev/zero",
    "{log} # trailing comment",
    "zz://" + "y" * 300,
]


def list_case(
    rng: np.random.Generator, folder: Path, log: Path, steps: collections.Counter
) -> None:
    from mhri_replay.logs.corpus import resolve_corpus

    # Most lines good (a log, a comment, a blank), some of anything: half the files name
    # only logs, and the rest must be refused by a line number.
    lines = [
        (
            LIST_LINES[int(rng.integers(len(LIST_LINES)))]
            if rng.random() < 0.08
            else str(rng.choice(["{log}", "# a comment", "", "{log} # trailing comment"]))
        ).format(log=log)
        for _ in range(int(rng.integers(0, 12)))
    ]
    raw = "\n".join(lines).encode("utf-8", "surrogateescape")
    if rng.random() < 0.2:
        raw = damaged(raw or b"x", rng, "mutated")
    if rng.random() < 0.05:
        raw = rng.bytes(int(rng.integers(1, 4096)))
    path = folder / "corpus.txt"
    path.write_bytes(raw)
    resolve_corpus([str(path)])
    steps["list"] += 1


def cut_losses(folder: Path, seconds: float, cuts: int) -> list[float]:
    """Seconds of log time lost, for each of ``cuts`` evenly spaced cuts of one log.

    A cut at byte b stands for a recorder stopped while it wrote the chunk that holds b:
    by then it had recorded up to that chunk's last message. What is lost is the time
    from there back to the last message the reader gets from the cut file."""
    from conftest import write_log

    from mhri_replay.core.errors import MhriError
    from mhri_replay.logs.reader import SessionLog

    made = write_log(folder / "whole.mcap", seconds=seconds, fps=10.0, size=(64, 48))
    data = made.path.read_bytes()
    chunks = sorted(SessionLog(made.path)._chunks, key=lambda c: c.offset)
    first_ns = min(t for _, t, _ in made.frames)
    cut = folder / "cut.mcap"
    lost = []
    for k in range(1, cuts + 1):
        b = len(data) * k // (cuts + 1)
        holding = [c for c in chunks if c.offset <= b]
        if not holding:
            continue  # cut before the first chunk: nothing was recorded yet
        recorded_ns = holding[-1].end_ns
        cut.write_bytes(data[:b])
        try:
            kept = max((m.log_time_ns for m in SessionLog(cut).messages()), default=first_ns)
        except MhriError:
            kept = first_ns
        lost.append(max(0, recorded_ns - kept) / 1e9)
    return lost


KINDS = (
    "hostile",
    "mutated",
    "cut",
    "cache",
    "list",
    "faces",
    "weights",
    "whisper",
    "frames",
    "table",
    "plugin",
    "endpoint",
)
KIND_P = (0.17, 0.07, 0.05, 0.09, 0.05, 0.1, 0.08, 0.04, 0.03, 0.12, 0.1, 0.1)

_FLOOD: list[bytes] = []  # the log of 20,500 faces messages in one utterance, once written
FACE_VALUES = [
    10.0,
    0.0,
    -5.0,
    16384.0,
    -16384.0,
    16385.0,
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    -float("inf"),
    3e38,
    1e-300,
]


def faces_case(
    rng: np.random.Generator, made, path: Path, model, shipped, steps: collections.Counter
) -> None:
    """A valid log with drawn faces messages, run as a log case; the shipped model's
    probabilities must be finite."""
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
    from hostile import rewrite_log

    from mhri_replay.engine.evaluate import evaluate_logs

    wild = rng.random() < 0.5  # half the logs hold only values a camera gives

    def value() -> float:
        return (
            float(rng.uniform(-10, 60))
            if not wild or rng.random() < 0.995
            else float(FACE_VALUES[int(rng.integers(len(FACE_VALUES)))])
        )

    ids = [p.id for p in made.info.participants] + ["?", "nobody", "\x1b[31m"]
    messages = []
    u = made.utterances[int(rng.integers(len(made.utterances)))]
    flood = rng.random() < 0.03
    if flood and _FLOOD:  # the flood log is written once (the reading is what is tried)
        path.write_bytes(_FLOOD[0])
        run_case(path, model, steps)
        return
    n_msgs = 20_500 if flood else int(rng.integers(0, 60))
    one = None
    for k in range(n_msgs):
        t = (
            (u.start_ns + k * 10_000)
            if flood
            else int(rng.integers(made.frames[0][1], made.frames[-1][1]))
        )
        if one is not None and flood:
            messages.append(("scene", t, one))
            continue
        msg = ImageAnnotations()
        for _ in range(pick_count(rng, wild)):
            landmarks = rng.random() < 0.4
            p = msg.points.add(
                type=PointsAnnotation.Type.POINTS if landmarks else PointsAnnotation.Type.LINE_LOOP
            )
            n = (
                (5 if landmarks else 4)
                if not wild or rng.random() < 0.9
                else int(rng.integers(0, 13))
            )
            for _ in range(n):
                p.points.add(x=value(), y=value())
            track = (
                str(int(rng.integers(0, 4)))
                if not wild or rng.random() < 0.95
                else str(rng.choice(["-1", "x", "9" * 30, "1e3", ""]))
            )
            for key, v in (
                ("participant", str(rng.choice(ids))),
                ("track", track),
                (
                    "score",
                    str(rng.choice(["0.9", "1", "2", "nan", "-0", "x"]))
                    if wild and rng.random() < 0.1
                    else "0.8",
                ),
            ):
                p.metadata.add(key=key, value=v)
            if landmarks:
                p.metadata.add(key="part", value="landmarks")
        data = msg.SerializeToString()
        if wild and rng.random() < 0.03:
            data = damaged(data or b"\x00", rng, "mutated")
        one = data
        messages.append((str(rng.choice(["scene", "robot_eye"])), t, data))
    rewrite_log(made, path, faces=messages)
    if flood:
        _FLOOD.append(path.read_bytes())
    run_case(path, model, steps)
    rows, _ = evaluate_logs(shipped, [str(path)])
    steps["faces (shipped model)"] += 1
    # The model's own rows with probabilities (the baselines beside it have none: NaN).
    own = (
        rows[(rows["method"] == shipped.name) & rows["response_probs"].notna()]
        if "response_p" in rows
        else rows.iloc[:0]
    )
    probs = [v for text in own["response_probs"] for v in json.loads(text).values()]
    if (
        not np.isfinite(own["response_p"].to_numpy(float)).all()
        or not np.isfinite(np.asarray(probs, float)).all()
    ):
        raise AssertionError("the shipped model's probabilities are not finite")


def pick_count(rng: np.random.Generator, wild: bool) -> int:
    if not wild or rng.random() < 0.95:
        return int(rng.integers(0, 4))
    return int(rng.choice([0, 64, 65, 129, 200]))


def weights_case(
    rng: np.random.Generator, weights: dict, path: Path, log: Path, steps: collections.Counter
) -> None:
    """The shipped weights-only file damaged one way, loaded and (when it loads) run."""
    from safetensors.numpy import save_file

    from mhri_replay.engine.evaluate import evaluate_logs
    from mhri_replay.model.checkpoint import load_checkpoint
    from mhri_replay.model.weights import META_KEY

    kind = str(
        rng.choice(
            [
                "bytes",
                "cut",
                "length",
                "meta_json",
                "meta_deep",
                "meta_value",
                "name",
                "hashed",
                "shape",
                "dtype",
                "values",
            ]
        )
    )
    meta, arrays = json.loads(weights["meta"]), dict(weights["arrays"])
    raw_meta = None
    if kind in ("bytes", "cut"):
        path.write_bytes(damaged(weights["data"], rng, "cut" if kind == "cut" else "mutated"))
    elif kind == "length":
        data = bytearray(weights["data"])
        data[:8] = int(rng.choice([0, 1, 2**63, len(data), len(data) - 7])).to_bytes(8, "little")
        path.write_bytes(bytes(data))
    else:
        if kind == "meta_json":
            raw_meta = damaged(weights["meta"].encode(), rng, "mutated").decode("utf-8", "replace")
        elif kind == "meta_deep":
            depth = int(rng.integers(30, 200_000))
            raw_meta = "[" * depth + "]" * depth
        elif kind == "meta_value":
            key = str(rng.choice(sorted(meta)))
            meta[key] = [None, 7, "x", {"a": [1]}, [[1]], 1e308, -1, "9" * 5000][
                int(rng.integers(8))
            ]
        elif kind == "name":
            meta["name"] = "\x1b]0;title\x07\n" + "x" * int(rng.integers(0, 5000))
        elif kind == "hashed":
            meta["text_encoder"] = "hashed:" + str(
                rng.choice(["9" * 5000, "0", "²", "-1", "65537", "16"])
            )
        else:
            name = str(rng.choice(sorted(arrays)))
            a = arrays[name]
            if kind == "shape":
                arrays[name] = np.zeros((int(rng.integers(0, 300)),) + a.shape[1:], a.dtype)
            elif kind == "dtype":
                arrays[name] = a.astype(str(rng.choice(["<f8", "<i4", "u1", "<f2"])))
            else:
                v = a.copy()
                if v.dtype.kind == "f" and v.size:
                    v.reshape(-1)[int(rng.integers(v.size))] = float(
                        rng.choice([3e38, -3e38, 1e30, np.nan, np.inf])
                    )
                    if rng.random() < 0.5:
                        v[...] = float(rng.choice([3e38, 1e20]))
                arrays[name] = v
        save_file(arrays, str(path), metadata={META_KEY: raw_meta or json.dumps(meta)})
    lm = load_checkpoint(path)
    steps["weights loaded"] += 1
    evaluate_logs(lm, [str(log)])
    steps["weights run"] += 1


def whisper_case(
    rng: np.random.Generator, source: Path, folder: Path, steps: collections.Counter, drawn: dict
) -> None:
    """A Whisper folder damaged one way, loaded by load_engine."""
    import shutil

    from mhri_replay.recorders.asr import load_engine

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    for f in source.glob("*.json"):
        shutil.copy(f, folder / f.name)
    (folder / "model.bin").write_bytes(rng.bytes(int(rng.integers(0, 4096))))
    names = sorted(p.name for p in folder.iterdir())
    name = str(rng.choice(names))
    kind = str(rng.choice(["fifo", "devzero", "missing", "deep", "json", "sparse", "none"]))
    target = folder / name
    if kind in ("fifo", "devzero", "missing"):
        target.unlink()
        if kind == "fifo":
            os.mkfifo(target)
        elif kind == "devzero":
            target.symlink_to("/dev/zero")
    elif kind == "deep":
        depth = int(rng.integers(50, 200_000))
        (folder / "config.json").write_text("[" * depth + "]" * depth)
    elif kind == "json":
        (folder / name).write_bytes(damaged((folder / name).read_bytes() or b"{}", rng, "mutated"))
    elif kind == "sparse":
        with open(folder / str(rng.choice(["model.bin", "model.safetensors"])), "wb") as f:
            f.truncate(100 << 30)
    engine = str(rng.choice(["faster-whisper", "whisper"]))
    drawn.update(engine=engine, file=name, damage=kind)
    load_engine(f"{engine}:{folder}")
    steps["whisper loaded"] += 1


_JPEGS: dict[tuple[int, int], bytes] = {}


def frames_case(rng: np.random.Generator, folder: Path, steps: collections.Counter) -> None:
    """JPEG frames of drawn sizes (and headers that lie) encoded as --cameras video does."""
    import cv2
    from hostile import jpeg

    from mhri_replay.viz.video import H264Stream

    frames = []
    for k in range(int(rng.integers(1, 4))):
        w, h = (
            (int(rng.integers(2, 700)), int(rng.integers(2, 500)))
            if rng.random() < 0.85
            else [
                (2049, 1089),
                (1920, 1080),
                (2048, 1088),
                (4096, 2304),
                (8000, 8000),
                (1, 1),
                (8192, 8192),
            ][int(rng.integers(7))]
        )
        # Real pixels up to 1920 x 1080; larger sizes by their header only (the size is
        # checked there, before a pixel is decoded).
        if rng.random() < 0.2 or w * h > 1920 * 1080:
            data = jpeg(32, 24, (w, h))  # a header that lies (the size is what is checked)
        else:
            if (w, h) not in _JPEGS:
                _JPEGS[(w, h)] = cv2.imencode(".jpg", np.zeros((h, w, 3), np.uint8))[1].tobytes()
            data = _JPEGS[(w, h)]
        if rng.random() < 0.05:
            data = damaged(data, rng, "mutated")
        frames.append((k * 100_000_000, data))
    list(H264Stream(float(rng.choice([10.0, 0.0, 1e6])), "fuzz").encode(frames))
    steps["frames encoded"] += 1


# --- methods from outside: predictions tables, python: outputs, endpoint answers -------------
CELLS = [
    "none",
    "A",
    "B",
    "A+B",
    "B+A",
    "A+A",
    "robot",
    "Z",
    "no decision",
    "",
    "\x1b]0;t\x07",
    "=cmd|' /C calc'!A0",
    "-1",
    "x" * 70_000,
    "\nFORGED",
    "nan",
]
PROBS = [
    '{"none": 0.7, "A": 0.2, "B": 0.1}',
    '{"none": NaN, "A": 1}',
    '{"none": Infinity}',
    '{"none": -1, "A": 2}',
    '{"none": 1e308}',
    '{"none": 0.2}',
    '{"Z": 1.0}',
    "[1, 2]",
    '"text"',
    "{not json",
    "[" * 50_000,
    '{"none": "0.5", "A": 0.5}',
    "",
    "null",
    '{"none": 1.0, "none ": 0.0}',
    "{" * 40 + "}" * 40,
]
SECONDS = [0.01, 0.0, -1.0, -1e300, 1e300, float("nan"), float("inf"), "abc", "", 3600.0, 3601.0]


def _cell(rng: np.random.Generator, options: list, sane: float = 0.85):
    return options[0] if rng.random() < sane else options[int(rng.integers(len(options)))]


def table_case(rng: np.random.Generator, folder: Path, made, steps: collections.Counter) -> None:
    """A predictions table of the base log with drawn cells (decisions, probabilities,
    timings, ids, escapes, formulas, long cells), rows dropped or repeated, the columns
    sometimes missing, as CSV or Parquet, sometimes with bytes overwritten; read by
    ``--model predictions:FILE``, checked against the log, and scored."""
    import pandas as pd

    from mhri_replay.engine.methods import PredictionsMethod
    from mhri_replay.engine.results import result_rows
    from mhri_replay.logs.reader import SessionLog

    rows = []
    for u in made.utterances:
        rows.append(
            {
                "session": _cell(rng, [made.info.session_id, "other", "\x1b[2J"], 0.95),
                "utterance_id": _cell(rng, [u.id, "u999", "", u.id + "\n"], 0.95),
                "response_pred": _cell(rng, CELLS),
                "response_probs": _cell(rng, PROBS),
                "model_seconds": _cell(rng, SECONDS),
                "total_seconds": _cell(rng, SECONDS),
            }
        )
    if rng.random() < 0.2 and rows:
        rows = [rows[int(k)] for k in rng.integers(0, len(rows), int(rng.integers(0, 12)))]
    df = pd.DataFrame(rows)
    if rng.random() < 0.1 and len(df.columns):
        df = df.drop(columns=[df.columns[int(rng.integers(len(df.columns)))]])
    parquet = rng.random() < 0.4
    path = folder / ("case.parquet" if parquet else "case.csv")
    if parquet:
        df.astype(str).to_parquet(path, index=False)
    else:
        df.to_csv(path, index=False)
    if rng.random() < 0.15:
        path.write_bytes(damaged(path.read_bytes(), rng, "mutated"))
    method = PredictionsMethod(str(path))
    log = SessionLog(made.path)
    method.check(log)
    preds = list(method.predictions(log))
    result_rows(log, preds, method.name)
    method.report()
    steps["table scored"] += 1


PLUGIN_STATE: dict = {}


class _Plugin:
    """A python: method whose parts and outputs are drawn (PLUGIN_STATE)."""

    def __init__(self):
        st = PLUGIN_STATE
        if st.get("init_raises"):
            raise RuntimeError("the factory failed")
        self.st = st

    def __getattr__(self, part):
        st = self.__dict__.get("st", {})
        if part in st.get("raises", ()):
            raise ValueError(f"{part} broke")
        if part in st.get("odd", {}):
            return st["odd"][part]
        raise AttributeError(part)

    def predictions(self, log):
        from mhri_replay.engine.methods import decision

        rng = self.st["rng"]
        utts, _ = log.labels()
        out = []
        for i, u in enumerate(utts):
            if rng.random() < 0.05:
                continue  # left out
            to = _cell(rng, [(), ("A",), ("B",), ("A", "A"), ("robot",), ("Z",), "A", (1,)])
            p = decision(
                u.id if rng.random() > 0.03 else "u999", i, to if isinstance(to, tuple) else ()
            )
            if not isinstance(to, tuple):
                p.respond_to = to
            if rng.random() < 0.2:
                p.response_probs = _cell(
                    rng,
                    [
                        {"none": 0.5, "A": 0.5},
                        {"none": float("nan")},
                        {"none": 2.0},
                        {"Q": 1.0},
                        "x",
                        {"none": "1"},
                        {1: 1.0},
                    ],
                )
            if rng.random() < 0.1:
                p.model_seconds = _cell(rng, [0.1, -5.0, float("inf"), "slow", None])
            if rng.random() < 0.05:
                p.error = _cell(rng, ["", 5, None])
            out.append(p if rng.random() > 0.02 else "not a prediction")
        if rng.random() < 0.05 and out:
            out.append(out[0])
        if st_raise := self.st.get("predictions_raise"):
            raise st_raise
        return out


def plugin_case(rng: np.random.Generator, made, steps: collections.Counter) -> None:
    """A python: method (this module's ``_Plugin``) with drawn failures in its parts
    (check, name, report, notes, describe, majority, class_names raising or of the wrong
    type) and drawn outputs (ids, responses, probabilities, timings of any type and
    value), run as the commands run it."""
    import types

    from mhri_replay.engine.methods import UserMethod
    from mhri_replay.engine.results import result_rows
    from mhri_replay.logs.reader import SessionLog

    parts = (
        "check",
        "name",
        "report",
        "notes",
        "describe",
        "majority",
        "class_names",
        "files",
        "reference",
    )
    PLUGIN_STATE.clear()
    PLUGIN_STATE.update(
        rng=rng,
        init_raises=rng.random() < 0.03,
        raises={p for p in parts if rng.random() < 0.04},
        odd={
            p: _cell(
                rng,
                [
                    None,
                    5,
                    "text",
                    ["a", 1],
                    {"k": float("nan")},
                    lambda *a: 7,
                    lambda *a: ["x"],
                    lambda *a: {"k": object()},
                ],
                0.0,
            )
            for p in parts
            if rng.random() < 0.06
        },
        predictions_raise=KeyError("boom") if rng.random() < 0.03 else None,
    )
    mod = types.ModuleType("fuzz_plugin")
    mod.make = _Plugin
    sys.modules["fuzz_plugin"] = mod
    method = UserMethod("fuzz_plugin:make")
    log = SessionLog(made.path)
    method.check(log)
    preds = list(method.predictions(log))
    result_rows(log, preds, method.name)
    method.report()
    method.notes()
    method.describe()
    ids = ["robot", "A", "B"]
    method.class_names(ids)
    method.majority(ids)
    steps["plugin scored"] += 1


ENDPOINT: dict = {"reply": b""}
REPLY_HEADS = [
    b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n",
    b"HTTP/1.1 500 \x1b]0;t\x07\r\n",
    b"HTTP/1.1 302 Found\r\nLocation: http://evil/\r\n",
    b"HTTP/1.0 200\r\n",
    b"HTXP/9 what\r\n",
    b"HTTP/1.1 200 OK\r\n" + b"X: 1\r\n" * 120,
]


def endpoint_server() -> int:
    """A server on 127.0.0.1 answering each request with ENDPOINT['reply'] (and, with
    ENDPOINT['trickle'], a byte at a time); its port."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(64)

    def answer(conn) -> None:
        with conn:
            try:
                conn.settimeout(5)
                conn.recv(1 << 16)
                reply, trickle = ENDPOINT["reply"], ENDPOINT.get("trickle", 0.0)
                if trickle:
                    for k in range(0, len(reply), 16):
                        conn.sendall(reply[k : k + 16])
                        time.sleep(trickle)
                else:
                    conn.sendall(reply)
            except OSError:
                pass

    def loop() -> None:
        while True:
            conn, _ = srv.accept()
            threading.Thread(target=answer, args=(conn,), daemon=True).start()

    threading.Thread(target=loop, daemon=True).start()
    return srv.getsockname()[1]


def endpoint_case(rng: np.random.Generator, port: int, made, steps: collections.Counter) -> None:
    """The LLM method on the base log against an endpoint whose answers are drawn: chat
    completions of drawn content (a class, JSON, escapes, deep nesting, wrong types), bodies
    mutated or cut, bad status lines and headers, lengths that lie, a trickle past the
    deadline. Each answer must be a decision or one warning line ("no decision")."""
    import json as _json

    from mhri_replay.llm.method import LlmConfig, LlmMethod
    from mhri_replay.logs.reader import SessionLog

    content = _cell(
        rng,
        [
            '{"respond_to": "none"}',
            '{"respond_to": "A"}',
            "A",
            "B+A",
            '{"respond_to": 5}',
            "\x1b]0;t\x07",
            "[" * 5000,
            "x" * 5000,
            '{"respond_to": "none", "x": 1}',
            "",
        ],
        0.5,
    )
    doc: object = {"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}
    if rng.random() < 0.15:
        doc = _cell(
            rng,
            [
                {"choices": []},
                {"choices": [{"message": {"content": 7}}]},
                [],
                "x",
                {"choices": [{"message": None}]},
            ],
            0.0,
        )
    body = _json.dumps(doc).encode()
    if rng.random() < 0.15:
        body = damaged(body, rng, "mutated")
    if rng.random() < 0.1:
        body = body[: int(rng.integers(0, len(body) + 1))]
    if rng.random() < 0.05:
        body = b"[" * 200_000
    head = _cell(rng, REPLY_HEADS, 0.8)
    length = len(body) if rng.random() > 0.1 else int(rng.integers(0, 2 * len(body) + 2))
    ENDPOINT["reply"] = head + b"Content-Length: %d\r\nConnection: close\r\n\r\n" % length + body
    ENDPOINT["trickle"] = 0.3 if rng.random() < 0.02 else 0.0
    said: list[str] = []
    method = LlmMethod(
        LlmConfig(url=f"http://127.0.0.1:{port}/v1", model="m", cache=False, timeout_s=1.0),
        echo=lambda line, err=False: said.append(line),
    )
    log = SessionLog(made.path)
    method.check(log)
    preds = list(method.predictions(log))
    for line in said:
        if "\n" in line or "\x1b" in line or "\x07" in line:
            raise AssertionError(f"an endpoint's answer reached a warning raw: {line[:200]!r}")
    steps["endpoint answers"] += len(preds)


def shipped_weights() -> dict:
    """The shipped weights-only file: its bytes, metadata text and arrays."""
    from safetensors import safe_open

    from mhri_replay.model.checkpoint import default_weights_path
    from mhri_replay.model.weights import META_KEY

    path = default_weights_path()
    with safe_open(str(path), "numpy") as f:
        return {
            "data": path.read_bytes(),
            "meta": f.metadata()[META_KEY],
            "arrays": {k: f.get_tensor(k) for k in f.keys()},  # noqa: SIM118
        }


def packaged_whisper_files() -> Path:
    """The folder of the packaged Whisper model's JSON files."""
    from importlib.util import find_spec

    from mhri_replay.recorders.asr import PACKAGED_WHISPER

    spec = find_spec(PACKAGED_WHISPER["whisper-base"][1])
    return Path(next(iter(spec.submodule_search_locations))) / "data"


def seed_caches(tmp: Path, log: Path) -> dict:
    """A decoded-session cache entry of ``log`` under its own $MHRI_CACHE, and what it
    held, for the cache cases to damage."""
    from mhri_replay.inputs.dataset import load_session

    os.environ["MHRI_CACHE"] = str(tmp / "cache")
    n = len(load_session(log))
    (entry,) = (tmp / "cache" / "session").glob("*.npz")
    with np.load(entry) as z:
        arrays = {k: z[k] for k in z.files}
    return {
        "log": log,
        "entry": entry,
        "data": entry.read_bytes(),
        "arrays": arrays,
        "utterances": n,
        "llm_root": tmp / "cache" / "llm",
    }


@click.command()
@click.option("--cases", type=click.IntRange(1), default=1000, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--timeout",
    type=click.IntRange(1),
    default=20,
    show_default=True,
    help="Seconds a case may take before it counts as a hang.",
)
@click.option("--cuts", type=click.IntRange(0), default=360, show_default=True)
@click.option("--cut-seconds", type=float, default=60.0, show_default=True)
@click.option(
    "--kinds",
    default=",".join(KINDS),
    show_default=True,
    help="The kinds of case to draw (comma-separated), at their shares.",
)
@click.option(
    "--report-every",
    type=click.IntRange(1),
    default=1000,
    show_default=True,
    help="Print the counts so far every this many cases.",
)
def main(
    cases: int,
    seed: int,
    timeout: int,
    cuts: int,
    cut_seconds: float,
    kinds: str,
    report_every: int,
) -> None:
    from conftest import write_log
    from hostile import hostile_log
    from tiny_models import tiny_corpus, train_tiny

    from mhri_replay.core.errors import MhriError
    from mhri_replay.core.threads import compute_threads
    from mhri_replay.model.checkpoint import load_checkpoint

    rng = np.random.default_rng(seed)
    chosen = set(kinds.split(","))
    shares = np.array([p if k in chosen else 0.0 for k, p in zip(KINDS, KIND_P, strict=True)])
    if not shares.sum():
        raise click.BadParameter(f"none of {', '.join(KINDS)}", param_hint="--kinds")
    shares /= shares.sum()
    tmp = Path(tempfile.mkdtemp(prefix="bench-fuzz-"))
    model = load_checkpoint(train_tiny(tiny_corpus(tmp / "corpus"), tmp / "m.pt", seed=0))
    made = write_log(tmp / "base.mcap", seconds=3, size=(32, 24))
    base_log = made.path
    base = base_log.read_bytes()
    cache = seed_caches(tmp, base_log)
    shipped = load_checkpoint(None)
    weights = shipped_weights()
    whisper_source = packaged_whisper_files()
    counts: collections.Counter = collections.Counter()
    steps: collections.Counter = collections.Counter()
    errors: collections.Counter = collections.Counter()
    escapes: list[str] = []
    hangs: list[str] = []
    slowest = (0.0, "")
    # The Whisper libraries imported once, before the cases are timed (a first import
    # of transformers takes longer than a case may on a loaded machine).
    if "whisper" in chosen:  # transformers alone is 165 MB of the process's peak
        with contextlib.suppress(ImportError):
            import faster_whisper  # noqa: F401
            from transformers import (
                WhisperForConditionalGeneration,  # noqa: F401
                WhisperProcessor,  # noqa: F401
            )
    endpoint_port = endpoint_server()
    signal.signal(signal.SIGALRM, _alarm)
    started = time.perf_counter()
    path = tmp / "case.mcap"
    with compute_threads(1):
        for i in range(cases):
            kind = KINDS[int(rng.choice(len(KINDS), p=shares))]
            counts[kind] += 1
            label = f"case {i} ({kind})"
            label_of: dict = {}
            t = time.perf_counter()
            signal.alarm(timeout)
            try:
                if kind == "cache":
                    cache_case(rng, cache, steps)
                elif kind == "list":
                    list_case(rng, tmp, base_log, steps)
                elif kind == "faces":
                    faces_case(rng, made, path, model, shipped, steps)
                elif kind == "weights":
                    weights_case(rng, weights, tmp / "case.safetensors", base_log, steps)
                elif kind == "whisper":
                    whisper_case(rng, whisper_source, tmp / "whisper", steps, label_of)
                elif kind == "frames":
                    frames_case(rng, tmp, steps)
                elif kind == "table":
                    table_case(rng, tmp, made, steps)
                elif kind == "plugin":
                    plugin_case(rng, made, steps)
                elif kind == "endpoint":
                    endpoint_case(rng, endpoint_port, made, steps)
                else:
                    if kind == "hostile":
                        drawn = hostile_log(path, rng)
                        label += f" {drawn}"
                    else:
                        path.write_bytes(damaged(base, rng, kind))
                    run_case(path, model, steps)
                counts["accepted"] += 1
            except MhriError as e:
                errors[type(e).__name__] += 1
            except Hang:
                hangs.append(f"{label} {label_of}" if label_of else label)
                print(f"  hang: {hangs[-1][:200]}", flush=True)
            except Exception:  # what the benchmark counts
                escapes.append(f"{label} {label_of or ''}\n{traceback.format_exc(limit=-3)}")
                print(f"  traceback: {escapes[-1][:600]}", flush=True)
                if path.exists():
                    (tmp / f"escape-{i}.mcap").write_bytes(path.read_bytes())
            finally:
                signal.alarm(0)
            took = time.perf_counter() - t
            if took > slowest[0]:
                slowest = (took, label)
            if (i + 1) % report_every == 0 and i + 1 < cases:
                print(
                    f"  after {i + 1} cases, {time.perf_counter() - started:.0f} s: "
                    f"{len(escapes)} tracebacks, {len(hangs)} hangs, {peak_mb():.0f} MB peak",
                    flush=True,
                )
    wall = time.perf_counter() - started

    print(
        f"cases: {cases} ({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))}) "
        f"in {wall:.0f} s ({cases / wall:.1f} cases/s), one process, seed {seed}"
    )
    print(
        f"  ran to the end: info {steps['info']}, replay {steps['replay']}, "
        f"eval {steps['eval']}; session cache {steps['session cache']} (rebuilt), answer "
        f"cache {steps['answer cache']}, {steps['cache warnings']} one-line warnings; "
        f"list files {steps['list']}; faces with the shipped model "
        f"{steps['faces (shipped model)']} (finite); weights files loaded "
        f"{steps['weights loaded']}, run {steps['weights run']}; Whisper folders loaded "
        f"{steps['whisper loaded']}; frame sets encoded {steps['frames encoded']}; "
        f"predictions tables scored {steps['table scored']}; python: methods scored "
        f"{steps['plugin scored']}; endpoint answers {steps['endpoint answers']}"
    )
    print(f"  one-line errors: {', '.join(f'{k} {v}' for k, v in errors.most_common())}")
    print(f"  tracebacks: {len(escapes)}")
    for e in escapes[:5]:
        print("    " + e.replace("\n", "\n    "))
    print(f"  hangs (over {timeout} s): {len(hangs)}" + "".join(f"\n    {h}" for h in hangs[:5]))
    print(f"  slowest case: {slowest[0]:.2f} s ({slowest[1][:120]})")
    print(f"  peak memory (max RSS of the process): {peak_mb():.0f} MB")
    if cuts:
        lost = cut_losses(tmp, cut_seconds, cuts)
        print(
            f"cut-off log ({cut_seconds:.0f} s, {len(lost)} cuts inside its chunks): log time "
            f"lost: median {np.median(lost):.2f} s, worst {max(lost):.2f} s, "
            f"{sum(x > 1.0 for x in lost)} cuts over 1 s"
        )
    print(f"cases that escaped are kept in {tmp}")


if __name__ == "__main__":
    main()
