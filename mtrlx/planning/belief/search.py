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
help). Each decision runs RTDP trials per episode from the episodes' current (position,
belief) states at once (vectorised over them; a state held by m episodes runs m side by side): sample the
true hypothesis from the posterior, then repeatedly back up the state (``V = min_a Q``), act
greedily on the backed-up Q with the epsilon noise, and move, until a goal or ``depth``
steps; then the trial's states are backed up again in reverse (so a value found at the end reaches
the start in one trial). The decision is the greedy
action on the Q of the current state after the trials. Because the bound is admissible, greedy
on it is optimistic: unexplored beliefs look good, so trials are drawn to the information that
resolves them, the property RTDP-Bel's convergence rests on.

Where the search spends its budget. A *decided* belief (``BeliefModel.decided``: one hypothesis,
or several with the same moves, goals and goal costs, that differ only in what they show) has its
bound as its exact value, so a decision there runs no trial (one backup gives the exact Q) and a
trial ends when it reaches one. Search therefore goes only where there is something to learn, and
the budget buys depth of search in the undecided beliefs, not walks to the goal along a
known map (trial depth ``DEPTH_PER_SIDE (H + W)``).

The beliefs the episodes actually hold start tighter than the bound: ``_subset_values`` solves the
subset's own states over the whole map (value iteration, every other belief valued by the table or
the bound), which credits what looking costs; the full-information bound alone drew greedy trials
to the goals' centroid, where the lower values kept them. The subsets that trials only imagine keep
the bound (solving each cost 0.15 s at 112 x 112).

