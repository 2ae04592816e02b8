"""Exact belief planning over the *reachable* (position, belief) states only, bounded by memory.

The dense solver (:mod:`mtrlx.planning.belief.dense`) solves every cell of every belief subset that can
occur anywhere; with 16 hypotheses told apart piecemeal thousands of subsets occur, but each only
near the cells where it can arise. This planner enumerates the (position, subset) states reachable
from the start breadth-first (vectorised: one level of the search is one numpy pass over all its
(state, member, action) triples), and solves them by value iteration over one sparse matrix
``T (4 N, N)`` (scipy.sparse): row ``4 i + a`` holds, for state i and executed action a, the
posterior weight of each member hypothesis on the state it leads to; entering a goal is a constant
(0 for blue, ``red_cost`` for red). Objective, noise model and cap are those of the dense solver, so
both give the same values where both run (held by ``tests/test_belief_scale.py``).

Bounded by memory, not by a count: every expansion level estimates the bytes the solve needs
(``BYTES_PER_PAIR`` per (state, member, action) triple, ``BYTES_PER_STATE`` per state, the visited
bitmap) and refuses with :class:`BeliefTooLarge` (one line: the states found, the memory needed and
the limit) as soon as the estimate passes ``memory_limit_mb()`` (``MTRLX_BELIEF_MEMORY_MB``, default
2048); the agents then plan approximately (``planner=auto``) or report it (``planner=exact``).

Value iteration starts from the admissible bound (each member's full-information value, prior-
weighted), so states from which no success is reachable start at the cap instead of climbing to it
one step per sweep.
"""

from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp

from mtrlx.errors import MtrlxError
from mtrlx.planning.belief.model import BeliefModel, Planner, SubsetIndex

#: Memory the exact solve may take, MiB (environment variable ``ENV_MEMORY``): a world past it is
#: planned approximately (why: a state space that does not fit is better searched than swapped).
DEFAULT_MEMORY_MB = 2048
ENV_MEMORY = "MTRLX_BELIEF_MEMORY_MB"
#: Solve bytes per (state, member, executed action) triple: COO build (int64 row, col, float64 w)
#: and the CSR copy (int32 col, float64 w), measured peak about 1.5x the sum.
BYTES_PER_PAIR = 56
#: Per state: J, Q (4), the bound, the keys and the BFS arrays.
BYTES_PER_STATE = 96


class BeliefTooLarge(MtrlxError):
    """The reachable belief states do not fit the memory limit (the message says how many and how much)."""


def memory_limit_mb() -> int:
    """``MTRLX_BELIEF_MEMORY_MB`` (read at each check), default ``DEFAULT_MEMORY_MB``."""
    raw = os.environ.get(ENV_MEMORY, "")
    if not raw:
        return DEFAULT_MEMORY_MB
    try:
        v = int(raw)
    except ValueError:
        raise MtrlxError(f"{ENV_MEMORY} must be a positive integer (MiB), got {raw!r}") from None
    if v < 1:
        raise MtrlxError(f"{ENV_MEMORY} must be a positive integer (MiB), got {raw!r}")
    return v


