"""The t-SNE reference map and the placing of new points into it."""

from __future__ import annotations

import numpy as np
import pytest

from mhri_replay.model.tsne import fit_reference, place

CENTRES = (0.0, 6.0, 12.0)


def clusters(n_per: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(c, 1.0, (n_per, 16)) for c in CENTRES]).astype(np.float32)
    return x, np.repeat(np.arange(len(CENTRES)), n_per)


@pytest.fixture(scope="module")
def reference() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, y = clusters(40, seed=0)
    return x, y, fit_reference(x, seed=0)


def test_fit_is_deterministic_for_a_seed(reference):
    x, _, emb = reference
    assert emb.shape == (len(x), 2) and emb.dtype == np.float32
    assert np.array_equal(emb, fit_reference(x, seed=0))
    assert not np.array_equal(emb, fit_reference(x, seed=1))


def test_fit_keeps_clusters_apart(reference):
    _, y, emb = reference
    centroids = np.stack([emb[y == k].mean(0) for k in range(len(CENTRES))])
    spread = max(np.linalg.norm(emb[y == k] - centroids[k], axis=1).mean()
                 for k in range(len(CENTRES)))
    gaps = [np.linalg.norm(centroids[i] - centroids[j])
            for i in range(len(CENTRES)) for j in range(i + 1, len(CENTRES))]
    assert min(gaps) > 2 * spread


def test_place_puts_new_points_in_their_cluster(reference):
    x, y, emb = reference
    new, new_y = clusters(5, seed=7)
    placed = place(x, emb, new, seed=0)
    assert placed.shape == (len(new), 2) and placed.dtype == np.float32
    assert np.array_equal(placed, place(x, emb, new, seed=0))
    centroids = np.stack([emb[y == k].mean(0) for k in range(len(CENTRES))])
    nearest = np.linalg.norm(placed[:, None] - centroids[None], axis=2).argmin(1)
    assert np.array_equal(nearest, new_y)
    # The reference map itself does not move.
    assert np.array_equal(emb, fit_reference(x, seed=0))


def test_place_rejects_features_of_another_model(reference):
    x, _, emb = reference
    with pytest.raises(ValueError, match="dimensions"):
        place(x, emb, np.zeros((3, 8), np.float32), seed=0)
    assert place(x, emb, np.zeros((0, 16), np.float32)).shape == (0, 2)


def test_fit_needs_a_few_points():
    with pytest.raises(ValueError, match="at least"):
        fit_reference(np.zeros((2, 4), np.float32))
