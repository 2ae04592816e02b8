"""Small-sample statistics for the tables and the claims (numpy + scipy.stats, no pandas).

The unit of replication is the trained model (a seed): a table cell's interval is over per-seed
means, and a comparison of two agents is a paired test over seeds (same model seed, same episode
seeds). With five seeds the choice of interval matters:

- ``mean_interval``: Student's t interval with n - 1 degrees of freedom, corrected for skewness by
  Hall's transformation (P. Hall, "On the removal of skewness by transformation", JRSS B 54(1),
  1992, 221-228). For a symmetric sample it is the plain t interval. It is the table cells' interval
  because the plain t interval under-covers the skewed seed means we actually get (success rates
  near 1, lengths with an occasional bad seed): simulated 5-seed data sets with success rates near
  0.98 give the plain t 0.915 coverage, the corrected one 0.93-0.94 (tests/test_stats.py measures
  both; a percentile bootstrap over 5 normal seed means gives 0.84).
- ``clopper_pearson``: the exact binomial interval of a rate, used where there is no spread to
  build an interval from (every seed at 1.00): over pooled episodes, so it says how sure we are of
  the models we trained, not of training.
- ``paired_test``: per-seed differences, their mean with the paired t interval, the paired t test's
  two-sided p (``scipy.stats.ttest_rel``) and an exact sign-flip p (``scipy.stats.permutation_test``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special  # quantiles only: scipy.stats takes seconds to import, loaded where tests need it

LEVEL = 0.95


def _t_quantile(p: float, df: int) -> float:
    """Student t quantile (what scipy.stats.t.ppf computes)."""
    return float(special.stdtrit(df, p))


def t_interval(x: np.ndarray, *, axis: int = -1, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plain Student t interval of the mean along ``axis``: ``(mean, low, high)``.

    ``n = 1`` gives NaN bounds (there is no spread to estimate); zero spread gives ``low = high``.
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[axis]
    m = x.mean(axis=axis)
    if n < 2:
        nan = np.full_like(m, np.nan)
        return m, nan, nan
    half = _t_quantile(0.5 + level / 2, n - 1) * x.std(axis=axis, ddof=1) / np.sqrt(n)
    return m, m - half, m + half


def mean_interval(x: np.ndarray, *, axis: int = -1, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Skewness-corrected (Hall 1992) Student t interval of the mean along ``axis``.

    With T = (mean - mu) / se and a = skewness / sqrt(n), Hall's g(t) = t + a t^2 / 3 + a^2 t^3 / 27
    + a / 6 is monotone and makes g(T) close to symmetric; the interval inverts it at the t_{n-1}
    quantiles: mu in [mean - se g^-1(q), mean - se g^-1(-q)]. For a = 0 it is the t interval.
    Vectorised over every other axis; ``n = 1`` gives NaN bounds, zero spread ``low = high``.
    """
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    n = x.shape[-1]
    m = x.mean(axis=-1)
    if n < 2:
        nan = np.full_like(m, np.nan)
        return m, nan, nan
    d = x - m[..., None]
    sd0 = np.sqrt((d**2).mean(axis=-1))
    se = x.std(axis=-1, ddof=1) / np.sqrt(n)
    # Spread below float noise of the values (e.g. 0.98 five times) counts as none: no skewness.
    spread = sd0 > 1e-9 * np.maximum(1.0, np.abs(m))
    skew = np.divide((d**3).mean(axis=-1), sd0**3, out=np.zeros_like(m), where=spread)
    a = skew / np.sqrt(n)
    q = _t_quantile(0.5 + level / 2, n - 1)

    def g_inv(y: float) -> np.ndarray:
        safe = np.where(np.abs(a) > 1e-12, a, 1.0)
        return np.where(np.abs(a) > 1e-12, 3.0 / safe * (np.cbrt(1.0 + a * (y - a / 6.0)) - 1.0), y)

    lo = np.where(spread, m - se * g_inv(q), m)
    hi = np.where(spread, m - se * g_inv(-q), m)
    return m, lo, hi


