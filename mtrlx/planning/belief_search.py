"""Anytime approximate belief planning: RTDP-Bel over the consistent hypotheses, a budget per decision.

Anchor: RTDP-Bel (Geffner and Bonet 1998; Bonet and Geffner 2009, "Solving POMDPs: RTDP-Bel vs.
point-based algorithms"), not POMCP (Silver and Veness 2010, pomdp-py's ``POMCP``) nor AEMS (Ross
and Chaib-draa 2007). Why: here a belief is *exactly* a subset of a finite hypothesis set and each
hypothesis makes observations deterministic, so the belief needs no discretisation and no particle
filter (RTDP-Bel's one approximation vanishes), and the same (position, subset) states recur
across decisions and episodes, so a value table that persists lets every decision reuse all earlier
search (anytime: with enough trials it converges to the exact values on the states that matter).
POMCP's Monte-Carlo returns are noisy where we have an exact model and an admissible bound; AEMS
needs an upper bound and a best-first fringe per decision, work that is thrown away after it.

The search. The objective and noise model are those of the exact planners (expected steps to
success, ``red_cost`` for red, epsilon-noise in the backup). Values of states not yet backed up are
the admissible bound ``sum_u w_u J_u(p)``: each member hypothesis's expected steps with full
knowledge of the map (``BeliefModel.full_info``), posterior-weighted (knowing the map can only
help). Each decision runs ``trials`` RTDP trials from each distinct current (position, belief) of
the episodes at once (vectorised over them; episodes in one state share its trials): sample the
true hypothesis from the posterior, then repeatedly back up the state (``V = min_a Q``), act
greedily on the backed-up Q with the epsilon noise, and move, until a goal or ``depth``
steps; then the trial's states are backed up again in reverse (so a value found at the end reaches
the start in one trial). The decision is the greedy
action on the Q of the current state after the trials. Because the bound is admissible, greedy
on it is optimistic: unexplored beliefs look good, so trials are drawn to the information that
resolves them, the property RTDP-Bel's convergence rests on.

Where the search spends its budget. A belief down to one hypothesis is *resolved*: its bound is
its exact value (the map is known and stays known), so a decision there runs no trial (one backup
gives the exact Q) and a trial ends when it reaches one. Search therefore goes only where there is
something to learn, and the budget ``trials`` buys depth of search in the unresolved beliefs, not
walks to the goal along a known map. Measured (``bayes``, 300 episodes paired on the same episode
seeds, ratio of mean steps approx / exact with a 95% paired bootstrap interval; CPU ms per decision
per episode, batches of 100, one core of the 2-core machine under load): generated ``marker-goals``
worlds, family seed 3, 56 x 56, 8 variants, marker behind: trials 8 without the cut 1.051
[1.029, 1.074] at 3.1 ms; with it, trials 8 1.035 [1.026, 1.045] at 1.8 ms, trials 32 0.999
[0.997, 1.001] at 3.3 ms; family seed 0, trials 32: 0.997 [0.994, 1.000] at 4.4 ms. 56 x 56 with 8
variants on the way and a wall, 28 x 28 with 8 variants behind, 12 and 16 on the way: 0.998-1.000 at
trials 16 and 32 (<= 1.6 ms). Hence ``DEFAULT_TRIALS = 32``: within 1.03x of exact on every world
measured where exact fits, at a fraction of the 20 ms per decision budget; the cut is what scales
the budget with the world (work only in unresolved beliefs; trial depth ``DEPTH_PER_SIDE (H + W)``).

The table holds one float32 row of ``H * W`` values per subset met (``MAX_TABLE_MB``, then new
subsets fall back to the bound); its memory is what bounds the search, never the world's size.
"""

from __future__ import annotations

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.planning.belief_exact import SubsetIndex
from mtrlx.planning.belief_model import BeliefModel

#: Memory of the value table, MiB: past it, subsets met later keep the bound (no new rows).
MAX_TABLE_MB = 1024
#: Default trials per decision and distinct (position, belief) state (module docstring: measured within 1.03x of exact),
#: and trial depth as a multiple of H + W.
DEFAULT_TRIALS = 32
DEPTH_PER_SIDE = 2
#: Trials run side by side per state (one numpy pass per step of all of them); the waves run in turn,
#: each starting from the values the one before left. 1: sequential RTDP trials. Measured: 8 side by
#: side lost quality (tests/test_belief_scale.py's 16-variant world, 20 episodes: 50.6 mean steps
#: against <= 45 sequentially), so the knob stays at 1 until a wave is shown to keep the 1.03x.
WAVE = 1


