"""t-SNE maps of fused features: a reference map of the training corpus, and new points in it.

A session has about twenty utterances, too few for a t-SNE of their own. The model
ships a reference map fitted on its training corpus (``fit_reference``, run at the
end of training, with openTSNE); replay places a session's utterances into that map
(``place``) as openTSNE's ``TSNEEmbedding.transform`` does, which optimises only the
new points against the fixed reference: each starts at the median of its nearest
reference points and follows the t-SNE gradient against them, with openTSNE's
defaults for the task (perplexity 5, 250 steps at learning rate 0.1, exaggeration
1.5, momentum 0.8, gains, gradients clipped to 0.25). ``place`` is that procedure in
numpy with exact gradients (openTSNE's Barnes-Hut approximates them): a replay then
needs neither openTSNE nor scikit-learn, whose imports cost 2 s of a 3-s replay on a
loaded machine; tests/model/test_tsne.py holds it to openTSNE's gradient and placement.
Both are deterministic: exact nearest neighbours (the corpus is a few thousand
points at most) and one thread.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mhri_replay.core.errors import ConfigError


@dataclass(frozen=True)
class TsneConfig:
    """Settings of the reference map and of placing new points in it.

    perplexity: effective neighbour count of the reference map (openTSNE's default,
        30), lowered to (N - 1) / 3 for small corpora, where t-SNE needs 3 * perplexity
        < N.
    place_perplexity: neighbour count of a new point (openTSNE's transform default, 5).
    place_iterations: optimisation steps of the new points (openTSNE's default, 250).
    """

    perplexity: float = 30.0
    place_perplexity: float = 5.0
    place_iterations: int = 250

    def __post_init__(self) -> None:
        if self.perplexity <= 0 or self.place_perplexity <= 0:
            raise ConfigError("perplexities must be > 0", "TsneConfig", "openTSNE uses 30 and 5")
        if self.place_iterations < 1:
            raise ConfigError("place_iterations must be >= 1", "TsneConfig", "openTSNE uses 250")


# Fewer points than this cannot hold a t-SNE with any perplexity >= 1.
MIN_REFERENCE_POINTS = 4


def _as_matrix(features: np.ndarray, name: str) -> np.ndarray:
    x = np.ascontiguousarray(features, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"{name} must be (N, D), got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} holds NaN or infinite values; check the model's features")
    return x


def _perplexity(n: int, wanted: float) -> float:
    return float(max(1.0, min(wanted, (n - 1) / 3.0)))


def _affinities(ref: np.ndarray, seed: int, config: TsneConfig):
    from openTSNE.affinity import PerplexityBasedNN

    return PerplexityBasedNN(
        ref,
        perplexity=_perplexity(len(ref), config.perplexity),
        method="exact",
        n_jobs=1,
        random_state=seed,
    )


def fit_reference(
    features: np.ndarray, seed: int = 0, config: TsneConfig | None = None
) -> np.ndarray:
    """Fit the reference map of ``features`` (N, D); returns the embedding (N, 2) float32."""
    from openTSNE import TSNE

    config = config or TsneConfig()
    x = _as_matrix(features, "features")  # (N, D)
    if len(x) < MIN_REFERENCE_POINTS:
        raise ValueError(
            f"a t-SNE reference map needs at least {MIN_REFERENCE_POINTS} points, "
            f"got {len(x)}; train on a larger corpus"
        )
    tsne = TSNE(
        perplexity=_perplexity(len(x), config.perplexity),
        neighbors="exact",
        initialization="pca",
        negative_gradient_method="bh",
        n_jobs=1,
        random_state=seed,
    )
    emb = tsne.fit(x)  # (N, 2)
    return np.asarray(emb, dtype=np.float32)  # (N, 2)


def _neighbours(ref: np.ndarray, new: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(M, k) indices of each new point's k nearest reference points, nearest first, and
    the squared distances (exact, as openTSNE's ``method="exact"``)."""
    d2 = (new * new).sum(1)[:, None] - 2 * new @ ref.T + (ref * ref).sum(1)[None]  # (M, N)
    idx = np.argsort(d2, axis=1, kind="stable")[:, :k]
    return idx, np.maximum(np.take_along_axis(d2, idx, 1), 0.0)


def _conditional_p(d2: np.ndarray, perplexity: float) -> np.ndarray:
    """(M, k) Gaussian affinities of each row of squared distances, with the precision
    found by bisection so that the row's perplexity is ``perplexity`` (each row sums to 1:
    openTSNE's point-wise normalisation of new points)."""
    target = np.log(perplexity)
    m = len(d2)
    beta, lo, hi = np.ones(m), np.zeros(m), np.full(m, np.inf)
    d = d2 - d2[:, :1]  # shifted by the nearest: the same P, no underflow
    for _ in range(100):
        p = np.exp(-d * beta[:, None])
        s = p.sum(1)
        entropy = np.log(s) + beta * (d * p).sum(1) / s
        high = entropy > target  # too flat: sharpen
        lo = np.where(high, beta, lo)
        hi = np.where(high, hi, beta)
        beta = np.where(np.isinf(hi), beta * 2, (lo + hi) / 2)
        if np.abs(entropy - target).max() < 1e-8:
            break
    return p / s[:, None]


def tsne_gradient(
    y: np.ndarray, ref: np.ndarray, idx: np.ndarray, p: np.ndarray, ref_sq: np.ndarray | None = None
) -> np.ndarray:
    """(M, 2) KL gradient of new points ``y`` against the fixed reference map ``ref``
    (N, 2), Student-t kernel, each new point's kernel normalised over the reference
    alone (as openTSNE's for a partial embedding): attraction along the P of its
    neighbours ``idx`` (M, k), repulsion from every reference point. The repulsion
    sum_j q_ij^2 (y_i - r_j) is y_i sum_j q_ij^2 - (q^2 @ r)_i: two products, no
    (M, N, 2) array. ``ref_sq``: the reference's squared norms (N,), if known."""
    ref_sq = (ref * ref).sum(1) if ref_sq is None else ref_sq
    q = y @ (-2 * ref.T)  # (M, N), turned in place into 1 / (1 + |y_i - r_j|^2)
    q += (y * y).sum(1)[:, None]
    q += ref_sq
    np.maximum(q, 0.0, out=q)
    q += 1.0
    np.reciprocal(q, out=q)
    norm = q.sum(1)[:, None]
    q *= q
    repulsion = (y * q.sum(1)[:, None] - q @ ref) / norm  # (M, 2)
    diff = y[:, None, :] - ref[idx]  # (M, k, 2)
    w = p / (1.0 + (diff * diff).sum(-1))  # (M, k): P times the kernel
    return np.einsum("mk,mkc->mc", w, diff) - repulsion


def place(
    ref_features: np.ndarray,
    ref_embedding: np.ndarray,
    new_features: np.ndarray,
    seed: int = 0,
    config: TsneConfig | None = None,
) -> np.ndarray:
    """Place ``new_features`` (M, D) into the reference map; returns (M, 2) float32, in
    the reference map's coordinates.

    The reference points stay where ``fit_reference`` put them; each new point starts
    at the median of its nearest reference points and is optimised against them.
    ``seed`` is kept for the callers: the placement has nothing random.
    """
    config = config or TsneConfig()
    ref = _as_matrix(ref_features, "ref_features")  # (N, D)
    ref_emb = _as_matrix(ref_embedding, "ref_embedding")  # (N, 2)
    new = _as_matrix(new_features, "new_features")  # (M, D)
    if ref_emb.shape != (len(ref), 2):
        raise ValueError(f"ref_embedding must be ({len(ref)}, 2), got {ref_emb.shape}")
    if new.shape[1] != ref.shape[1]:
        raise ValueError(
            f"new_features have {new.shape[1]} dimensions, the reference map "
            f"{ref.shape[1]}; the features come from another model"
        )
    if len(new) == 0:
        return np.zeros((0, 2), dtype=np.float32)
    perplexity = _perplexity(len(ref) + 1, config.place_perplexity)
    k = min(len(ref), int(3 * perplexity))  # openTSNE's neighbours of a new point
    idx, d2 = _neighbours(ref, new, k)
    p = _conditional_p(d2, perplexity) * PLACE_EXAGGERATION  # (M, k)
    centre = (ref_emb.max(0) + ref_emb.min(0)) / 2  # openTSNE optimises about it
    grid = ref_emb - centre
    y = np.median(grid[idx[:, :PLACE_INIT_NEIGHBOURS]], axis=1)  # (M, 2)
    update, gains = np.zeros_like(y), np.ones_like(y)
    grid_sq = (grid * grid).sum(1)
    for _ in range(config.place_iterations):
        g = tsne_gradient(y, grid, idx, p, grid_sq)
        norm = np.linalg.norm(g, axis=1)
        g *= np.minimum(1.0, PLACE_MAX_GRAD_NORM / (norm + 1e-6))[:, None]
        flipped = np.sign(update) != np.sign(g)
        gains = np.where(flipped, gains + 0.2, gains * 0.8 + 0.01)
        update = PLACE_MOMENTUM * update - PLACE_LEARNING_RATE * gains * g
        y += update
    return (y + centre).astype(np.float32)  # (M, 2)


# openTSNE's TSNEEmbedding.transform defaults (openTSNE 1.0)
PLACE_INIT_NEIGHBOURS = 25
PLACE_EXAGGERATION = 1.5
PLACE_LEARNING_RATE = 0.1
PLACE_MOMENTUM = 0.8
PLACE_MAX_GRAD_NORM = 0.25