def clopper_pearson(k: np.ndarray | int, n: np.ndarray | int, *, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Exact (Clopper-Pearson) interval of a binomial rate with ``k`` successes in ``n`` trials."""
    k = np.asarray(k, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    a = 1.0 - level
    with np.errstate(invalid="ignore"):
        # beta quantiles (scipy.stats.beta.ppf is this function)
        lo = np.where(k > 0, special.betaincinv(np.maximum(k, 1e-300), n - k + 1, a / 2), 0.0)
        hi = np.where(k < n, special.betaincinv(k + 1, np.maximum(n - k, 1e-300), 1 - a / 2), 1.0)
    return lo, hi


@dataclass(frozen=True)
class PairedTest:
    """A comparison of A with B over the same seeds: everything is about ``diffs = a - b``."""

    seeds: tuple[int, ...]
    a: tuple[float, ...]
    b: tuple[float, ...]
    diffs: tuple[float, ...]
    mean: float           # mean difference
    lo: float             # paired t 95% interval of the mean difference (NaN for one seed)
    hi: float
    p: float              # two-sided paired t test (NaN for one seed)
    p_signflip: float     # two-sided exact sign-flip permutation test of the mean difference
    above: int            # seeds with a > b
    below: int            # seeds with a < b
    ties: int

    @property
    def n(self) -> int:
        return len(self.diffs)


def paired_test(a: np.ndarray, b: np.ndarray, seeds: tuple[int, ...] | None = None, *, level: float = LEVEL) -> PairedTest:
    """Paired t test and exact sign-flip test of ``mean(a - b) = 0`` over aligned per-seed values.

    Differences within 1e-12 of each other count as equal: if all are equal the t statistic is
    undefined, so ``p`` is 1 when they are all zero and 0 when they are one non-zero value.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or len(a) == 0:
        raise ValueError("paired_test needs two 1-d arrays of the same non-zero length")
    from scipy import stats as st

    d = a - b
    d = np.where(np.abs(d) < 1e-12, 0.0, d)
    n = len(d)
    m, lo, hi = t_interval(d, level=level)
    if n < 2:
        p = float("nan")
    elif np.ptp(d) < 1e-12:
        p = 1.0 if abs(d[0]) < 1e-12 else 0.0
    else:
        p = float(st.ttest_rel(a, b).pvalue)
    if n < 2:
        p_flip = float("nan")
    elif np.all(d == 0):
        p_flip = 1.0
    else:
        res = st.permutation_test(
            (d,), np.mean, permutation_type="samples", n_resamples=100_000, alternative="two-sided",
            random_state=0,  # exact (all 2^n sign flips) for n <= 16, so the seed only matters above
        )
        p_flip = float(min(1.0, res.pvalue))
    return PairedTest(
        seeds=tuple(int(s) for s in (seeds if seeds is not None else range(n))),
        a=tuple(float(v) for v in a), b=tuple(float(v) for v in b), diffs=tuple(float(v) for v in d),
        mean=float(m), lo=float(lo), hi=float(hi), p=p, p_signflip=p_flip,
        above=int((d > 0).sum()), below=int((d < 0).sum()), ties=int((d == 0).sum()),
    )


def clip_interval(lo: np.ndarray | float, hi: np.ndarray | float, bounds: tuple[float, float] | None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """An interval cut to the values the quantity can take (a rate in [0, 1], a length in
    [0, max_steps]): an interval reaching past them only says the sample was small, and a reader
    would take it for a possible value. NaN bounds stay NaN."""
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if bounds is None:
        return lo_a, hi_a
    return np.clip(lo_a, bounds[0], bounds[1]), np.clip(hi_a, bounds[0], bounds[1])


__all__ = ["LEVEL", "PairedTest", "clip_interval", "clopper_pearson", "mean_interval", "paired_test", "t_interval"]
