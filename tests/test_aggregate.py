"""The aggregate over worlds: IQM, stratified bootstrap, probability of improvement, profiles,
checked by hand and against the ``rliable`` library itself where it imports."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest

from mtrlx.analysis import aggregate as ag


def _rliable():  # type: ignore[no-untyped-def]
    try:  # rliable 1.2 pins arch < 8, which fails to import beside pandas 3 (a TypeError, not ImportError)
        from rliable import library as rly
        from rliable import metrics
    except Exception as e:  # noqa: BLE001
        msg = f"rliable does not import here ({type(e).__name__}): install it with arch >= 8"
        if os.environ.get("MTRLX_REQUIRE_RLIABLE"):  # CI sets it (.ci/run): the cross-check must run there
            pytest.fail(msg)
        pytest.skip(msg)
    return rly, metrics


def test_iqm_and_improvement_by_hand() -> None:
    x = [np.array([0.0, 1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0, 7.0])]
    assert ag.iqm(x) == pytest.approx(np.mean([2, 3, 4, 5]))  # middle half of the 8 values
    a, b = [np.array([1.0, 1.0])], [np.array([1.0, 0.0])]
    assert ag.probability_of_improvement(a, b) == pytest.approx(0.75)  # 2 wins, 2 ties of 4 pairs
    prof = ag.performance_profile(x, np.array([-1.0, 3.5, 10.0]))
    assert prof.tolist() == [1.0, 0.5, 0.0]


def test_against_rliable() -> None:
    _, metrics = _rliable()
    rng = np.random.default_rng(3)
    X, Y = rng.normal(0.8, 0.2, (5, 4)), rng.normal(0.6, 0.3, (5, 4))  # runs x worlds
    per = lambda m: [m[:, j] for j in range(m.shape[1])]  # noqa: E731
    assert ag.iqm(per(X)) == pytest.approx(float(metrics.aggregate_iqm(X)))
    assert ag.probability_of_improvement(per(X), per(Y)) == pytest.approx(float(metrics.probability_of_improvement(X, Y)))
    # rliable's own bootstrap (rly.get_interval_estimates) fails inside arch >= 8 (its random_state
    # argument), so the interval is checked against a direct stratified bootstrap instead
    m, lo, hi = ag.iqm_interval(per(X), reps=4000)
    boot = np.random.default_rng(0)
    ref = [float(metrics.aggregate_iqm(np.stack([X[boot.integers(0, 5, 5), j] for j in range(4)], axis=1)))
           for _ in range(4000)]
    assert m == pytest.approx(float(metrics.aggregate_iqm(X)))
    assert lo == pytest.approx(float(np.quantile(ref, 0.025)), abs=0.02)
    assert hi == pytest.approx(float(np.quantile(ref, 0.975)), abs=0.02)


def test_normalised_scores_put_random_at_0_and_bayes_at_1() -> None:
    rows = []
    for world, (lr, lb) in {"w1": (200.0, 40.0), "w2": (150.0, 50.0)}.items():
        for seed in range(3):
            rows += [{"world": world, "spec": "random", "seed": seed, "length": lr, "final_reward": 0.0},
                     {"world": world, "spec": "bayes", "seed": seed, "length": lb, "final_reward": 1.0},
                     {"world": world, "spec": "mtrl0", "seed": seed, "length": (lr + lb) / 2, "final_reward": 1.0}]
    sc = ag.normalised_scores(pd.DataFrame(rows))
    assert [float(x.mean()) for x in sc["random"]] == [0.0, 0.0]
    assert [float(x.mean()) for x in sc["bayes"]] == [1.0, 1.0]
    assert [float(x.mean()) for x in sc["mtrl0"]] == [0.5, 0.5]
    t = ag.aggregate_table({"score_length": sc}, reps=200)
    row = t[t["agent"] == "mtrl0"].iloc[0]
    assert row["iqm"] == pytest.approx(0.5) and row["iqm_lo"] == pytest.approx(0.5) and row["runs"] == 6
