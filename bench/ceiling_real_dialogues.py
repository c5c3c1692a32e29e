"""How far the inputs carry on the 29 mpgt conversations: a logistic regression ceiling.

    python bench/ceiling_real_dialogues.py [--out DIR]

Analysis, not a product. The conversations are imported as `bench_real_dialogues.py`
imports them; each human turn is "answered" or not (with the speaker from the
transcript, an exact response is the speaker or nobody, so this is the exact response
accuracy). On the same 6 folds by conversation as `mhri-replay train --folds 6`
(``crossval.folds_of``, seed 0), a logistic regression (scikit-learn, which openTSNE
brings) is fitted on:
- the model's five text cues (``inputs.text_cues``: a '?', ending with one, naming the
  robot, second person, naming a human);
- those and what the session says before the turn: the previous turn was the robot's,
  the robot's last turn ended with '?', turns since the robot spoke;
- those and the hashed word 1-2-grams of the model's text (``text_cues(...).text``).
The regularisation C is chosen inside each training fold (nested, 5 inner folds by
conversation), so the figures are held-out accuracies, beside the text rule.
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import numpy as np
from mpgt import import_all
from scipy.sparse import csr_matrix, hstack
from sklearn.feature_extraction.text import HashingVectorizer
from sklearn.linear_model import LogisticRegressionCV
from sklearn.model_selection import GroupKFold

from mhri_replay.engine.crossval import folds_of
from mhri_replay.inputs.session import human_names, robot_names, text_cues
from mhri_replay.logs.reader import SessionLog, find_logs


def turns(logs: Path) -> tuple[list[dict], list[int]]:
    """One row a scored human turn, and its conversation's index."""
    rows, group = [], []
    for g, path in enumerate(find_logs([str(logs)])):
        log = SessionLog(path)
        robot_id = next(p.id for p in log.info.participants if p.role == "robot")
        robot, humans = robot_names(log.info), human_names(log.info)
        utts, anns = log.labels()
        since, last_robot_q = 99, False
        for i, u in enumerate(utts):
            if u.speaker == robot_id:
                since, last_robot_q = 0, u.text.rstrip().endswith("?")
                continue
            since += 1
            if u.id in anns:
                c = text_cues(u.text, robot, humans)
                rows.append(
                    {
                        "cues": c.cues,
                        "text": c.text,
                        "y": anns[u.id].respond,
                        "context": [
                            i > 0 and utts[i - 1].speaker == robot_id,
                            last_robot_q,
                            min(since, 5) / 5,
                        ],
                        "rule": bool(c.cues[1] or c.cues[2]),
                    }
                )
                group.append(g)
    return rows, group


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None, help="keep the imported logs here")
    args = ap.parse_args()
    warnings.filterwarnings("ignore", category=FutureWarning)  # scikit-learn's API notices
    root = Path(args.out or tempfile.mkdtemp(prefix="mpgt-"))
    root.mkdir(parents=True, exist_ok=True)
    rows, group = turns(import_all(root))
    y, g = np.array([r["y"] for r in rows]), np.array(group)
    cues = csr_matrix(np.array([r["cues"] for r in rows], float))
    context = csr_matrix(np.array([r["context"] for r in rows], float))
    ngrams = HashingVectorizer(
        n_features=4096, ngram_range=(1, 2), alternate_sign=False, token_pattern=r"[^ ]+"
    ).transform([r["text"] for r in rows])
    inputs = {
        "five text cues": cues,
        "cues + context": hstack([cues, context]).tocsr(),
        "cues + context + word 1-2-grams": hstack([cues, context, ngrams]).tocsr(),
    }
    folds = folds_of(int(g.max()) + 1, 6, 0)
    print(f"{len(y)} human turns, {y.mean():.1%} answered; 6 folds by conversation")
    print(f"{'text rule':56s}{np.mean([r['rule'] for r in rows] == y):8.1%}")
    for name, x in inputs.items():
        pred = np.zeros(len(y), bool)
        for test_groups in folds:
            test = np.isin(g, test_groups)
            inner = list(GroupKFold(5).split(x[~test], y[~test], g[~test]))
            lr = LogisticRegressionCV(
                Cs=[0.03, 0.1, 0.3, 1, 3, 10], cv=inner, max_iter=5000, scoring="accuracy"
            )
            pred[test] = lr.fit(x[~test], y[~test]).predict(x[test])
        print(f"{'logistic regression, ' + name:56s}{np.mean(pred == y):8.1%}")


if __name__ == "__main__":
    main()
