"""Exact belief-space planning over a finite set of hypothesis maps (the core of ``bayes`` and ``mtrl-bayes``).

Input: a hypothesis set, ``cells (S, H, W)`` palette codes (start as empty) and ``prior (S,)``; the
view offsets; the cell the agent starts planning from. It knows nothing of where the hypotheses came
from (a world's variant files, a trained model's decoded maps) and imports no agent.

Belief. The posterior given everything seen is the prior restricted to the hypotheses consistent
with every seen cell, so a belief is a *subset* of hypotheses (an int64 bitmask, bit u = hypothesis
u). Hypotheses in a belief agree on every seen cell, and a step reveals only the window at the new
position (plus, where the view does not cover the neighbours, whether the move bumped), so the next
belief when hypothesis u is true is ``s & agree(u, p, a)``: the members showing what u shows after
action a from p. Belief dynamics depend only on (subset, position, action), and the planning state
is (position, subset). Only the subsets that can actually occur are planned: those reachable from the
partition of the hypotheses by the first window through ``s & agree(u, ., .)`` for members u (a
breadth-first closure), never all ``2**S``, so 16 hypotheses stay cheap where few subsets occur.
Identical hypotheses are merged first (their prior summed): they can never be told apart.

Objective. Minimise the expected number of steps to success: cost 1 per step, entering blue ends it,
entering red costs ``red_cost`` (default 1000, far above any path, so red is never chosen while
success is reachable; it still happens under epsilon noise), and no state is worse than ``red_cost``
(giving up). The step limit is not modelled.

Planned with the noise. The agent acts epsilon-greedily, so the Bellman backup is over the *executed*
action: with probability epsilon a uniformly random one of the 4 (bumps included). The expected
length is then the floor for any agent under the same epsilon and view. A subset's successors are
itself or strict subsets, so subsets are solved in order of size (all subsets of one size at once,
vectorised over (member, action, cell)); each level iterates only its own values to convergence. This
dense solver covers every cell of every subset; where more subsets occur than it takes
(``MAX_SUBSETS``), :mod:`mtrlx.planning.belief.reachable` plans only the reachable (position, subset)
states, and :mod:`mtrlx.planning.belief.search` searches online where even those do not fit.
"""

from __future__ import annotations

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.planning.belief.model import BeliefModel, Planner
from mtrlx.worlds.world import BLUE, RED, WALL

#: Belief subsets the dense solver takes (it solves every cell of every subset: about subsets x
#: members x 4 x H x W per sweep). Beyond it :mod:`mtrlx.planning.belief.reachable` plans the reachable
#: (position, subset) states only, bounded by memory (``mtrlx.planning.belief.select``).
MAX_SUBSETS = 2048
#: Elements of one (pairs, 4, H * W) array in the solve: levels are solved in chunks of this size.
CHUNK = 1 << 22


class TooManySubsets(MtrlxError):
    """More belief subsets occur than the dense solver takes: plan the reachable states instead."""