Two bounds, as BRTDP and AEMS keep them. Beside the admissible values the table keeps an upper
bound, the value of a concrete policy: walk to a view that decides the belief, then act with full
information (``bounds.look_first_values``, one Dijkstra per subset), backed up along the
trials like the lower one. It does four things. (1) Certificate: where it is within ``CERTIFY``
(1%) of the admissible value, that policy is within 1% of the optimum and no trial runs. (1b) The
stop: trials from a state run in waves until the gap at the root closes to ``GAP`` (1%: the two
bounds prove the action within 1% of the optimum), or ``PATIENCE`` (2) waves in a row move neither
bound by 1e-3 steps, or the ``budget`` (default 32, the agents' option ``budget``) is spent; so a state
whose bounds two waves of trials in a row left unchanged gets no more this decision (at
112 x 112 with 4 variants, where the optimum checks goals and the certificate does not hold, the
full budget cost 67 CPU ms per decision and episode, this 15 ms, for the same length). (2)
Branch and bound: a trial ends once its path's steps plus the admissible value ahead reach the
upper bound at its start (the path cannot beat the known policy). (3) The decision: greedy on the
admissible Q where most trials bore it out (reached a decided belief or a goal: RTDP-Bel's rule),
greedy on the upper Q where most were cut or none ran (AEMS's rule). Either rule alone lost: with
16 goals and the marker behind (112 x 112) the optimistic bound made checking goals one by one
look cheaper than turning to look (130 against ~142 steps), so trials of 750 steps wandered and 2
episodes had not seen the marker after 52 decisions (5 s each); the look-first rule alone missed
goals seen on the way (28 x 28, 4 variants: 1.024x exact). With both: 112 x 112 x 16, 20
episodes, 148.5 mean steps, success 1.00, 14 CPU ms per decision and episode; on the planning-scale
worlds where exact fits, 0.993-1.014x exact in mean steps (``results/planning/planning_scale.md``).

The table holds one float32 row of ``H * W`` values per subset met (``MAX_TABLE_MB``, then new
subsets fall back to the bound); its memory is what bounds the search, never the world's size.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mtrlx.errors import MtrlxError
from mtrlx.planning.belief.bounds import look_first_values
from mtrlx.planning.belief.model import BeliefModel, Planner, SubsetIndex

#: Memory of the value table, MiB: past it, subsets met later keep the bound (no new rows).
MAX_TABLE_MB = 1024
#: Default budget: the most trials per decision and episode (the search stops sooner where the
#: gap at the root closes, ``GAP``, or the bounds stop moving, ``PATIENCE``), and trial depth as a
#: multiple of H + W.
DEFAULT_BUDGET = 32
DEPTH_PER_SIDE = 2
#: Search stops where the look-first policy is proven within this share of the optimum (its value
#: at most ``1 + CERTIFY`` times the admissible bound), and a trial ends once its path plus the
#: bound ahead cannot come within that share of the policy known at its start.
CERTIFY = 0.01
#: The search from a state stops once its upper bound is within this share of its lower bound: the
#: action then taken is within that share of the optimum wherever the bounds are right.
GAP = CERTIFY
#: ... or once this many waves in a row moved neither bound at the root by more than 1e-3 steps.
PATIENCE = 2


class SearchPlanner(Planner):
    """RTDP-Bel over (position, subset) with the full-information bound (module docstring)."""

    kind = "approx"

    def __init__(
        self, model: BeliefModel, *, budget: int = DEFAULT_BUDGET, depth: int | None = None, seed: int = 0,
        patience: int = PATIENCE, gap: float = GAP,
    ) -> None:
        super().__init__(model)
        if budget < 0:
            raise MtrlxError(f"search planner: budget must be >= 0 trials, got {budget}")
        H, W = self.model.shape
        self.budget = int(budget)
        self.patience, self.gap = int(patience), float(gap)
        # per searched decision: trials run, and whether the gap at the root closed (the benchmark's)
        self.searched = 0
        self.trials_run = 0
        self.closed = 0
        self.depth = int(depth) if depth is not None else DEPTH_PER_SIDE * (H + W)
        self.rng = np.random.default_rng(seed)
        self.bound = self.model.full_info()  # (S, HW)
        self._index = SubsetIndex()
        self._table = np.zeros((0, H * W), dtype=np.float32)
        self._utable = np.zeros((0, H * W), dtype=np.float32)
        self._max_rows = max(1, MAX_TABLE_MB * 2**20 // (8 * H * W))
        self.backups = 0
        self._agree = self.model.agree_mask.reshape(self.model.n, 4, H * W)
        self._npos = self.model.next_pos.reshape(self.model.n, 4, H * W)
        self._term = self.model.is_term.reshape(self.model.n, 4, H * W)
        self._tcost = np.broadcast_to(self.model.term_cost, self.model.is_term.shape).reshape(self.model.n, 4, H * W)

    # -------------------------------------------------------------- the value table
    def _rows(self, subs: np.ndarray, *, create: bool) -> np.ndarray:
        if not create:
            return self._index.find(subs)
        rows = self._index.find(subs)
        room = self._max_rows - len(self._index)
        if room <= 0 or (rows >= 0).all():
            return rows
        new = np.unique(subs[rows < 0])[:room]
        if new.size:
            self._index.add(new)
            grow = len(self._index) - len(self._table)
            if grow > 0:
                extra = np.full((max(grow, len(self._table)), self._table.shape[1]), np.nan, dtype=np.float32)
                self._table = np.concatenate([self._table, extra])
                self._utable = np.concatenate([self._utable, extra])
            for b, row in zip(new.tolist(), self._index.find(new).tolist(), strict=True):
                self._utable[row] = look_first_values(self.model, b, self._bound_row(b))
            rows = self._index.find(subs)
        return rows

    def _root_rows(self, subs: np.ndarray) -> None:
        """Rows for the beliefs the episodes hold, each started at its ``_subset_values`` (the
        subsets a trial only imagines start at the bound: solving each of them cost 0.15 s at
        112 x 112 and trials imagined ~150 per decision)."""
        todo = np.unique(subs[self._index.find(subs) < 0])
        todo = todo[~self.model.decided(todo)]
        for b, row in zip(todo.tolist(), self._rows(todo, create=True).tolist(), strict=True):
            if row >= 0:  # no row past MAX_TABLE_MB: that subset keeps the bound
                self._table[row] = self._subset_values(b)

    def _subset_values(self, sub: int) -> np.ndarray:
        """``(H * W,)`` admissible values of one undecided subset at every position: value iteration
        over that subset's own states, with every other belief it can step into valued once, by the
        table or the bound (lower bounds; the Bellman operator keeps them one), started from the bound.

        Why: the full-information bound ignores what looking costs, so greedy trials on it head for
        the goals' centroid and stay there (112 x 112, 16 goals, marker behind: every trial ran its
        448 steps and met 2 subsets); this solve carries the value of the states that see the marker
        (exact, decided) across the map, so trials walk to the information first. One sparse matrix
        of the subset's own moves; sweeps stop at a change below 1e-4 or after ``depth`` (early
        values are still lower bounds)."""
        HW = self.model.shape[0] * self.model.shape[1]
        us = np.flatnonzero(self.model.members(np.array([sub]))[0])
        w = self.model.prior[us] / self.model.prior[us].sum()
        ns = sub & self._agree[us]  # (k, 4, HW)
        npos, term = self._npos[us], self._term[us]
        stay = ~term & (ns == sub)
        other = ~term & ~stay
        cval = np.where(term, self._tcost[us], 0.0)
        if other.any():
            pairs = np.stack([ns[other], npos[other]], axis=1)
            uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
            cval[other] = self.value(uniq[:, 0], uniq[:, 1])[np.asarray(inv).reshape(-1)]
        const = 1.0 + np.einsum("k,kap->ap", w, cval).reshape(-1)  # row a * HW + p
        k_, a_, p_ = np.nonzero(stay)
        T = sp.csr_matrix((w[k_], (a_ * HW + p_, npos[k_, a_, p_])), shape=(4 * HW, HW))
        J = self._bound_row(sub)
        eps, cap = self.model.epsilon, self.model.red_cost
        for _ in range(self.depth):
            Q = (const + T @ J).reshape(4, HW)
            Jn = np.minimum(((1.0 - eps) * Q + eps * Q.mean(axis=0)).min(axis=0), cap)
            delta = float(np.abs(Jn - J).max())
            J = np.maximum(Jn, J)  # monotone from a lower bound: never below where it started
            if delta < 1e-4:
                break
        return J.astype(np.float32)

    def _bound(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        m = self.model.members(subs) * self.model.prior  # (N, S)
        tot = m.sum(axis=1)
        b = (m * self.bound[:, pos].T).sum(axis=1)
        return np.where(tot > 0, b / np.where(tot > 0, tot, 1.0), self.model.red_cost)

    def _bound_row(self, sub: int) -> np.ndarray:
        """``(H * W,)`` the bound of one subset at every position."""
        HW = self.model.shape[0] * self.model.shape[1]
        return self._bound(np.full(HW, sub, dtype=np.int64), np.arange(HW))

    def _both(self, subs: np.ndarray, pos: np.ndarray, dec: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(admissible, upper) at (subset, flat position): the admissible one backed up where
        searched, else the bound; the upper one exact (the bound) for a decided belief, from its row
        else, ``red_cost`` for a subset with none. ``dec``: ``decided(subs)`` if known."""
        rows = self._rows(subs, create=False)
        ok = rows >= 0
        lo = np.full(len(subs), np.nan)
        hi = np.full(len(subs), self.model.red_cost)
        lo[ok] = self._table[rows[ok], pos[ok]]
        hi[ok] = self._utable[rows[ok], pos[ok]]
        dec = self.model.decided(subs) if dec is None else dec
        exact = np.isnan(lo) | dec
        if exact.any():
            b = self._bound(subs[exact], pos[exact])
            lo[exact] = np.where(np.isnan(lo[exact]), b, lo[exact])
            hi[dec] = b[dec[exact]]
        return lo, hi

    def value(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Current estimate at (subset, flat position): the backed-up value, else the bound."""
        return self._both(subs, pos)[0]

    def uvalue(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """The look-first upper bound at (subset, flat position), backed up where searched: exact
        (the bound) for a decided belief, ``red_cost`` for one that has no row."""
        return self._both(subs, pos)[1]

    def backup(self, subs: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N, 4)`` Q of each intended action (noise included) at the states, from the admissible
        values and from the look-first upper bound; stores ``min Q`` of each."""
        N = len(subs)
        f, u = np.nonzero(self.model.members(subs))
        w = self.model.prior[u]
        tot = np.bincount(f, weights=w, minlength=N)
        w = w / tot[f]
        p = pos[f]
        ns = subs[f][:, None] & self._agree[u, :, p]  # (P, 4)
        np_ = self._npos[u, :, p]
        term = self._term[u, :, p]
        cont = np.where(term, self._tcost[u, :, p], 0.0)
        ucont = cont.copy()
        live = ~term
        nl = ns[live]
        dec = self.model.decided(nl)
        if not dec.all():
            self._rows(nl[~dec], create=True)  # a successor's look-first row, before it is read
        cont[live], ucont[live] = self._both(nl, np_[live], dec)
        eps = self.model.epsilon
        out = []
        for c in (cont, ucont):
            Q = 1.0 + np.zeros((N, 4))
            np.add.at(Q, f, w[:, None] * c)
            out.append((1.0 - eps) * Q + eps * Q.mean(axis=1, keepdims=True))
        Qx, Ux = out
        rows = self._rows(subs, create=True)
        ok = rows >= 0
        self._table[rows[ok], pos[ok]] = np.minimum(Qx.min(axis=1), self.model.red_cost)[ok]
        self._utable[rows[ok], pos[ok]] = np.minimum(Ux.min(axis=1), self._utable[rows[ok], pos[ok]])[ok]
        self.backups += N
        return Qx, Ux

    # -------------------------------------------------------------- search
    def unresolved(self, subs: np.ndarray) -> np.ndarray:
        """``(N,) bool``: the subset's members still differ in some move's outcome. A decided belief
        (``BeliefModel.decided``: one hypothesis, or several that differ only in what they show) has
        its bound as its exact value, so no trial is spent there and a trial ends on reaching one.
        Counting members instead kept trials walking to a goal at 16 hypotheses, where seeing the
        good goal leaves 8 marker codes that no longer matter (every trial ran its full depth)."""
        return ~self.model.decided(subs)

    def search(self, subs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Run the trials from every episode's (subset, flat position) at once; ``(N, 4)`` Q after them.

        At most ``budget`` waves (fewer where the gap at the root closes, module docstring); in
        each, a state held by m episodes runs m trials side by side (the
        budget is per decision and episode, as the agents' is), vectorised over all states. Sharing
        one state's trials among its m episodes instead cut the search at the start of a batch
        100-fold and lost quality (56 x 56, 8 variants behind: 85 mean steps against exact's 74,
        and 128 shared trials did not bring it back)."""
        subs = np.asarray(subs, dtype=np.int64)
        pos = np.asarray(pos, dtype=np.int64)
        self._root_rows(subs)
        QL, QU = self.backup(subs, pos)
        lo, hi = QL.min(axis=1), QU.min(axis=1)
        # certified: the look-first policy is within CERTIFY of the admissible bound, so of the optimum
        todo = np.flatnonzero(self.unresolved(subs) & (hi > (1.0 + CERTIFY) * lo))
        todo = todo[np.lexsort((pos[todo], subs[todo]))]  # trials of one state side by side
        pruned = np.zeros(len(subs))  # trials from each episode's state that the ceiling cut
        searched = np.zeros(len(subs), dtype=bool)
        searched[todo] = True
        ran = np.zeros(len(subs))
        still = np.zeros(len(subs), dtype=int)  # waves in a row that moved neither bound at the root
        last_lo, last_hi = np.full(len(subs), np.nan), np.full(len(subs), np.nan)
        last_lo[todo], last_hi[todo] = self._both(subs[todo], pos[todo])
        closed = np.zeros(len(subs), dtype=bool)
        for _ in range(self.budget):
            if not todo.size:
                break
            ran[todo] += 1
            s, p = subs[todo], pos[todo]
            ceiling = self.uvalue(s, p)  # what a known policy achieves from each trial's start
            cum = np.cumsum(self.model.members(s) * self.model.prior, axis=1)
            truth = (cum < self.rng.random(len(s))[:, None] * cum[:, -1:]).sum(axis=1)  # u ~ posterior
            alive = np.ones(len(s), dtype=bool)
            path: list[tuple[np.ndarray, np.ndarray]] = []
            for g in range(self.depth):
                alive &= self.unresolved(s)  # past here the bound is exact: nothing left to learn
                idx = np.flatnonzero(alive)
                if not idx.size:
                    break
                Qx, Ux = self.backup(s[idx], p[idx])
                path.append((s[idx].copy(), p[idx].copy()))
                lv = Qx.min(axis=1)
                # branch and bound: this path can no longer beat the known policy, or the bounds met
                cut = g + lv >= ceiling[idx]
                stop = cut | (Ux.min(axis=1) - lv <= 1e-6)
                pruned[todo[idx[cut]]] += 1
                a = (Qx + 1e-9 * self.rng.random(Qx.shape)).argmin(axis=1)  # greedy, random ties
                noise = self.rng.random(len(idx)) < self.model.epsilon
                a = np.where(noise, self.rng.integers(0, 4, len(idx)), a)
                u = truth[idx]
                ended = self._term[u, a, p[idx]] | stop
                s[idx] = s[idx] & self._agree[u, a, p[idx]]
                p[idx] = self._npos[u, a, p[idx]]
                alive[idx[ended]] = False
            for ps, pp in reversed(path):
                self.backup(ps, pp)
            # stop on the gap at the root: the bounds met (within GAP), or PATIENCE waves moved neither
            lo_now, hi_now = self._both(subs[todo], pos[todo])
            shut = hi_now <= (1.0 + self.gap) * lo_now + 1e-9
            closed[todo[shut]] = True
            same = (np.abs(lo_now - last_lo[todo]) <= 1e-3) & (np.abs(hi_now - last_hi[todo]) <= 1e-3)
            still[todo] = np.where(same, still[todo] + 1, 0)
            last_lo[todo], last_hi[todo] = lo_now, hi_now
            todo = todo[~shut & (still[todo] < self.patience)]
        self.searched += int(searched.sum())
        self.trials_run += int(ran.sum())
        self.closed += int(closed.sum())
        if searched.any():
            QL, QU = self.backup(subs, pos)
        # Act on the optimistic Q where the trials bore it out, i.e. most of them reached a decided
        # belief or a goal (RTDP-Bel's rule); where most were cut because their path could not beat
        # the look-first policy, or where that policy is certified, act on what it is known to
        # achieve (AEMS's rule). Either rule alone lost: the optimistic Q wandered among 16 goals at
        # 112 x 112, the look-first one missed goals on the way (28 x 28, 4 variants: 1.024x exact).
        trust_upper = ~searched | (pruned > 0.5 * np.maximum(ran, 1))
        known = QU.min(axis=1) < self.model.red_cost * (1.0 - 1e-9)
        return np.where((known & trust_upper)[:, None], QU, QL)

    # -------------------------------------------------------------- the planners' shared queries
    def q_table(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B, 4, H, W)``: the searched Q at each episode's cell, ``red_cost`` elsewhere (the agent
        decides again at every step)."""
        H, W = self.model.shape
        flat = pos[:, 0] * W + pos[:, 1]
        out = np.full((len(beliefs), 4, H * W), self.model.red_cost)
        out[np.arange(len(beliefs)), :, flat] = self.search(beliefs, flat)
        return out.reshape(len(beliefs), 4, H, W)

    def values(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` current estimate (a lower bound until searched); ``inf`` for an empty belief."""
        W = self.model.shape[1]
        b = np.asarray(beliefs, dtype=np.int64) & self.model.universe
        v = self.value(b, pos[:, 0] * W + pos[:, 1])
        return np.where(b != 0, v, np.inf)

    def hopeless_at(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """No member offers a reachable success (the bound is exact about that: it is ``red_cost``
        only where no member's map has a path to blue)."""
        return ~(self.values(beliefs, pos) < self.model.red_cost * (1.0 - 1e-9))

    def expected_steps(self) -> float:
        """The estimate at the start (the admissible bound before any search: a lower bound)."""
        W = self.model.shape[1]
        us = list(self.model.init_masks)
        masks = np.array([self.model.init_masks[u] for u in us], dtype=np.int64)
        v = self.value(masks, np.full(len(us), self.model.origin[0] * W + self.model.origin[1]))
        pr = self.model.prior[us]
        return float((pr * v).sum() / pr.sum())

    @property
    def subsets(self) -> np.ndarray:
        return np.sort(self._index.masks)

    def describe(self) -> str:
        return (f"approx (RTDP-Bel, gap {self.gap:g}, budget {self.budget} trials/decision, depth {self.depth}, "
                f"{len(self._index)} subsets met)")


__all__ = ["DEFAULT_BUDGET", "GAP", "PATIENCE", "SearchPlanner"]
