"""Per-decision latency of the model in streaming mode, against the full-sequence pass.

    python bench/bench_model.py [--model mhri_replay/models/default.pt] [--logs corpus/]
                                [--threads 1] [--sessions 10]

Prints, over the utterances of the given logs, the median and p99 time a decision
(model only: the trained network's KV-cached step, the SmallCNN included) and with
feature extraction (JPEG decoding, downsampling, text hashing), and as a baseline the
time a decision when the whole session is recomputed at every utterance (no cache).
Targets: at most 1 ms a decision, model only (the paper's GPU figure is about 10 ms).
The cross-validation wall time is printed by ``mhri-replay train --folds 6``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from mhri_replay.checkpoint import load_checkpoint
from mhri_replay.inputs import CAMERAS
from mhri_replay.log_reader import SessionLog, find_logs
from mhri_replay.predict import StreamingPredictor, torch_threads


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=None)
    ap.add_argument("--logs", default="corpus")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--sessions", type=int, default=10)
    args = ap.parse_args()
    with torch_threads(args.threads):
        run(args)


def run(args: argparse.Namespace) -> None:
    lm = load_checkpoint(args.model)
    model_s, total_s, recompute_s = [], [], []
    for path in find_logs([args.logs])[: args.sessions]:
        log = SessionLog(path)
        windows = list(log.windows(CAMERAS))
        sp = StreamingPredictor(lm, log.info)
        for w in windows:  # warm-up pass
            sp.step(w)
        sp = StreamingPredictor(lm, log.info)
        for w in windows:
            p = sp.step(w)
            model_s.append(p.model_seconds)
            total_s.append(p.total_seconds)
        # Baseline: no cache, the whole prefix recomputed for each decision.
        steps = [StreamingPredictor(lm, log.info).inputs(w) for w in windows]
        x = {k: torch.stack([s[k] for s in steps])[None] for k in steps[0]}  # (1, T, ...)
        sm, cm = sp.slot_mask[None], sp.class_mask[None]
        with torch.inference_mode():
            for n in range(1, len(windows) + 1):
                t0 = time.perf_counter()
                lm.model(x["video"][:, :n], x["text"][:, :n].float(), x["timing"][:, :n],
                         x["is_robot"][:, :n], sm, cm, x["heads"][:, :n])
                recompute_s.append(time.perf_counter() - t0)

    def ms(x: list[float], q: float) -> float:
        return 1e3 * float(np.percentile(x, q))

    print(f"model {lm.path.name}, {len(model_s)} decisions, {args.threads} thread(s)")
    print(f"streaming, model only     median {ms(model_s, 50):7.3f} ms   p99 {ms(model_s, 99):7.3f} ms")
    print(f"streaming, with features  median {ms(total_s, 50):7.3f} ms   p99 {ms(total_s, 99):7.3f} ms")
    print(f"no cache (recompute all)  median {ms(recompute_s, 50):7.3f} ms   "
          f"p99 {ms(recompute_s, 99):7.3f} ms")
    print(f"streaming speed-up over recompute: {np.median(recompute_s) / np.median(model_s):.1f}x;"
          f" target <= 1 ms: {'met' if ms(model_s, 50) <= 1.0 else 'NOT met'}")


if __name__ == "__main__":
    main()