class BeliefPlanner(Planner):
    """Bayes-optimal values over (position, consistent subset) of a hypothesis set (module docstring).

    After construction: ``cells`` (merged), ``prior``, ``index`` (input row -> merged row),
    ``subsets`` (sorted bitmasks), ``J (n, H, W)`` expected steps to success, ``Q (n, 4, H, W)``
    expected steps of each *intended* action under the noise, ``init_masks`` (hypothesis -> first belief).
    """

    kind = "exact"

    def __init__(
        self, model: BeliefModel, *, tol: float = 1e-7, max_sweeps: int = 20_000, max_subsets: int = MAX_SUBSETS,
    ) -> None:
        super().__init__(model)
        self.max_subsets = int(max_subsets)
        self._enumerate()
        self._solve(tol=tol, max_sweeps=max_sweeps)

    # -------------------------------------------------------------- model
    def _enumerate(self) -> None:
        V = self.model.n
        # s & flat[u] over every (action, cell) takes the values s & d for d in u's distinct masks:
        # the same successors at a fraction of the cost (a few distinct masks per hypothesis)
        distinct = [np.unique(row) for row in self.model.agree_mask.reshape(V, -1)]
        seen: set[int] = set()
        todo = sorted(set(self.model.init_masks.values()))
        while todo:
            s = todo.pop()
            if s in seen:
                continue
            seen.add(s)
            if len(seen) > self.max_subsets:
                raise TooManySubsets(
                    f"belief planner: more than {self.max_subsets} belief subsets of {V} hypotheses can occur "
                    "(the hypotheses are told apart piecemeal); raise max_subsets, use fewer hypotheses or plan the "
                    "reachable states (planner=exact or auto)")
            members = np.flatnonzero((s >> np.arange(V)) & 1)
            for nxt in np.unique(np.concatenate([s & distinct[u] for u in members])).tolist():
                if nxt not in seen:
                    todo.append(int(nxt))
        self.subsets = np.array(sorted(seen), dtype=np.int64)

    def lookup(self, beliefs: np.ndarray) -> np.ndarray:
        """Row of each belief bitmask in ``subsets``; -1 where it is not a planned subset (empty, or
        one that no member hypothesis could lead to: the truth is not among the hypotheses)."""
        b = np.asarray(beliefs, dtype=np.int64)
        i = np.minimum(np.searchsorted(self.subsets, b), len(self.subsets) - 1)
        return np.where(self.subsets[i] == b, i, -1)

    def _solve(self, *, tol: float, max_sweeps: int) -> None:
        V, H, W = self.model.cells.shape
        HW = H * W
        n_sub = len(self.subsets)
        member = ((self.subsets[:, None] >> np.arange(V)[None, :]) & 1).astype(bool)  # (n, V)
        size = member.sum(axis=1)
        J = np.zeros((n_sub, HW))
        Q = np.zeros((n_sub, 4, HW))
        self.sweeps = 0
        for level in np.unique(size):
            # Subsets of one size never lead into each other: solve them together, in memory-sized chunks.
            level_ids = np.flatnonzero(size == level)
            per = max(1, CHUNK // (int(level) * 4 * HW))
            for lo in range(0, len(level_ids), per):
                ids = level_ids[lo : lo + per]
                J[ids], Q[ids] = self._solve_level(ids, member, J, tol=tol, max_sweeps=max_sweeps)
        self.J = J.reshape(n_sub, H, W)
        self.Q = Q.reshape(n_sub, 4, H, W)

    def _solve_level(
        self, ids: np.ndarray, member: np.ndarray, J: np.ndarray, *, tol: float, max_sweeps: int,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Values ``(J (n, HW), Q (n, 4, HW))`` of the subsets ``ids`` (all of one size), given ``J``
        of every strict subset."""
        V, H, W = self.model.cells.shape
        HW = H * W
        eps, cap = self.model.epsilon, self.model.red_cost
        agree = self.model.agree_mask.reshape(V, 4, HW)
        # Cells a member cannot stand on (goals, walls) are never a continuation of a reachable state;
        # pinning them at the cap keeps them from creeping up one per sweep.
        blocked = np.isin(self.model.cells.reshape(V, HW), (RED, BLUE, WALL))  # (V, HW)
        ps, pu = np.nonzero(member[ids])  # member pairs, grouped by subset (row-major)
        w = self.model.prior[pu]
        tot = np.bincount(ps, weights=w, minlength=len(ids))
        w = np.divide(w, tot[ps], out=np.zeros_like(w), where=tot[ps] > 0)  # posterior of u given s
        s_of = self.subsets[ids][ps]
        nxt = s_of[:, None, None] & agree[pu]  # (P, 4, HW)
        npos = self.model.next_pos.reshape(V, 4, HW)[pu]
        term = self.model.is_term.reshape(V, 4, HW)[pu]
        stay = (nxt == s_of[:, None, None]) & ~term
        child = self.lookup(nxt)
        if (child[~stay & ~term] < 0).any():  # pragma: no cover - enumeration is closed by construction
            raise AssertionError("belief enumeration is not closed")
        # Continuations into strict subsets were solved at lower levels: fixed for this level.
        const = np.where(term, self.model.term_cost.reshape(V, 4, HW)[pu], np.where(stay, 0.0, J[np.maximum(child, 0), npos]))
        del nxt, child
        pinned = (member[ids][:, :, None] & blocked[None]).any(axis=1)  # (n_level, HW)
        Jl = np.where(pinned, cap, 0.0)
        n, m = len(ids), len(ps) // len(ids)  # every subset of a level has the same number of members
        wm = w.reshape(n, m)
        flat = ps[:, None, None] * HW + npos  # where each continuation's value sits in Jl.ravel()
        Qx = np.zeros((n, 4, HW))
        for _ in range(max_sweeps):
            self.sweeps += 1
            cont = np.where(stay, Jl.ravel().take(flat), const)
            # expected cost of *executing* each action: the members' continuations, posterior-weighted
            Ql = 1.0 + np.einsum("nm,nmk->nk", wm, cont.reshape(n, m, 4 * HW)).reshape(n, 4, HW)
            Qx = (1.0 - eps) * Ql + eps * Ql.mean(axis=1, keepdims=True)  # intended action under noise
            Jn = np.where(pinned, cap, np.minimum(Qx.min(axis=1), cap))
            delta = float(np.abs(Jn - Jl).max())
            Jl = Jn
            if delta < tol:
                break
        return Jl, Qx

    # -------------------------------------------------------------- queries
    def expected_steps(self) -> float:
        """Expected episode length from the origin (ignoring the step limit), prior-weighted."""
        r, c = self.model.origin
        tot = sum(self.model.prior[u] * self.J[self.lookup(np.array([m]))[0], r, c] for u, m in self.model.init_masks.items())
        return float(tot / sum(self.model.prior[u] for u in self.model.init_masks))

    def value(self, rows: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` expected steps to success of belief rows ``rows`` (>= 0) at positions ``pos (B, 2)``."""
        return self.J[rows, pos[:, 0], pos[:, 1]]

    def hopeless(self, rows: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,) bool``: no planned row, or no member hypothesis offers a success worth having."""
        rows = np.asarray(rows)
        out = rows < 0
        ok = ~out
        out[ok] = self.value(rows[ok], pos[ok]) >= self.model.red_cost * (1.0 - 1e-9)
        return out


    # -------------------------------------------------------------- the planners' shared queries

    def q_table(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B, 4, H, W)`` expected steps of each intended action for each belief (every cell: the
        table stays valid where the agent moves); an unplanned belief gets ``red_cost`` throughout."""
        rows = self.lookup(beliefs)
        out = self.Q[np.maximum(rows, 0)].copy()
        out[rows < 0] = self.model.red_cost
        return out

    def values(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` expected steps at ``pos (B, 2)``; ``inf`` for a belief not planned."""
        rows = self.lookup(beliefs)
        return np.where(rows >= 0, self.J[np.maximum(rows, 0), pos[:, 0], pos[:, 1]], np.inf)

    def hopeless_at(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,) bool``: no planned belief, or none of its members offers a success worth having."""
        return ~(self.values(beliefs, pos) < self.model.red_cost * (1.0 - 1e-9))

    def describe(self) -> str:
        return f"exact (dense, {len(self.subsets)} subsets x {self.model.cells.shape[1] * self.model.cells.shape[2]} cells)"


__all__ = ["MAX_SUBSETS", "BeliefPlanner", "TooManySubsets"]