class SearchPlanner(BeliefModel):
    """RTDP-Bel over (position, subset) with the full-information bound (module docstring)."""

    kind = "approx"

    def __init__(
        self,
        cells: np.ndarray,
        prior: np.ndarray,
        offsets: np.ndarray,
        origin: tuple[int, int],
        *,
        epsilon: float,
        red_cost: float = 1000.0,
        trials: int = DEFAULT_TRIALS,
        depth: int | None = None,
        seed: int = 0,
        max_hypotheses: int | None = None,
        merge: bool = True,
    ) -> None:
        super().__init__(cells, prior, offsets, origin, epsilon=epsilon, red_cost=red_cost,
                         max_hypotheses=max_hypotheses, merge=merge)
        if trials < 0:
            raise MtrlxError(f"search planner: trials must be >= 0, got {trials}")
        H, W = self.shape
        self.trials = int(trials)
        self.depth = int(depth) if depth is not None else DEPTH_PER_SIDE * (H + W)
        self.rng = np.random.default_rng(seed)
        self.bound = self.full_info()  # (S, HW)
        self._index = SubsetIndex()
        self._table = np.zeros((0, H * W), dtype=np.float32)
        self._max_rows = max(1, MAX_TABLE_MB * 2**20 // (4 * H * W))
        self.backups = 0
        self._agree = self.agree_mask.reshape(self.n, 4, H * W)
        self._npos = self.next_pos.reshape(self.n, 4, H * W)
        self._term = self.is_term.reshape(self.n, 4, H * W)
        self._tcost = np.broadcast_to(self.term_cost, self.is_term.shape).reshape(self.n, 4, H * W)

    # -------------------------------------------------------------- the value table
    def _rows(self, subs: np.ndarray, *, create: bool) -> np.ndarray:
        if not create:
            return self._index.find(subs)
        rows = self._index.find(subs)
        room = self._max_rows - len(self._index)
        new = np.unique(subs[rows < 0])[: max(room, 0)]
        if new.size:
            self._index.add(new)
            grow = len(self._index) - len(self._table)
            if grow > 0:
                extra = np.full((max(grow, len(self._table)), self._table.shape[1]), np.nan, dtype=np.float32)
                self._table = np.concatenate([self._table, extra])
            rows = self._index.find(subs)
        return rows

    def _bound(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        m = self.members(subs) * self.prior  # (N, S)
        tot = m.sum(axis=1)
        b = (m * self.bound[:, pos].T).sum(axis=1)
        return np.where(tot > 0, b / np.where(tot > 0, tot, 1.0), self.red_cost)

    def value(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Current estimate at (subset, flat position): the backed-up value, else the bound."""
        rows = self._rows(subs, create=False)
        v = np.full(len(subs), np.nan)
        ok = rows >= 0
        v[ok] = self._table[rows[ok], pos[ok]]
        miss = np.isnan(v)
        if miss.any():
            v[miss] = self._bound(subs[miss], pos[miss])
        return v

    def backup(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(N, 4)`` Q of each intended action (noise included) at the states; stores ``min Q``."""
        N = len(subs)
        f, u = np.nonzero(self.members(subs))
        w = self.prior[u]
        tot = np.bincount(f, weights=w, minlength=N)
        w = w / tot[f]
        p = pos[f]
        ns = subs[f][:, None] & self._agree[u, :, p]  # (P, 4)
        np_ = self._npos[u, :, p]
        term = self._term[u, :, p]
        cont = np.where(term, self._tcost[u, :, p], 0.0)
        live = ~term
        cont[live] = self.value(ns[live], np_[live])
        Q = 1.0 + np.zeros((N, 4))
        np.add.at(Q, f, w[:, None] * cont)
        Qx = (1.0 - self.epsilon) * Q + self.epsilon * Q.mean(axis=1, keepdims=True)
        rows = self._rows(subs, create=True)
        ok = rows >= 0
        self._table[rows[ok], pos[ok]] = np.minimum(Qx.min(axis=1), self.red_cost)[ok]
        self.backups += N
        return Qx

    # -------------------------------------------------------------- search
    def unresolved(self, subs: np.ndarray) -> np.ndarray:
        """``(N,) bool``: the subset still holds two or more hypotheses. A resolved (single-hypothesis)
        belief's bound is its exact value (the map is known and stays known), so no trial is spent
        there and a trial ends on reaching one."""
        return (subs & (subs - 1)) != 0

    def search(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Run the trials from every distinct (subset, flat position) at once; ``(N, 4)`` Q after them.

        Episodes standing in the same state share its trials (``trials`` per distinct state, not per
        episode): in a batch that starts together, 100 episodes at one state ran 100x the budget there
        (3,200 trials of 400 steps at 112 x 112 with 16 hypotheses, 37 s for the first decision)."""
        subs = np.asarray(subs, dtype=np.int64)
        pos = np.asarray(pos, dtype=np.int64)
        _, first, inv = np.unique(np.stack([subs, pos], axis=1), axis=0, return_index=True, return_inverse=True)
        if len(first) < len(subs):
            return self.search(subs[first], pos[first])[np.asarray(inv).reshape(-1)]
        todo = np.flatnonzero(self.unresolved(subs))
        done = 0
        while todo.size and done < self.trials:
            # one wave: up to WAVE trials per state side by side (one backup call per step of them all)
            k = min(WAVE, self.trials - done)
            done += k
            s, p = np.repeat(subs[todo], k), np.repeat(pos[todo], k)
            cum = np.cumsum(self.members(s) * self.prior, axis=1)
            truth = (cum < self.rng.random(len(s))[:, None] * cum[:, -1:]).sum(axis=1)  # u ~ posterior
            alive = np.ones(len(s), dtype=bool)
            path: list[tuple[np.ndarray, np.ndarray]] = []
            for _ in range(self.depth):
                alive &= self.unresolved(s)  # past here the bound is exact: nothing left to learn
                idx = np.flatnonzero(alive)
                if not idx.size:
                    break
                Qx = self.backup(s[idx], p[idx])
                path.append((s[idx].copy(), p[idx].copy()))
                a = (Qx + 1e-9 * self.rng.random(Qx.shape)).argmin(axis=1)  # greedy, random ties
                noise = self.rng.random(len(idx)) < self.epsilon
                a = np.where(noise, self.rng.integers(0, 4, len(idx)), a)
                u = truth[idx]
                ended = self._term[u, a, p[idx]]
                s[idx] = s[idx] & self._agree[u, a, p[idx]]
                p[idx] = self._npos[u, a, p[idx]]
                alive[idx[ended]] = False
            for ps, pp in reversed(path):
                self.backup(ps, pp)
        return self.backup(subs, pos)

    # -------------------------------------------------------------- the planners' shared queries
    def q_table(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B, 4, H, W)``: the searched Q at each episode's cell, ``red_cost`` elsewhere (the agent
        decides again at every step)."""
        H, W = self.shape
        flat = pos[:, 0] * W + pos[:, 1]
        out = np.full((len(beliefs), 4, H * W), self.red_cost)
        out[np.arange(len(beliefs)), :, flat] = self.search(beliefs, flat)
        return out.reshape(len(beliefs), 4, H, W)

    def values(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` current estimate (a lower bound until searched); ``inf`` for an empty belief."""
        W = self.shape[1]
        b = np.asarray(beliefs, dtype=np.int64) & self.universe
        v = self.value(b, pos[:, 0] * W + pos[:, 1])
        return np.where(b != 0, v, np.inf)

    def hopeless_at(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """No member offers a reachable success (the bound is exact about that: it is ``red_cost``
        only where no member's map has a path to blue)."""
        return ~(self.values(beliefs, pos) < self.red_cost * (1.0 - 1e-9))

    def expected_steps(self) -> float:
        """The estimate at the start (the admissible bound before any search: a lower bound)."""
        W = self.shape[1]
        us = list(self.init_masks)
        masks = np.array([self.init_masks[u] for u in us], dtype=np.int64)
        v = self.value(masks, np.full(len(us), self.origin[0] * W + self.origin[1]))
        pr = self.prior[us]
        return float((pr * v).sum() / pr.sum())

    @property
    def subsets(self) -> np.ndarray:
        return np.sort(self._index.masks)

    def describe(self) -> str:
        return f"approx (RTDP-Bel, {self.trials} trials/decision, depth {self.depth}, {len(self._index)} subsets met)"


__all__ = ["SearchPlanner"]
