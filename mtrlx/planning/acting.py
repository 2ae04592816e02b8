"""Action selection on Q-values: greedy with random tie-breaking, and epsilon-greedy.

``epsilon_greedy`` draws a uniformly random action (bumps included) with probability epsilon, else
the argmax with ties broken uniformly at random (a fixed tie order makes north win every tie). It
always draws the same amount of randomness per call, so a seeded run is reproducible whatever the
values are. Re-exported by :mod:`mtrlx.planning.valueiter`.
"""

from __future__ import annotations

import numpy as np

from mtrlx.errors import MtrlxError

#: Relative tolerance of a tie: float32 sweeps along different paths can leave equal values a few
#: ulps apart. Relative, not absolute, because late in an STRL episode the pseudo-reward eps_n has
#: decayed to ~1e-8 and its differences still say which way the frontier is.
TIE_RTOL = 1e-5
TIE_ATOL = 1e-12


def greedy(q: np.ndarray, rng: np.random.Generator, *, rtol: float = TIE_RTOL, atol: float = TIE_ATOL) -> np.ndarray:
    """Argmax over the last axis of ``q (B, A)``; ties (``q >= best - rtol * |best| - atol``) broken
    uniformly at random."""
    q = np.asarray(q, dtype=np.float64)
    u = rng.random(q.shape)
    best = q.max(axis=-1, keepdims=True)
    return np.where(q >= best - rtol * np.abs(best) - atol, u, -1.0).argmax(axis=-1).astype(np.int64)


def epsilon_greedy(
    q: np.ndarray, epsilon: float, rng: np.random.Generator, *, rtol: float = TIE_RTOL, atol: float = TIE_ATOL
) -> np.ndarray:
    """``(B,)`` int64 actions: with prob. epsilon uniform over all 4 actions, else greedy on ``q (B, 4)``.

    Exactly three draws from ``rng`` per call (tie-break, explore flag, random action), independent of
    the values, so seeded runs reproduce.
    """
    q = np.asarray(q)
    if q.ndim != 2:
        raise MtrlxError(f"epsilon_greedy expects q of shape (B, A), got {q.shape}")
    if not 0.0 <= epsilon <= 1.0:
        raise MtrlxError(f"epsilon must be in [0, 1], got {epsilon}")
    a = greedy(q, rng, rtol=rtol, atol=atol)
    explore = rng.random(q.shape[0]) < epsilon
    rand = rng.integers(0, q.shape[1], size=q.shape[0])
    return np.where(explore, rand, a).astype(np.int64)
