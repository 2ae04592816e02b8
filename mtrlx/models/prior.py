"""The hidden states' prior, from the collected episodes: a Dirichlet posterior over the task's frequencies.

Each collected episode is one draw of the task: its variant was drawn from the world's weights, and
the walk that saw it does not depend on which variant it is (reward-free, and a red or a blue goal
ends it alike). What an episode tells about its state is the likelihood of its seen cells under
each state's map, with the model's cell noise (``CELL_NOISE`` per wrong cell, the likelihood
posterior's): a walk that saw a marker bit and a red goal is consistent with a few states, one that
saw nothing variable with all. Every episode counts, partial views included; dropping the ambiguous
ones would bias the estimate, since which episodes decide depends on the variant (a goal near the
start is seen, and so decides, more often than a far one).

The model. Frequencies ``pi ~ Dirichlet(a, ..., a)`` over the distinct state maps, each episode's
state ``~ pi``, its seen cells given the state as above. Fitted by variational Bayes EM (Bishop,
PRML 10.2): ``q(pi) = Dirichlet(a + n)``, with ``n`` the expected episodes per state, each
episode's responsibilities ``∝ likelihood x exp(E_q[log pi])``.

The concentration ``a``, and why. The base measure is uniform because a state's label carries no
meaning before the data (the states are exchangeable); that is not an assumption that the
*weights* are equal. How far the task's weights are from equal is ``a``, and it is fitted, not
chosen: the ``a`` that maximises the evidence (type-II maximum likelihood, the
variational bound on it maximised over ``log a`` within ``[A_MIN, A_MAX]``).
Counts no more spread than a multinomial's sampling noise give a large ``a`` (the posterior mean
shrinks the sampling noise away); counts of unequal weights (0.30 ... 0.05) give a small one (the
counts dominate). With exact counts this is the Dirichlet-multinomial's type-II ML; with partial
views it is its variational version.

What is kept: ``alpha = a + n`` (the posterior's parameters, recorded in the RBM's JSON), its mean
(the prior every posterior and planner uses: the posterior predictive of the next episode's state,
which is what a Bayes-optimal agent plans on when the frequencies are uncertain), and the
maximum-likelihood weights (the previous estimator, for comparison).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, special

#: Probability that one seen cell shows another colour than the state's map draws (the likelihood
#: posterior's ``cell_noise`` default): what a wrong cell costs an episode's likelihood.
CELL_NOISE = 1e-3
#: Bounds of the fitted concentration per state. Below 0.05 the prior would push rare states to 0
#: before any data; above 1e6 the posterior mean is the uniform one to 1e-6 at any realistic count.
A_MIN, A_MAX = 0.05, 1e6
#: No state exactly at 0: the prior is stored as a log.
FLOOR = 1e-6


@dataclass
class StatePrior:
    """The fitted Dirichlet posterior over the frequencies of ``S`` states (module docstring)."""

    alpha: np.ndarray  # (S,) posterior parameters a + n, per state (a state repeated shares its group's)
    concentration: float  # a, per distinct map
    counts: np.ndarray  # (S,) expected episodes per state
    ml: np.ndarray  # (S,) maximum-likelihood weights (the sample-frequency estimator)
    episodes: int
    groups: int  # distinct maps
    iterations: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def mean(self) -> np.ndarray:
        """``(S,)`` the posterior mean: the prior the posteriors and planners use (floored at ``FLOOR``)."""
        m = self.alpha / self.alpha.sum()
        return (m + FLOOR) / (1.0 + FLOOR * len(m))

    def sd(self) -> np.ndarray:
        """``(S,)`` posterior standard deviation of each state's frequency."""
        a0 = self.alpha.sum()
        m = self.alpha / a0
        return np.sqrt(m * (1.0 - m) / (a0 + 1.0))

    def summary(self) -> dict[str, Any]:
        """What the RBM's JSON records (``state_prior``)."""
        return {
            "estimator": "episodes, variational Bayes EM, Dirichlet posterior, type-II ML concentration",
            "cell_noise": CELL_NOISE, "episodes": self.episodes, "distinct_maps": self.groups,
            "concentration": self.concentration, "alpha": self.alpha.tolist(), "mean": self.mean.tolist(),
            "sd": self.sd().tolist(), "expected_counts": self.counts.tolist(), "ml_weights": self.ml.tolist(),
            "iterations": self.iterations, **self.extra,
        }


