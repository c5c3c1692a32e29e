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


@pytest.mark.slow
def test_fit_is_deterministic_for_a_seed(reference):
    x, _, emb = reference
    assert emb.shape == (len(x), 2) and emb.dtype == np.float32
    assert np.array_equal(emb, fit_reference(x, seed=0))
    assert not np.array_equal(emb, fit_reference(x, seed=1))


@pytest.mark.slow
def test_fit_keeps_clusters_apart(reference):
    _, y, emb = reference
    centroids = np.stack([emb[y == k].mean(0) for k in range(len(CENTRES))])
    spread = max(
        np.linalg.norm(emb[y == k] - centroids[k], axis=1).mean() for k in range(len(CENTRES))
    )
    gaps = [
        np.linalg.norm(centroids[i] - centroids[j])
        for i in range(len(CENTRES))
        for j in range(i + 1, len(CENTRES))
    ]
    assert min(gaps) > 2 * spread


@pytest.mark.slow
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


@pytest.mark.slow
def test_place_rejects_features_of_another_model(reference):
    x, _, emb = reference
    with pytest.raises(ValueError, match="dimensions"):
        place(x, emb, np.zeros((3, 8), np.float32), seed=0)
    assert place(x, emb, np.zeros((0, 16), np.float32)).shape == (0, 2)


def test_fit_needs_a_few_points():
    with pytest.raises(ValueError, match="at least"):
        fit_reference(np.zeros((2, 4), np.float32))


@pytest.mark.slow
def test_place_is_opentsnes_transform(reference):
    """``place`` is openTSNE's TSNEEmbedding.transform in numpy: the same neighbours, P
    and gradient (openTSNE's exact one, theta 0), and so the same points; openTSNE's
    Barnes-Hut default lands within a small fraction of the map."""
    from openTSNE import TSNEEmbedding
    from openTSNE.tsne import kl_divergence_bh

    from mhri_replay.model.tsne import (
        TsneConfig,
        _affinities,
        _conditional_p,
        _neighbours,
        tsne_gradient,
    )

    x, _, emb = reference
    new, _ = clusters(5, seed=7)
    x64, new64 = x.astype(np.float64), new.astype(np.float64)
    aff = _affinities(x64, 0, TsneConfig())
    p_open, nb, _ = aff.to_new(new64, perplexity=5, return_distances=True)
    idx, d2 = _neighbours(x64, new64, nb.shape[1])
    assert np.array_equal(np.sort(idx, 1), np.sort(nb, 1))
    p = _conditional_p(d2, 5.0)
    np.testing.assert_allclose(p, np.take_along_axis(p_open.toarray(), idx, 1), atol=1e-9)
    grid = emb.astype(np.float64) - (emb.max(0) + emb.min(0)) / 2
    # off the reference points: openTSNE's tree skips a point where the new one is
    y = np.median(grid[idx], axis=1) + 1e-3
    _, g_open = kl_divergence_bh(
        np.ascontiguousarray(y), p_open, dof=1, bh_params={"theta": 0.0}, reference_embedding=grid
    )
    np.testing.assert_allclose(tsne_gradient(y, grid, idx, p), g_open, atol=1e-10)

    centre = (emb.max(0) + emb.min(0)) / 2
    placed = place(x, emb, new)
    for theta, tol in ((0.0, 1e-4), (0.5, 0.01 * np.ptp(emb, 0).max())):
        ref = TSNEEmbedding(
            emb.astype(np.float64), aff, negative_gradient_method="bh", theta=theta, random_state=0
        )
        theirs = np.asarray(ref.transform(new64, perplexity=5, k=25, n_iter=250)) + centre
        assert np.abs(placed - theirs).max() < tol, theta
