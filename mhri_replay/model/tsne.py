"""t-SNE maps of fused features: a reference map of the training corpus, and new points in it.

A session has about twenty utterances, too few for a t-SNE of their own. The model
ships a reference map fitted on its training corpus (``fit_reference``, run at the
end of training); replay places a session's utterances into that map with openTSNE's
transform (``place``), which optimises only the new points against the fixed
reference. Both are deterministic for a seed: exact nearest neighbours (the corpus is
a few thousand points at most), Barnes-Hut gradients and one thread.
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

    return PerplexityBasedNN(ref, perplexity=_perplexity(len(ref), config.perplexity),
                             method="exact", n_jobs=1, random_state=seed)


def fit_reference(features: np.ndarray, seed: int = 0,
                  config: TsneConfig | None = None) -> np.ndarray:
    """Fit the reference map of ``features`` (N, D); returns the embedding (N, 2) float32."""
    from openTSNE import TSNE

    config = config or TsneConfig()
    x = _as_matrix(features, "features")  # (N, D)
    if len(x) < MIN_REFERENCE_POINTS:
        raise ValueError(f"a t-SNE reference map needs at least {MIN_REFERENCE_POINTS} points, "
                         f"got {len(x)}; train on a larger corpus")
    tsne = TSNE(perplexity=_perplexity(len(x), config.perplexity), neighbors="exact",
                initialization="pca", negative_gradient_method="bh", n_jobs=1,
                random_state=seed)
    emb = tsne.fit(x)  # (N, 2)
    return np.asarray(emb, dtype=np.float32)  # (N, 2)


def place(ref_features: np.ndarray, ref_embedding: np.ndarray, new_features: np.ndarray,
          seed: int = 0, config: TsneConfig | None = None) -> np.ndarray:
    """Place ``new_features`` (M, D) into the reference map; returns (M, 2) float32.

    The reference points stay where ``fit_reference`` put them; each new point starts
    at the median of its nearest reference points and is optimised against them.
    """
    from openTSNE import TSNEEmbedding

    config = config or TsneConfig()
    ref = _as_matrix(ref_features, "ref_features")  # (N, D)
    ref_emb = _as_matrix(ref_embedding, "ref_embedding")  # (N, 2)
    new = _as_matrix(new_features, "new_features")  # (M, D)
    if ref_emb.shape != (len(ref), 2):
        raise ValueError(f"ref_embedding must be ({len(ref)}, 2), got {ref_emb.shape}")
    if new.shape[1] != ref.shape[1]:
        raise ValueError(f"new_features have {new.shape[1]} dimensions, the reference map "
                         f"{ref.shape[1]}; the features come from another model")
    if len(new) == 0:
        return np.zeros((0, 2), dtype=np.float32)
    emb = TSNEEmbedding(ref_emb, _affinities(ref, seed, config), negative_gradient_method="bh",
                        random_state=seed)
    perplexity = _perplexity(len(ref) + 1, config.place_perplexity)
    placed = emb.transform(new, perplexity=perplexity, k=min(25, len(ref)),
                           n_iter=config.place_iterations)
    return np.asarray(placed, dtype=np.float32)  # (M, 2)
