"""The hidden states' prior from episodes (mtrlx.models.prior): a Dirichlet posterior, its concentration fitted."""

from __future__ import annotations

import numpy as np
import pytest

from mtrlx.models.prior import A_MAX, CELL_NOISE, fit_state_prior


def episodes(weights: np.ndarray, n: int, seed: int, *, seen_share: np.ndarray | None = None) -> np.ndarray:
    """Mismatch counts ``(n, S)`` of ``n`` episodes whose states are drawn from ``weights``: an episode
    either decides its state (3 cells wrong under every other state) or saw nothing variable; with
    ``seen_share`` the chance of deciding depends on the state (a near goal is seen more)."""
    rng = np.random.default_rng(seed)
    S = len(weights)
    z = rng.choice(S, n, p=weights)
    m = np.where(np.arange(S)[None] == z[:, None], 0, 3)
    share = np.full(S, 0.5) if seen_share is None else seen_share
    m[rng.random(n) >= share[z]] = 0
    return m


def test_equal_weights_shrink_to_equal_where_the_data_allow_nothing_else() -> None:
    """Eight equally likely states, 2000 episodes: the counts spread no more than sampling noise, the
    fitted concentration goes to its bound and the mean is equal to 1e-4, though the maximum-
    likelihood weights are off by up to ~20% of 1/8."""
    m = episodes(np.full(8, 1 / 8), 2000, 0)
    p = fit_state_prior(m)
    assert p.concentration > 0.5 * A_MAX
    assert np.allclose(p.mean, 1 / 8, atol=1e-4)
    assert np.abs(p.ml - 1 / 8).max() > 0.01  # what the old estimator said
    assert p.mean.sum() == pytest.approx(1.0)


def test_unequal_weights_are_kept_not_pulled_to_uniform() -> None:
    """Weights 0.30 ... 0.05: a small concentration, and the mean within sampling error of the truth."""
    w = np.array([0.30, 0.20, 0.15, 0.10, 0.10, 0.05, 0.05, 0.05])
    p = fit_state_prior(episodes(w, 2000, 1))
    assert p.concentration < 10
    assert np.abs(p.mean - w).max() < 0.03
    assert np.abs(p.mean - p.ml).max() < 0.01
    assert (p.sd() > 0).all() and (p.sd() < 0.02).all()


def test_episodes_that_do_not_decide_still_count() -> None:
    """Three equally likely states, goal k blue in state k: goal 0 lies near the start (seen by 9
    walks in 10), goals 1 and 2 far (1 in 10). Episodes that decide are mostly state 0's (its blue
    goal is seen), so they alone say about 0.7 / 0.15 / 0.15; a walk that saw goal 0 red rules out
    state 0 only, and counting it with its likelihood brings the estimate back to a third each."""
    rng = np.random.default_rng(4)
    n = 6000
    z = rng.integers(0, 3, n)
    saw = rng.random((n, 3)) < np.array([0.9, 0.1, 0.1])  # which goals each walk saw
    colour = (np.arange(3)[None] == z[:, None])  # blue where the state's own goal
    # mismatches under each state u: a seen goal whose colour u draws otherwise
    m = np.stack([(saw & (colour != (np.arange(3)[None] == u))).sum(1) for u in range(3)], axis=1)
    best = m == m.min(1, keepdims=True)
    decided = best.sum(1) == 1
    share = np.bincount(m[decided].argmin(1), minlength=3) / decided.sum()
    assert share[0] > 0.6
    p = fit_state_prior(m)
    assert np.allclose(p.mean, 1 / 3, atol=0.02), p.mean
    assert p.counts.sum() == pytest.approx(n)


def test_repeated_maps_share_one_group_and_the_cell_noise_is_the_posteriors() -> None:
    """A spare state repeating another's map: fitted as one, its mass split in two, so the merged
    hypothesis's prior is that of the map alone."""
    w = np.array([0.6, 0.4])
    m2 = episodes(w, 1500, 3)
    m3 = m2[:, [0, 1, 1]]
    maps = np.array([[[1]], [[2]], [[2]]])
    two = fit_state_prior(m2, maps[:2])
    three = fit_state_prior(m3, maps)
    assert three.mean[1] == pytest.approx(three.mean[2])
    assert three.mean[1] + three.mean[2] == pytest.approx(two.mean[1], abs=1e-6)
    assert CELL_NOISE == 1e-3
    s = three.summary()
    assert s["distinct_maps"] == 2 and len(s["alpha"]) == 3 and s["episodes"] == 1500


def test_an_empty_dataset_gives_the_base_measure() -> None:
    p = fit_state_prior(np.zeros((0, 4)))
    assert np.allclose(p.mean, 0.25)
