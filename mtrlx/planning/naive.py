"""The naive references for the fast value iteration of :mod:`mtrlx.planning.valueiter`.

Kept for the tests (the fast path must be bit-identical to ``aggregate_q_naive`` and agree with
``value_iteration_loop``) and for ``benchmarks/agent_throughput.py``, which times them side by side.
Agents never use them.
"""

from __future__ import annotations

import numpy as np

from mtrlx.env import BUMP_REWARD
from mtrlx.planning.valueiter import (
    GAMMA,
    ITERS,
    Backend,
    _check,
    _maps4,
    _q_from_v,
    blocked_moves,
    q_table,
    value_iteration,
)


def value_iteration_loop(
    reward: np.ndarray,
    terminal: np.ndarray,
    wall: np.ndarray,
    *,
    gamma: float = GAMMA,
    iters: int = ITERS,
    bump: float = BUMP_REWARD,
) -> np.ndarray:
    """Reference: the same sweeps one map at a time (Python loop over maps, numpy within a map).

    Only for tests and the benchmark's baseline; agents use ``value_iteration``.
    """
    r, t, w = _check(reward, terminal, wall)
    H, W = r.shape[-2:]
    rf, tf, wf = r.reshape(-1, H, W), t.reshape(-1, H, W), w.reshape(-1, H, W)
    out = np.zeros(rf.shape, dtype=np.float32)
    for i in range(rf.shape[0]):
        blocked = blocked_moves(wf[i])
        live = ~(tf[i] | wf[i])
        V = np.zeros((H, W), dtype=np.float32)
        for _ in range(iters):
            q = _q_from_v(V, rf[i], tf[i], blocked, gamma, bump)
            V = np.where(live, q.max(0), 0).astype(np.float32)
        out[i] = V
    return out.reshape(r.shape)


def aggregate_q_naive(
    reward: np.ndarray,
    terminal: np.ndarray,
    wall: np.ndarray,
    *,
    gamma: float = GAMMA,
    iters: int = ITERS,
    bump: float = BUMP_REWARD,
    backend: Backend = "numpy",
) -> np.ndarray:
    """Reference for ``aggregate_q``: value iteration on every one of the B x K maps, then the mean.

    Only for tests and the benchmark's baseline.
    """
    r, t, w = _maps4(reward, terminal, wall)
    V = value_iteration(r, t, w, gamma=gamma, iters=iters, bump=bump, backend=backend)
    return q_table(V, r, t, w, gamma=gamma, bump=bump).mean(axis=1)


__all__ = ["aggregate_q_naive", "value_iteration_loop"]