def _vb(lik: np.ndarray, a: float, iters: int, tol: float, counts: np.ndarray | None = None) -> tuple[np.ndarray, float, int]:
    """Variational Bayes EM of the mixture weights at a fixed concentration ``a``: ``(expected
    counts (G,), evidence lower bound, iterations)``; ``lik (n, G)`` each episode's likelihoods."""
    n, G = lik.shape
    c = np.full(G, n / G) if counts is None else counts
    it = 0
    r = np.full((n, G), 1.0 / G)
    for it in range(1, iters + 1):  # noqa: B007 (returned)
        alpha = a + c
        elog = special.digamma(alpha) - special.digamma(alpha.sum())
        r = lik * np.exp(elog - elog.max())
        r /= r.sum(1, keepdims=True)
        new = r.sum(0)
        done = float(np.abs(new - c).max()) < tol * max(n, 1)
        c = new
        if done:
            break
    alpha = a + c
    elog = special.digamma(alpha) - special.digamma(alpha.sum())
    with np.errstate(divide="ignore"):
        logr = np.where(r > 0, np.log(np.maximum(r, 1e-300)), 0.0)
        loglik = np.log(np.maximum(lik, 1e-300))
    fit = float((r * (loglik + elog[None] - logr)).sum())
    kl = float(special.gammaln(alpha.sum()) - special.gammaln(alpha).sum() - special.gammaln(G * a)
               + G * special.gammaln(a) + ((alpha - a) * elog).sum())
    return c, fit - kl, it


def ml_weights(lik: np.ndarray, iters: int, tol: float) -> np.ndarray:
    """``(S,)`` maximum-likelihood mixing weights of ``n`` draws with likelihoods ``lik (n, S)`` (EM)."""
    n, S = lik.shape
    pi = np.full(S, 1.0 / S)
    for _ in range(iters):
        post = lik * pi
        post /= post.sum(1, keepdims=True)
        new = post.mean(0)
        done = float(np.abs(new - pi).max()) < tol
        pi = new
        if done:
            break
    return pi


def fit_state_prior(
    mism: np.ndarray, maps: np.ndarray | None = None, *, noise: float = CELL_NOISE, iters: int = 2000,
    tol: float = 1e-9,
) -> StatePrior:
    """The Dirichlet posterior over the states' frequencies from every episode's mismatch counts
    ``mism (n, S)`` (seen cells each state's map draws in another colour) (module docstring).

    ``maps (S, H, W)``: the states' maps; states with the same map are one group (the data cannot
    tell them apart), fitted as one and sharing its posterior equally, so a repeated spare state
    changes no hypothesis's prior."""
    mism = np.asarray(mism, dtype=np.float64)
    n, S = mism.shape
    if maps is None:
        group = np.arange(S)
    else:
        _, group = np.unique(np.asarray(maps).reshape(S, -1), axis=0, return_inverse=True)
        group = np.asarray(group).reshape(-1)
    G = int(group.max()) + 1
    size = np.bincount(group, minlength=G).astype(np.float64)
    # a group's likelihood is its states' (identical maps: identical mismatches)
    first = np.array([int(np.flatnonzero(group == g)[0]) for g in range(G)])
    ll = mism[:, first] * np.log(noise)
    lik = np.exp(ll - ll.max(1, keepdims=True)) if n else np.ones((0, G))
    ml = ml_weights(lik, iters, tol) if n else np.full(G, 1.0 / G)
    # type-II ML of a: the evidence bound maximised over log a (one variational fit per a tried)
    if G < 2:
        a = A_MAX
        counts, _, it = _vb(lik, a, iters, tol)
    else:
        res = optimize.minimize_scalar(lambda la: -_vb(lik, float(np.exp(la)), iters, tol)[1],
                                       bounds=(np.log(A_MIN), np.log(A_MAX)), method="bounded",
                                       options={"xatol": 1e-4})
        a = float(np.exp(res.x))
        counts, _, it = _vb(lik, a, iters, tol)
    alpha_g = a + counts
    per = alpha_g[group] / size[group]  # a group's posterior split equally among its states
    return StatePrior(
        alpha=per, concentration=float(a), counts=(counts[group] / size[group]), ml=ml[group] / size[group],
        episodes=int(n), groups=G, iterations=it,
    )


__all__ = ["A_MAX", "A_MIN", "CELL_NOISE", "StatePrior", "fit_state_prior"]
