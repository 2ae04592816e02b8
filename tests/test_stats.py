"""Coverage of the table intervals at 3, 5 and 10 seeds, the ceiling interval, and the paired test.

Each case simulates many data sets of per-seed means (the unit of replication is the trained model),
some with the two levels of our CSVs: a seed effect, then several hundred episodes per seed. The
95% interval must cover the true mean in 93-97% of them. Negative controls show the test can
fail: the normal-quantile interval, the percentile bootstrap over seed means (what the report
used to print) and the plain t interval near the success ceiling all cover less than 93%.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as st

from mtrlx.evaluate.stats import clopper_pearson, mean_interval, paired_test, t_interval

SIMS = 20_000
EPISODES = 500


def coverage(lo: np.ndarray, hi: np.ndarray, truth: float) -> float:
    return float(np.mean((lo <= truth) & (truth <= hi)))


def cases(rng: np.random.Generator, n: int) -> dict[str, tuple[np.ndarray, float]]:
    """name -> (per-seed means (SIMS, n), true mean)."""
    out: dict[str, tuple[np.ndarray, float]] = {"normal": (rng.normal(3.0, 2.0, (SIMS, n)), 3.0)}
    s = 0.35  # skewness about 1.2
    out["lognormal"] = (rng.lognormal(0.0, s, (SIMS, n)), float(np.exp(s * s / 2)))
    out["beta success rate"] = (rng.beta(18, 2, (SIMS, n)), 0.9)  # skewness -1.1
    # Two levels, like our CSVs: each seed's model has its own success rate near the ceiling, then
    # EPISODES Bernoulli episodes; the cell is the mean of the seed success rates.
    p = rng.beta(196, 4, (SIMS, n))
    out["success near 1, 500 episodes/seed"] = (rng.binomial(EPISODES, p) / EPISODES, 0.98)
    # Lengths: a right-skewed seed effect (gamma) and gamma-distributed episode lengths (shape 4);
    # the mean of EPISODES such episodes is gamma(4 * EPISODES) distributed.
    mu = 43.0 + rng.gamma(2.0, 1.0, (SIMS, n))
    out["length, 500 episodes/seed"] = (rng.gamma(4 * EPISODES, mu / (4 * EPISODES)), 45.0)
    return out


@pytest.mark.parametrize("n", [3, 5, 10])
def test_interval_coverage(n: int) -> None:
    rng = np.random.default_rng(100 + n)
    for name, (x, truth) in cases(rng, n).items():
        m, lo, hi = mean_interval(x)
        np.testing.assert_allclose(m, x.mean(1))
        c = coverage(lo, hi, truth)
        assert 0.93 <= c <= 0.97, f"{n} seeds, {name}: coverage {c:.3f}"


def test_symmetric_samples_give_the_student_t_interval() -> None:
    x = np.array([[1.0, 2.0, 3.0, 4.0, 5.0], [2.0, 2.0, 5.0, 8.0, 8.0]])
    _, lo, hi = mean_interval(x)
    half = st.t.ppf(0.975, 4) * x.std(1, ddof=1) / np.sqrt(5)
    np.testing.assert_allclose(lo, x.mean(1) - half)
    np.testing.assert_allclose(hi, x.mean(1) + half)
    # A skewed sample stretches the interval on the side of the long tail.
    _, lo, hi = mean_interval(np.array([0.96, 0.98, 1.0, 1.0, 1.0]))
    assert (0.988 - lo) > (hi - 0.988) > 0
    # No spread: a single point (the report then says so); one seed: no interval at all.
    assert mean_interval(np.ones(5)) == (1.0, 1.0, 1.0)
    assert np.isnan(mean_interval(np.ones(1))[1])


def test_negative_controls_undercover() -> None:
    """The same coverage test rejects the intervals it should (so it is not a test that cannot fail)."""
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 1.0, (SIMS, 5))
    m, s = x.mean(1), x.std(1, ddof=1) / np.sqrt(5)
    assert coverage(m - 1.96 * s, m + 1.96 * s, 0.0) < 0.90  # normal quantile at 4 df
    idx = rng.integers(0, 5, (1000, 5))
    boot = x[:4000][:, idx].mean(2)  # 4000 data sets x 1000 resamples
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=1)
    assert coverage(lo, hi, 0.0) < 0.90  # percentile bootstrap over 5 seed means
    p = rng.beta(98, 2, (SIMS, 5))
    _, lo, hi = t_interval(rng.binomial(EPISODES, p) / EPISODES)
    assert coverage(lo, hi, 0.98) < 0.93  # plain t at the ceiling: the reason for the correction


def test_clopper_pearson() -> None:
    lo, hi = clopper_pearson(np.array([0, 3, 500]), np.array([500, 10, 500]))
    assert lo[0] == 0.0 and hi[2] == 1.0
    assert hi[0] == pytest.approx(1 - 0.025 ** (1 / 500)) and lo[2] == pytest.approx(0.025 ** (1 / 500))
    ref = st.binomtest(3, 10).proportion_ci(method="exact")
    assert (lo[1], hi[1]) == pytest.approx((ref.low, ref.high))
    # exact intervals cover at least 95% for every p
    rng = np.random.default_rng(3)
    for p in (0.5, 0.98, 0.999):
        k = rng.binomial(500, p, SIMS)
        lo, hi = clopper_pearson(k, 500)
        assert coverage(lo, hi, p) >= 0.95


def test_paired_test_by_hand() -> None:
    # BW-H, mtrl0 minus mtrl-alpha length per seed (issue 8): p about 0.04, one seed the other way.
    d = np.array([-1.05, 4.41, 4.17, 3.75, 5.10])
    r = paired_test(50 + d, np.full(5, 50.0), seeds=(0, 1, 2, 3, 4))
    assert r.n == 5 and r.above == 4 and r.below == 1 and r.ties == 0
    assert r.mean == pytest.approx(d.mean())
    assert r.p == pytest.approx(st.ttest_1samp(d, 0.0).pvalue) and 0.03 < r.p < 0.05
    half = st.t.ppf(0.975, 4) * d.std(ddof=1) / np.sqrt(5)
    assert (r.lo, r.hi) == pytest.approx((d.mean() - half, d.mean() + half))
    assert r.p_signflip == pytest.approx(4 / 32)  # exact: the flips with |mean| >= 3.276
    same = paired_test(np.ones(5), np.ones(5))
    assert same.p == 1.0 and same.p_signflip == 1.0 and same.ties == 5
    with pytest.raises(ValueError):
        paired_test(np.ones(3), np.ones(4))


def test_paired_test_size_and_pairing() -> None:
    """Under no difference it rejects about 5%; pairing removes the shared seed effect."""
    rng = np.random.default_rng(11)
    seed_effect = rng.normal(0.0, 5.0, (4000, 5))
    a = seed_effect + rng.normal(0.0, 1.0, (4000, 5))
    b = seed_effect + rng.normal(0.0, 1.0, (4000, 5))
    p = st.ttest_rel(a, b, axis=1).pvalue
    assert 0.03 < float(np.mean(p < 0.05)) < 0.07
    # a true difference of 2.5 is found by the paired test far more often than by pooling seeds
    a = a + 2.5
    paired = float(np.mean(st.ttest_rel(a, b, axis=1).pvalue < 0.05))
    unpaired = float(np.mean(st.ttest_ind(a, b, axis=1).pvalue < 0.05))
    assert paired > 0.7 and unpaired < 0.2
    r = paired_test(a[0], b[0])
    assert r.p == pytest.approx(float(st.ttest_rel(a[0], b[0]).pvalue))


def test_every_interval_shown_stays_in_its_range(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """One seed with 3 failures in 50 episodes, and three seeds far apart: the rates stay in
    [0, 1], the reward in [-1, 1], the length in [0, max_steps] (bw-e: 200)."""
    import pandas as pd

    from mtrlx.evaluate.runner import summarize
    from mtrlx.experiments.ablation import over_seeds

    rows = []
    for seed, (fails, steps) in enumerate([(3, 30), (0, 190), (40, 199)]):
        for e in range(50):
            bad = e < fails
            rows.append({"world": "bw-e", "agent": "random", "seed": seed, "episode": e, "variant": e % 2,
                         "variant_name": "a", "steps": steps if not bad else 5,
                         "outcome": "failure" if bad else "success", "final_reward": -1.0 if bad else 1.0,
                         "return": -1.0 if bad else 1.0})
    df = pd.DataFrame(rows)
    for frame in (df[df["seed"] == 0], df):
        s = summarize(frame).iloc[0]
        for m, (lo, hi) in {"success_rate": (0, 1), "final_reward": (-1, 1), "length": (0, 200)}.items():
            assert lo <= s[f"{m}_lo"] <= s[m] <= s[f"{m}_hi"] <= hi, (m, s[f"{m}_lo"], s[f"{m}_hi"])
    one = summarize(df[df["seed"] == 0]).iloc[0]
    assert one["final_reward_lo"] > 0.6  # the plain t over episodes, not the skew-corrected overshoot
    tidy = pd.DataFrame({"world": "bw-e", "row": "x", "agent": "x", "seed": [0, 1, 2],
                         "success": [0.0, 1.0, 0.05], "length": [199.0, 20.0, 195.0]})
    o = over_seeds(tidy).iloc[0]
    assert 0 <= o["success_lo"] and o["success_hi"] <= 1 and 0 <= o["length_lo"] and o["length_hi"] <= 200