class ReachablePlanner(Planner):
    """Exact values over the reachable (position, belief) states (module docstring).

    After construction: ``subsets`` (the index of the subsets found), ``keys (N,)`` sorted state
    keys ``id * H * W + pos``, ``J (N,)``, ``Q (N, 4)`` expected steps of each intended action,
    ``states`` N, ``sweeps``, ``memory_mb`` the estimate it was planned within.
    """

    kind = "exact"

    def __init__(
        self, model: BeliefModel, *, tol: float = 1e-7, max_sweeps: int = 20_000, memory_mb: int | None = None,
    ) -> None:
        super().__init__(model)
        self.limit_mb = memory_limit_mb() if memory_mb is None else int(memory_mb)
        self.index_ = SubsetIndex()
        self._expand()
        self._solve(tol=tol, max_sweeps=max_sweeps)

    # -------------------------------------------------------------- enumeration
    def _estimate(self, states: int, triples: int, subsets: int) -> float:
        H, W = self.model.shape
        return (states * BYTES_PER_STATE + triples * BYTES_PER_PAIR + subsets * H * W) / 2**20

    def _expand(self) -> None:
        H, W = self.model.shape
        HW = H * W
        agree = self.model.agree_mask.reshape(self.model.n, 4, HW)
        npos_t = self.model.next_pos.reshape(self.model.n, 4, HW)
        term_t = self.model.is_term.reshape(self.model.n, 4, HW)
        p0 = self.model.origin[0] * W + self.model.origin[1]
        first = np.unique(np.array(list(self.model.init_masks.values()), dtype=np.int64))
        ids = self.index_.add(first)
        visited = np.zeros((max(16, 2 * len(ids)), HW), dtype=bool)  # (subset id, pos), grown by doubling
        visited[ids, p0] = True
        keys = [ids * HW + p0]
        front_sub, front_pos = first, np.full(len(first), p0, dtype=np.int64)
        n_states, n_triples = len(first), 0
        while len(front_sub):
            f, u = np.nonzero(self.model.members(front_sub))
            s, p = front_sub[f], front_pos[f]
            n_triples += 4 * len(f)
            ns = s[:, None] & agree[u, :, p]  # (P, 4): the belief after each executed action
            np_ = npos_t[u, :, p]
            live = ~term_t[u, :, p]
            ns, np_ = ns[live], np_[live]
            sid = self.index_.add(ns)
            if len(self.index_) > len(visited):
                grown = np.zeros((2 * len(self.index_), HW), dtype=bool)
                grown[: len(visited)] = visited
                visited = grown
            k = np.unique(sid * HW + np_)
            k = k[~visited[k // HW, k % HW]]
            visited[k // HW, k % HW] = True
            keys.append(k)
            n_states += len(k)
            front_sub, front_pos = self.index_.masks[k // HW], k % HW
            # triples still to come are at least the new frontier's members: count them in the check
            need = self._estimate(n_states, n_triples + 4 * int(self.model.members(front_sub).sum()), len(self.index_))
            if need > self.limit_mb:
                raise BeliefTooLarge(
                    f"exact belief planning needs more than {n_states:,} reachable (position, belief) states of "
                    f"{self.model.n} hypotheses, about {need / 1024:.1f} GiB or more, over the {self.limit_mb} MiB limit "
                    f"({ENV_MEMORY}); use --option planner=approx (or auto)")
        self.keys = np.sort(np.concatenate(keys))
        self.memory_mb = self._estimate(len(self.keys), n_triples, len(self.index_))

    # -------------------------------------------------------------- solve
    def _solve(self, *, tol: float, max_sweeps: int) -> None:
        H, W = self.model.shape
        HW = H * W
        N = len(self.keys)
        sub, pos = self.index_.masks[self.keys // HW], self.keys % HW
        i, u = np.nonzero(self.model.members(sub))
        w = self.model.prior[u]
        tot = np.bincount(i, weights=w, minlength=N)
        w = np.divide(w, tot[i], out=np.zeros_like(w), where=tot[i] > 0)  # posterior of u at state i
        p = pos[i]
        term = self.model.is_term.reshape(self.model.n, 4, HW)[u, :, p]  # (P, 4)
        tcost = np.broadcast_to(self.model.term_cost, self.model.is_term.shape).reshape(self.model.n, 4, HW)[u, :, p]
        child = self.state_of(sub[i][:, None] & self.model.agree_mask.reshape(self.model.n, 4, HW)[u, :, p],
                              self.model.next_pos.reshape(self.model.n, 4, HW)[u, :, p])
        if (child[~term] < 0).any():  # pragma: no cover - the enumeration is closed by construction
            raise AssertionError("reachable belief enumeration is not closed")
        row = i[:, None] * 4 + np.arange(4)[None, :]
        const = 1.0 + np.bincount(row[term], weights=(w[:, None] * tcost)[term], minlength=4 * N)
        T = sp.csr_matrix((np.broadcast_to(w[:, None], term.shape)[~term], (row[~term], child[~term])),
                          shape=(4 * N, N))
        del child, row, term, tcost
        # the admissible start: each member's full-information value, posterior-weighted
        J = np.minimum(np.bincount(i, weights=w * self.model.full_info()[u, p], minlength=N), self.model.red_cost)
        eps, cap = self.model.epsilon, self.model.red_cost
        Qx = np.zeros((N, 4))
        self.sweeps = 0
        for _ in range(max_sweeps):
            self.sweeps += 1
            Q = (const + T @ J).reshape(N, 4)
            Qx = (1.0 - eps) * Q + eps * Q.mean(axis=1, keepdims=True)  # intended action under noise
            Jn = np.minimum(Qx.min(axis=1), cap)
            delta = float(np.abs(Jn - J).max()) if N else 0.0
            J = Jn
            if delta < tol:
                break
        self.J, self.Q = J, Qx

    # -------------------------------------------------------------- queries
    @property
    def states(self) -> int:
        return int(len(self.keys))

    @property
    def subsets(self) -> np.ndarray:
        return np.sort(self.index_.masks)

    def state_of(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """State rows of (belief bitmask, flat position) pairs, -1 where not a reachable state."""
        H, W = self.model.shape
        sid = self.index_.find(beliefs)
        k = sid * (H * W) + np.asarray(pos, dtype=np.int64)
        j = np.minimum(np.searchsorted(self.keys, k), len(self.keys) - 1)
        return np.where((sid >= 0) & (self.keys[j] == k), j, -1)

    def values(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` expected steps at ``pos (B, 2)``; ``inf`` where the state was not planned."""
        W = self.model.shape[1]
        j = self.state_of(beliefs, pos[:, 0] * W + pos[:, 1])
        return np.where(j >= 0, self.J[np.maximum(j, 0)], np.inf)

    def hopeless_at(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        return ~(self.values(beliefs, pos) < self.model.red_cost * (1.0 - 1e-9))

    def q_table(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B, 4, H, W)``: each belief's Q at every reachable cell of it (``red_cost`` elsewhere)."""
        H, W = self.model.shape
        HW = H * W
        out = np.full((len(beliefs), 4, HW), self.model.red_cost)
        sid = self.index_.find(beliefs)
        lo = np.searchsorted(self.keys, sid * HW)
        hi = np.searchsorted(self.keys, sid * HW + HW)
        for b in np.flatnonzero(sid >= 0).tolist():  # one slice per episode: a subset's states are contiguous
            out[b][:, self.keys[lo[b] : hi[b]] % HW] = self.Q[lo[b] : hi[b]].T
        return out.reshape(len(beliefs), 4, H, W)

    def expected_steps(self) -> float:
        """Expected episode length from the origin (ignoring the step limit), prior-weighted."""
        W = self.model.shape[1]
        us = list(self.model.init_masks)
        j = self.state_of(np.array([self.model.init_masks[u] for u in us]), np.full(len(us), self.model.origin[0] * W + self.model.origin[1]))
        pr = self.model.prior[us]
        return float((pr * self.J[j]).sum() / pr.sum())

    def describe(self) -> str:
        return f"exact (reachable, {self.states} states, {self.sweeps} sweeps, ~{self.memory_mb:.0f} MiB)"


__all__ = ["BeliefTooLarge", "ReachablePlanner", "memory_limit_mb"]
