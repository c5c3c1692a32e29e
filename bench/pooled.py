"""Fixed per-utterance vectors pooled from a network's own inputs, and two simple learners
on them: the reference a network is read against ("does it use what its inputs carry?").

The vectors are pooled from exactly the arrays the network is fed: a cached session
(``inputs.dataset.load_session``) through ``inputs.dataset.model_inputs`` (the inputs by
their names in ``inputs.contract``) and the text encoder the model uses. Everything is
causal, as the network's causal transformer sees it (the utterance and the turns before
it). Per human turn (``GROUPS``):

- ``faces``: the faces-pass features of the speaker's slot, the mean and the max over
  the other humans' slots (the network's slot tokens are permutation-equivariant, with
  the speaker marked, so a speaker-relative pooling is what it can represent), whether
  there are others, and whether the video is a placeholder;
- ``cues``: the text cues, whether the turn names the speaker or another human;
- ``text``: the text features;
- ``context``: timing, the turn context (``config.TURN_CONTEXT``), the speaker's slot and
  the group size one-hot, the position in the session, and for the two turns before:
  there is one, the robot's, the same speaker, its cues and timing;
- ``context_text``: the previous turn's text features and the robot's last turn's.

The target is speaker-relative (``REL``): nobody, the speaker, the whole group, the other
human of two; the few 3-4-human sets that are none of these are left out of fitting
(and count as errors when scored). A turn whose transcript names no speaker is pooled
around the human whose mouth moves most (the faces pass's ``mouth``), the one the
network's speaker head would most likely pick; the decision is mapped back to slots
around the same human.

The learners: scikit-learn's logistic regression (standardised inputs) and
HistGradientBoostingClassifier (the 512-wide text groups through a TruncatedSVD fit on
the training rows), their settings chosen on session-grouped splits of the training rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mhri_replay.core.vocabulary import class_name, mask_to_slots
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.face_features import FACE_FEATURES, N_FACE_FEATURES
from mhri_replay.model.config import CUE_ENDS_WITH_QUESTION, TURNS_SINCE_CLIP

REL = ("none", "speaker", "all", "other")  # speaker-relative response classes
GROUPS = ("faces", "cues", "text", "context", "context_text")
TEXT_GROUPS = ("text", "context_text")  # wide: the trees read them through an SVD
MOUTH = [FACE_FEATURES.index("mouth") + k * N_FACE_FEATURES for k in range(2)]


@dataclass
class Rows:
    """The pooled rows of some sessions: one a scored human turn."""

    groups: dict[str, np.ndarray]  # group -> (N, width)
    y: np.ndarray  # (N,) REL index, -1 a set that is none of them
    mask: np.ndarray  # (N,) the annotated set as a slot bitmask
    speaker: np.ndarray  # (N,) the slot the rows are pooled around
    n_humans: np.ndarray  # (N,)
    session: np.ndarray  # (N,) object: session id
    utterance: np.ndarray  # (N,) object: utterance id
    ids: list[list[str]]  # per row, the session's slot -> participant id

    def __len__(self) -> int:
        return len(self.y)

    def matrix(self, groups: tuple[str, ...] = GROUPS) -> np.ndarray:
        return np.concatenate([self.groups[g] for g in groups], 1).astype(np.float32)

    def take(self, keep: np.ndarray) -> Rows:
        idx = np.flatnonzero(keep) if keep.dtype == bool else keep
        return Rows(
            {g: v[idx] for g, v in self.groups.items()},
            self.y[idx],
            self.mask[idx],
            self.speaker[idx],
            self.n_humans[idx],
            self.session[idx],
            self.utterance[idx],
            [self.ids[i] for i in idx],
        )

    def names(self, masks: np.ndarray) -> list[str]:
        """Slot bitmasks -> response class names, as eval's rows spell them."""
        return [
            class_name(mask_to_slots(int(m)), ids) for m, ids in zip(masks, self.ids, strict=True)
        ]


def rel_class(mask: int, sp: int, n_h: int) -> int:
    """A slot bitmask (bit s = slot s, slot 0 the robot) as a REL index; -1: none of them."""
    everyone = (1 << (n_h + 1)) - 2
    if mask == 0:
        return 0
    if mask == 1 << sp:
        return 1
    if mask == everyone:
        return 2
    if n_h == 2 and bin(mask).count("1") == 1:
        return 3
    return -1


