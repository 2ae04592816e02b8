"""Exact maximum-likelihood fit of a softmax-hidden Gaussian RBM, which *is* a Gaussian mixture.

With one K-way hidden unit and a fixed visible sigma, ``p(v)`` is the mixture
``sum_k pi_k N(b + W_k, sigma^2 I)`` with ``pi_k ~ exp(c_k + (||b + W_k||^2 - ||b||^2) / (2 sigma^2))``
(``mtrlx.models.rbm``), so EM fits it exactly: responsibilities, then each state's mean and weight.
Contrastive divergence on the same model drifted (measured on a generated 28 x 28 world with 8
variants: CD-1 from the templates' mean codes moved every mean 1-3 units off them and put all prior
mass on one state; EM from the same start keeps one state per template).
"""

from __future__ import annotations

import numpy as np


def em_fit(
    codes: np.ndarray, n_states: int, sigma: float, iters: int, rng: np.random.Generator,
    init_means: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]:
    """``(W (D, K), b (D,), c (K,), mean log-likelihood per iteration)``: the RBM parameters of the
    EM fit of ``codes (N, D)``, started at ``init_means (K, D)`` or at K distinct random codes."""
    z = np.asarray(codes, dtype=np.float64)
    n, D = z.shape
    K = int(n_states)
    if init_means is not None:
        m = np.array(init_means, dtype=np.float64)
    else:
        m = z[rng.choice(n, size=K, replace=n < K)].copy()
    s2 = float(sigma) ** 2
    log_pi = np.full(K, -np.log(K))
    const = -0.5 * D * np.log(2 * np.pi * s2)
    curve: list[float] = []
    zz = (z**2).sum(1)[:, None]
    for _ in range(max(1, iters)):
        d2 = np.maximum(zz - 2 * z @ m.T + (m**2).sum(1)[None], 0.0)  # (N, K)
        logr = log_pi[None] - d2 / (2 * s2)
        top = logr.max(1, keepdims=True)
        lse = top + np.log(np.exp(logr - top).sum(1, keepdims=True))
        curve.append(float((lse[:, 0] + const).mean()))
        r = np.exp(logr - lse)
        nk = r.sum(0)
        alive = nk > 1e-9
        m[alive] = (r.T @ z)[alive] / nk[alive, None]  # an empty state keeps its mean
        log_pi = np.log(np.maximum(nk, 1e-12) / n)
    b = z.mean(0)
    W = (m - b).T
    c = log_pi - ((m**2).sum(1) - (b**2).sum()) / (2 * s2)
    return W, b, c, curve
