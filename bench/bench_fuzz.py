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
  of any scheme, comments, invalid UTF-8, binary), resolved as a corpus.
Each log case runs ``info`` (inspect_log), replay (replay_session, t-SNE placement
included) and eval (evaluate_logs) with a tiny model, as the commands do. A cache case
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
        return bytes(data[:int(rng.integers(1, len(data)))])
    for _ in range(int(rng.integers(1, 17))):
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
    return bytes(data)


def damaged_entry(data: bytes, arrays: dict[str, np.ndarray], rng: np.random.Generator,
                  ) -> bytes | str:
    """A damaged copy of a decoded-session cache entry (its bytes ``data``, its arrays);
    "fifo" or "devzero" for an entry that is not a regular file."""
    kind = str(rng.choice(["bytes", "cut", "shape", "dtype", "missing", "extra", "meta_types",
                           "meta_deep", "values", "fifo", "devzero"]))
    if kind in ("bytes", "cut"):
        return damaged(data, rng, "cut" if kind == "cut" else "mutated")
    if kind in ("fifo", "devzero"):
        return kind
    out = dict(arrays)
    name = str(rng.choice(sorted(k for k in arrays if k != "meta")))
    meta = json.loads(str(arrays["meta"]))
    if kind == "shape":
        out[name] = np.zeros((int(rng.integers(0, 40)),) + arrays[name].shape[1:],
                             arrays[name].dtype)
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
            raise AssertionError(f"rebuilt with {len(got)} utterances, not "
                                 f"{cache['utterances']}")
        steps["session cache"] += 1
    else:
        answers = AnswerCache(cache["llm_root"])
        key = "ab" + "0" * 62
        answers.put(key, CachedAnswer('{"respond_to": "A"}', 0.5), {"model": "m"})
        blob = answers.path(key).read_bytes()
        kind = int(rng.integers(4))
        put_entry(answers.path(key), ["fifo", "devzero", damaged(blob, rng, "mutated"),
                                      ("[" * int(rng.integers(1, 100_000))).encode()][kind])
        with contextlib.redirect_stderr(err):
            answers.get(key)
        steps["answer cache"] += 1
    warned = err.getvalue().splitlines()
    if len(warned) > 1 or any(not x.startswith("warning: ") for x in warned):
        raise AssertionError(f"not one warning line: {warned[:3]}")
    steps["cache warnings"] += len(warned)


LIST_LINES = ["{log}", "relative.mcap", "../../etc/passwd", "a\0b.mcap", "x" * 5000 + ".mcap",
              "file:///dev/zero", "gs://bucket/x.mcap", "s3://bucket/day/x.mcap",
              "http://example.com/x.mcap", "# a comment", "   ", "\x1b[31mred.mcap",
              "C:\\logs\\x.mcap", "~/x.mcap", "/dev/zero", "{log} # trailing comment",
              "zz://" + "y" * 300]


def list_case(rng: np.random.Generator, folder: Path, log: Path,
              steps: collections.Counter) -> None:
    from mhri_replay.logs.corpus import resolve_corpus

    # Most lines good (a log, a comment, a blank), some of anything: half the files name
    # only logs, and the rest must be refused by a line number.
    lines = [(LIST_LINES[int(rng.integers(len(LIST_LINES)))] if rng.random() < 0.08
              else str(rng.choice(["{log}", "# a comment", "", "{log} # trailing comment"]))
              ).format(log=log) for _ in range(int(rng.integers(0, 12)))]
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


KINDS = ("hostile", "mutated", "cut", "cache", "list")
KIND_P = (0.45, 0.15, 0.1, 0.2, 0.1)


def seed_caches(tmp: Path, log: Path) -> dict:
    """A decoded-session cache entry of ``log`` under its own $MHRI_CACHE, and what it
    held, for the cache cases to damage."""
    from mhri_replay.inputs.dataset import load_session

    os.environ["MHRI_CACHE"] = str(tmp / "cache")
    n = len(load_session(log))
    (entry,) = (tmp / "cache" / "session").glob("*.npz")
    with np.load(entry) as z:
        arrays = {k: z[k] for k in z.files}
    return {"log": log, "entry": entry, "data": entry.read_bytes(), "arrays": arrays,
            "utterances": n, "llm_root": tmp / "cache" / "llm"}