def abs_mask(rel: int, sp: int, n_h: int) -> int:
    everyone = (1 << (n_h + 1)) - 2
    return (0, 1 << sp, everyone, everyone & ~(1 << sp))[rel]


def allowed(n_h: np.ndarray) -> np.ndarray:
    """(N, 4) which REL classes each row's group can have."""
    return np.stack([np.ones_like(n_h, bool), np.ones_like(n_h, bool), n_h >= 2, n_h == 2], 1)


def turn_context(is_robot: np.ndarray, cues: np.ndarray) -> np.ndarray:
    """(T, 3) ``config.TURN_CONTEXT``, as ``network.turn_context`` gives it."""
    out = np.zeros((len(is_robot), 3), np.float32)
    last = -1
    for t in range(len(is_robot)):
        if last < 0:
            out[t] = 0.0, 1.0, 0.0
        else:
            out[t] = (
                float(last == t - 1),
                min(t - last, TURNS_SINCE_CLIP) / TURNS_SINCE_CLIP,
                float(cues[last, CUE_ENDS_WITH_QUESTION]),
            )
        if is_robot[t]:
            last = t
    return out


def session_rows(data, x: dict[str, np.ndarray]) -> list[tuple]:
    """One session's pooled rows: ``data`` its ``SessionData`` (labels and ids only),
    ``x`` its model inputs by name (``inputs.dataset.model_inputs``)."""
    faces, text, cues = x[C.FACES], x[C.TEXT], x[C.CUES]
    timing, is_robot, known = x[C.TIMING], x[C.IS_ROBOT], x[C.KNOWN_SPEAKER]
    named, absent = x[C.NAMED], float(np.asarray(x[C.VIDEO_ABSENT]))
    n_h = data.n_humans
    tc = turn_context(is_robot, cues)
    zeros_text = np.zeros(text.shape[1], np.float32)
    rows, robot_last = [], -1
    for t in range(len(data)):
        if is_robot[t]:
            robot_last = t
        if data.response[t] < 0:
            continue
        sp = int(known[t])
        if sp < 1:  # no speaker in the transcript: the human whose mouth moves most
            sp = 1 + int(np.argmax(faces[t, :n_h][:, MOUTH].sum(1)))
        h = sp - 1
        others = [k for k in range(n_h) if k != h]
        f_o = faces[t, others] if others else np.zeros((1, faces.shape[-1]), np.float32)
        prev = []
        for j in (t - 1, t - 2):
            if j < 0:
                prev.append(np.zeros(3 + cues.shape[1] + timing.shape[1], np.float32))
            else:
                prev.append(
                    np.concatenate(
                        [[1.0, float(is_robot[j]), float(known[j] == sp)], cues[j], timing[j]]
                    )
                )
        g = {
            "faces": np.concatenate(
                [faces[t, h], f_o.mean(0), f_o.max(0), [float(bool(others)), absent]]
            ),
            "cues": np.concatenate(
                [cues[t], [named[t, h], named[t, others].max() if others else 0.0]]
            ),
            "text": text[t],
            "context": np.concatenate(
                [
                    timing[t],
                    tc[t],
                    np.eye(5)[sp],
                    np.eye(5)[n_h],
                    [t / 30.0, min(t, 40) / 40.0],
                    *prev,
                ]
            ),
            "context_text": np.concatenate(
                [
                    text[t - 1] if t else zeros_text,
                    text[robot_last] if robot_last >= 0 and robot_last < t else zeros_text,
                ]
            ),
        }
        m = int(data.response[t])
        rows.append(
            (g, rel_class(m, sp, n_h), m, sp, n_h, data.session_id, data.utterance_ids[t], data.ids)
        )
    return rows


