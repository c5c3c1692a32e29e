"""Per-decision latency of the model in streaming mode: the folded step against the previous one.

    python bench/bench_model.py [--model mhri_replay/models/default.pt] [--logs corpus/]
                                [--threads 1] [--sessions 10]

Over the utterances of the given logs, in the same run and on the same inputs, each
step over a whole session as streaming runs it (decision after decision), the steps
alternating session by session:

- ``StreamingStep`` (what ``StreamingPredictor`` runs, in numpy): model only, and with
  feature extraction (JPEG decoding, downsampling, head crops, text hashing), and where
  the time goes: its SmallCNN and head-crop parts, and the two parts of the features,
  each timed again on the same inputs;
- the baseline: the checkpoint's network (``WhomToRespond.forward``, torch) over the
  session so far, recomputed at every utterance (no cache), whose last row is the
  same decision.

Median and p99 a decision, in wall-clock time and in the thread's CPU time (which a
shared machine inflates less: it leaves out the time other processes hold the core),
the speed-up, and the largest difference between the two's response probabilities
(they compute the same function). Targets: at most 1 ms a decision,
model only, and 1.5 ms with feature extraction, on one thread (the paper's GPU
figure is about 10 ms). The cross-validation wall time is printed by
``mhri-replay train --folds 6``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from mhri_replay.core.threads import compute_threads
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.session import CAMERAS
from mhri_replay.logs.reader import SessionLog, find_logs
from mhri_replay.model.checkpoint import default_model_path, load_checkpoint
from mhri_replay.model.predict import StreamingPredictor
from mhri_replay.model.streaming import sigmoid, softmax


class Clock:
    """Wall-clock and thread CPU time of the blocks it times, in seconds."""

    def __init__(self) -> None:
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def time(self, fn, *args):
        w0, c0 = time.perf_counter(), time.thread_time()
        out = fn(*args)
        self.cpu.append(time.thread_time() - c0)
        self.wall.append(time.perf_counter() - w0)
        return out


def as_tensors(x: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.asarray(v)) for k, v in x.items()}


BARE = (C.VIDEO, C.TEXT, C.TIMING, C.IS_ROBOT, C.HEADS, C.FACES)  # what both steps are given


def folded_step(sp: StreamingPredictor, x: dict[str, np.ndarray]):
    """The step streaming runs now (StreamingStep, numpy), with the same post-processing."""
    # an input the model does not read (``predict.model_reads``) is not computed; no cues
    # nor speaker: the baseline is given none either
    out = sp.stepper({k: v for k, v in x.items() if k in BARE})
    p_rsp = softmax(out["response_logits"])
    softmax(out["speaker_logits"])
    sigmoid(out["listener_logits"])
    return p_rsp


def time_parts(
    parts: dict[str, Clock], sp: StreamingPredictor, w, x: dict[str, np.ndarray]
) -> None:
    """The parts of one decision, again on its inputs (SessionInputs keeps only the time
    origin and the latest end, which a second call on the same window leaves as they are)."""
    step, (cnn, faces, frames, text) = sp.stepper, parts.values()
    if step.video and step.cnn:
        cnn.time(step.video_tokens, x["video"])
    if step.has_people and step.humans:
        faces.time(
            step.face_feature_tokens if step.reads_faces else step.head_crop_tokens,
            x[C.FACES if step.reads_faces else C.HEADS],
        )
    made = frames.time(sp.make_inputs, w)
    text.time(sp.loaded.text.encode, [made.text])


def run(args: argparse.Namespace) -> None:
    loaded = load_checkpoint(args.model or default_model_path())  # the network: the baseline
    new_model, new_total, recompute = Clock(), Clock(), Clock()
    # where the time goes: the parts timed again on the same inputs, after both steps
    parts = {
        "  of which the SmallCNN's tokens": Clock(),
        "  of which the people's tokens": Clock(),
        "  features: frames, crops or faces, cues": Clock(),
        "  features: text encoder": Clock(),
    }
    max_diff = 0.0
    for path in find_logs([args.logs])[: args.sessions]:
        log = SessionLog(path)
        windows = list(log.windows(CAMERAS))
        for warm in (True, False):  # a warm-up pass, then the timed one
            kept = {c: len(c.wall) for c in (new_model, new_total, *parts.values())}
            sp = StreamingPredictor(loaded, log.info)
            inputs = []
            # Each step runs over the session as streaming runs it, decision after decision,
            # and the two alternate session by session, so both meet the same load.
            p_new = []
            for w in windows:
                # The folded step, with extraction (total) and without (model).
                w0, c0 = time.perf_counter(), time.thread_time()
                x = sp.inputs(w)
                p_new.append(new_model.time(folded_step, sp, x))
                new_total.cpu.append(time.thread_time() - c0)
                new_total.wall.append(time.perf_counter() - w0)
                inputs.append(x)
            for w, x in zip(windows, inputs, strict=True):
                time_parts(parts, sp, w, x)
            if warm:
                for c, n in kept.items():
                    del c.wall[n:], c.cpu[n:]
        # Baseline without a cache: the whole prefix recomputed for each decision.
        batch = {
            k: torch.stack([as_tensors(x)[k] for x in inputs])[None] for k in inputs[0]
        }  # (1, T, ...)
        sm, cm = torch.from_numpy(sp.slot_mask)[None], torch.from_numpy(sp.class_mask)[None]
        with torch.inference_mode():
            for n in range(1, len(windows) + 1):
                # no cues nor speaker: the folded step is given none here either
                prefix = {k: v[:, :n] for k, v in batch.items() if k in BARE}
                out = recompute.time(loaded.model, prefix, sm, cm)
                p_old = out["response_logits"][0, n - 1].softmax(-1).numpy()
                max_diff = max(max_diff, float(np.abs(p_new[n - 1] - p_old)[sp.valid].max()))

    def ms(x: list[float], q: float) -> float:
        return 1e3 * float(np.percentile(x, q))

    def row(name: str, c: Clock) -> None:
        print(
            f"{name:34s} wall median {ms(c.wall, 50):7.3f} p99 {ms(c.wall, 99):7.3f} ms"
            f"   CPU median {ms(c.cpu, 50):7.3f} p99 {ms(c.cpu, 99):7.3f} ms"
        )

    print(f"model {loaded.path.name}, {len(new_model.wall)} decisions, {args.threads} thread(s)")
    row("folded step, model only", new_model)
    row("folded step, with features", new_total)
    for name, c in parts.items():
        if c.wall:
            row(name, c)
    row("no cache (recompute all)", recompute)
    for what, a, b in (
        ("wall", recompute.wall, new_model.wall),
        ("CPU", recompute.cpu, new_model.cpu),
    ):
        print(
            f"speed-up of the folded step over recomputing all ({what}, medians): "
            f"{np.median(a) / np.median(b):.2f}x"
        )
    print(f"largest difference of the response probabilities, folded vs recomputed: {max_diff:.2e}")
    for what, c, target in (("model only", new_model, 1.0), ("with features", new_total, 1.5)):
        met = {k: ms(v, 50) <= target for k, v in (("wall", c.wall), ("CPU", c.cpu))}
        print(
            f"target {what} <= {target} ms median: wall {'met' if met['wall'] else 'NOT met'}, "
            f"CPU {'met' if met['CPU'] else 'NOT met'}"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=None)
    ap.add_argument("--logs", default="corpus")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--sessions", type=int, default=10)
    args = ap.parse_args()
    with compute_threads(args.threads):
        run(args)


if __name__ == "__main__":
    main()