@click.command()
@click.option("--cases", type=click.IntRange(1), default=1000, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--timeout", type=click.IntRange(1), default=20, show_default=True,
              help="Seconds a case may take before it counts as a hang.")
@click.option("--cuts", type=click.IntRange(0), default=360, show_default=True)
@click.option("--cut-seconds", type=float, default=60.0, show_default=True)
@click.option("--report-every", type=click.IntRange(1), default=1000, show_default=True,
              help="Print the counts so far every this many cases.")
def main(cases: int, seed: int, timeout: int, cuts: int, cut_seconds: float,
         report_every: int) -> None:
    from conftest import write_log
    from hostile import hostile_log
    from tiny_models import tiny_corpus, train_tiny

    from mhri_replay.core.errors import MhriError
    from mhri_replay.core.threads import compute_threads
    from mhri_replay.model.checkpoint import load_checkpoint

    rng = np.random.default_rng(seed)
    tmp = Path(tempfile.mkdtemp(prefix="bench-fuzz-"))
    model = load_checkpoint(train_tiny(tiny_corpus(tmp / "corpus"), tmp / "m.pt", seed=0))
    base_log = write_log(tmp / "base.mcap", seconds=3, size=(32, 24)).path
    base = base_log.read_bytes()
    cache = seed_caches(tmp, base_log)
    counts: collections.Counter = collections.Counter()
    steps: collections.Counter = collections.Counter()
    errors: collections.Counter = collections.Counter()
    escapes: list[str] = []
    hangs: list[str] = []
    slowest = (0.0, "")
    signal.signal(signal.SIGALRM, _alarm)
    started = time.perf_counter()
    path = tmp / "case.mcap"
    with compute_threads(1):
        for i in range(cases):
            kind = KINDS[int(rng.choice(len(KINDS), p=KIND_P))]
            counts[kind] += 1
            label = f"case {i} ({kind})"
            t = time.perf_counter()
            signal.alarm(timeout)
            try:
                if kind == "cache":
                    cache_case(rng, cache, steps)
                elif kind == "list":
                    list_case(rng, tmp, base_log, steps)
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
                hangs.append(label)
            except Exception:  # noqa: BLE001 - what the benchmark counts
                escapes.append(f"{label}\n{traceback.format_exc(limit=-3)}")
                (tmp / f"escape-{i}.mcap").write_bytes(path.read_bytes())
            finally:
                signal.alarm(0)
            took = time.perf_counter() - t
            if took > slowest[0]:
                slowest = (took, label)
            if (i + 1) % report_every == 0 and i + 1 < cases:
                print(f"  after {i + 1} cases, {time.perf_counter() - started:.0f} s: "
                      f"{len(escapes)} tracebacks, {len(hangs)} hangs, {peak_mb():.0f} MB peak",
                      flush=True)
    wall = time.perf_counter() - started

    print(f"cases: {cases} ({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))}) "
          f"in {wall:.0f} s ({cases / wall:.1f} cases/s), one process, seed {seed}")
    print(f"  ran to the end: info {steps['info']}, replay {steps['replay']}, "
          f"eval {steps['eval']}; session cache {steps['session cache']} (rebuilt), answer "
          f"cache {steps['answer cache']}, {steps['cache warnings']} one-line warnings; "
          f"list files {steps['list']}")
    print(f"  one-line errors: {', '.join(f'{k} {v}' for k, v in errors.most_common())}")
    print(f"  tracebacks: {len(escapes)}")
    for e in escapes[:5]:
        print("    " + e.replace("\n", "\n    "))
    print(f"  hangs (over {timeout} s): {len(hangs)}" + "".join(f"\n    {h}" for h in hangs[:5]))
    print(f"  slowest case: {slowest[0]:.2f} s ({slowest[1][:120]})")
    print(f"  peak memory (max RSS of the process): {peak_mb():.0f} MB")
    if cuts:
        lost = cut_losses(tmp, cut_seconds, cuts)
        print(f"cut-off log ({cut_seconds:.0f} s, {len(lost)} cuts inside its chunks): log time "
              f"lost: median {np.median(lost):.2f} s, worst {max(lost):.2f} s, "
              f"{sum(x > 1.0 for x in lost)} cuts over 1 s")
    print(f"cases that escaped are kept in {tmp}")


if __name__ == "__main__":
    main()