def pool(sessions: list, text) -> Rows:
    """The pooled rows of cached sessions (``SessionData``), with the ``text`` encoder
    the model uses (``inputs.encoders.text_encoder(spec)``)."""
    from mhri_replay.inputs.dataset import model_inputs

    rows = [r for s in sessions for r in session_rows(s, model_inputs(s, text))]
    if not rows:
        raise SystemExit("no scored human turn in these sessions")
    return Rows(
        {g: np.stack([r[0][g] for r in rows]).astype(np.float32) for g in GROUPS},
        *(np.array([r[k] for r in rows], object if k in (5, 6) else np.int64) for k in range(1, 7)),
        [r[7] for r in rows],
    )


def decide(rows: Rows, proba: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """The most probable REL class each row's group allows, as a slot bitmask."""
    full = np.full((len(rows), len(REL)), -np.inf)
    full[:, classes] = np.log(np.clip(proba, 1e-12, 1.0))
    rel = np.argmax(np.where(allowed(rows.n_humans), full, -np.inf), 1)
    return np.array(
        [
            abs_mask(int(r), int(s), int(n))
            for r, s, n in zip(rel, rows.speaker, rows.n_humans, strict=True)
        ]
    )


# -- the learners ---------------------------------------------------------------------------

LR_GRID = (0.001, 0.003, 0.01, 0.03, 0.1)
HGB_GRID = tuple(
    {"learning_rate": 0.05, "max_leaf_nodes": leaves, "l2_regularization": l2, "max_iter": it}
    for leaves in (7, 15)
    for l2 in (0.0, 1.0)
    for it in (100, 250)
)
SVD_DIM = 32


class Learner:
    """A logistic regression (``kind`` "lr") or gradient-boosted trees ("hgb") on the
    pooled rows; ``fit`` chooses its setting on session-grouped splits of its rows."""

    def __init__(self, kind: str, groups: tuple[str, ...] = GROUPS, seed: int = 0):
        self.kind, self.groups, self.seed = kind, groups, seed
        self.param = None
        self.val = float("nan")

    def _features(self, rows: Rows, fit: bool) -> np.ndarray:
        if self.kind == "lr":
            return rows.matrix(self.groups)
        from sklearn.decomposition import TruncatedSVD

        if fit:
            self.svd = {
                g: TruncatedSVD(SVD_DIM, random_state=0).fit(rows.groups[g])
                for g in self.groups
                if g in TEXT_GROUPS
            }
        return np.concatenate(
            [
                self.svd[g].transform(rows.groups[g]) if g in self.svd else rows.groups[g]
                for g in self.groups
            ],
            1,
        )

    def _model(self, param):
        if self.kind == "lr":
            from sklearn.linear_model import LogisticRegression
            from sklearn.pipeline import make_pipeline
            from sklearn.preprocessing import StandardScaler

            return make_pipeline(StandardScaler(), LogisticRegression(C=param, max_iter=3000))
        from sklearn.ensemble import HistGradientBoostingClassifier

        return HistGradientBoostingClassifier(**param, early_stopping=False, random_state=self.seed)

    def _fit_one(self, rows: Rows, param) -> Learner:
        keep = rows.y >= 0
        x = self._features(rows.take(keep), True)
        self.model = self._model(param).fit(x, rows.y[keep])
        return self

    def fit(self, rows: Rows, splits: int = 2, log=print) -> Learner:
        grid = LR_GRID if self.kind == "lr" else HGB_GRID
        sessions = np.array(sorted(set(rows.session)), object)
        scores = np.zeros(len(grid))
        for k in range(splits):
            rng = np.random.default_rng([self.seed, k])
            held = set(rng.choice(sessions, max(1, round(0.2 * len(sessions))), replace=False))
            val = np.isin(rows.session, list(held))
            tr, va = rows.take(~val), rows.take(val)
            for i, p in enumerate(grid):
                scores[i] += np.mean(self._fit_one(tr, p).predict(va) == va.mask) / splits
        best = int(np.argmax(scores))
        self.param, self.val = grid[best], 100 * scores[best]
        log(
            f"  {self.kind}: {self.param} chosen, {self.val:.1f} % on held-out training "
            f"sessions ({splits} splits of a fifth)"
        )
        return self._fit_one(rows, self.param)

    def predict(self, rows: Rows) -> np.ndarray:
        """Slot bitmasks."""
        proba = self.model.predict_proba(self._features(rows, False))
        return decide(rows, proba, self.model.classes_)
