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
vectorised over (member, action, cell)); each level iterates only its own values to convergence.
"""

from __future__ import annotations

import numpy as np

from mtrlx import limits
from mtrlx.env import MOVES
from mtrlx.errors import MtrlxError
from mtrlx.worlds.world import BLUE, PALETTE_F, RED, WALL

#: Hypotheses one planner accepts by default: ``mtrlx.limits.max_variants()`` (16, raisable with
#: MTRLX_MAX_VARIANTS); bitmasks are int64, so never more than this hard bound.
HARD_MAX_HYPOTHESES = 62
#: Belief subsets one planner solves (the solve costs about subsets x members x 4 x H x W per sweep).
MAX_SUBSETS = 2048
#: Elements of one (pairs, 4, H * W) array in the solve: levels are solved in chunks of this size.
CHUNK = 1 << 22
BORDER = -1


def merge_duplicates(cells: np.ndarray, prior: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Identical maps merged, their prior summed: ``(cells (S', H, W), prior (S',), index (S,))`` where
    ``index[u]`` is hypothesis u's merged row. Rows keep the order of their first occurrence."""
    c = np.asarray(cells)
    flat = c.reshape(len(c), -1)
    _, first, inverse = np.unique(flat, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # merged rows in order of first occurrence
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    index = rank[np.asarray(inverse).reshape(-1)]
    merged_prior = np.bincount(index, weights=np.asarray(prior, dtype=np.float64), minlength=len(order))
    return c[first[order]].copy(), merged_prior, index


def success_reachable(cells: np.ndarray, pos: tuple[int, int]) -> np.ndarray:
    """``(S,) bool``: in hypothesis u a blue cell can be entered from ``pos`` through open cells
    (walls block; red and blue end the walk). A flood fill, vectorised over hypotheses."""
    c = np.asarray(cells)
    S, H, W = c.shape
    open_ = (c != WALL) & (c != RED) & (c != BLUE)

    def dilate(m: np.ndarray) -> np.ndarray:
        g = m.copy()
        g[:, 1:] |= m[:, :-1]
        g[:, :-1] |= m[:, 1:]
        g[:, :, 1:] |= m[:, :, :-1]
        g[:, :, :-1] |= m[:, :, 1:]
        return g

    reach = np.zeros((S, H, W), dtype=bool)
    reach[:, pos[0], pos[1]] = True
    while True:
        grow = (dilate(reach) & open_) | reach
        if np.array_equal(grow, reach):
            break
        reach = grow
    return np.asarray((dilate(reach) & (c == BLUE)).any(axis=(1, 2)))


class BeliefPlanner:
    """Bayes-optimal values over (position, consistent subset) of a hypothesis set (module docstring).

    After construction: ``cells`` (merged), ``prior``, ``index`` (input row -> merged row),
    ``subsets`` (sorted bitmasks), ``J (n, H, W)`` expected steps to success, ``Q (n, 4, H, W)``
    expected steps of each *intended* action under the noise, ``init_masks`` (hypothesis -> first belief).
    """

    def __init__(
        self,
        cells: np.ndarray,
        prior: np.ndarray,
        offsets: np.ndarray,
        origin: tuple[int, int],
        *,
        epsilon: float,
        red_cost: float = 1000.0,
        tol: float = 1e-7,
        max_sweeps: int = 20_000,
        max_hypotheses: int | None = None,
        max_subsets: int = MAX_SUBSETS,
        merge: bool = True,
    ) -> None:
        self.max_subsets = int(max_subsets)
        cells = np.asarray(cells).astype(np.int64)
        prior = np.asarray(prior, dtype=np.float64)
        if cells.ndim != 3 or prior.shape != (len(cells),) or len(cells) < 1:
            raise MtrlxError(f"hypotheses must be cells (S, H, W) and prior (S,), got {cells.shape} and {prior.shape}")
        if not np.isfinite(prior).all() or (prior < 0).any() or prior.sum() <= 0:
            raise MtrlxError("hypothesis prior must be finite, >= 0 and not all 0")
        if merge:
            cells, prior, self.index = merge_duplicates(cells, prior)
        else:
            self.index = np.arange(len(cells))
        most = min(HARD_MAX_HYPOTHESES, limits.max_variants() if max_hypotheses is None else max_hypotheses)
        if len(cells) > most:
            raise MtrlxError(f"belief planner handles at most {most} distinct hypotheses (MTRLX_MAX_VARIANTS), got {len(cells)}")
        self.cells = cells
        self.prior = prior
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.origin = (int(origin[0]), int(origin[1]))
        self.epsilon = float(epsilon)
        self.red_cost = float(red_cost)
        self.rgb = np.moveaxis(PALETTE_F[cells], -1, 1).astype(np.float32)  # (S, 3, H, W)
        self.bits = 1 << np.arange(len(cells), dtype=np.int64)
        self._build_dynamics()
        self._enumerate()
        self._solve(tol=tol, max_sweeps=max_sweeps)

    @property
    def n(self) -> int:
        """Number of (merged) hypotheses."""
        return int(self.cells.shape[0])

    # -------------------------------------------------------------- model
    def _build_dynamics(self) -> None:
        c = self.cells
        V, H, W = c.shape
        # content of the target cell of each action, the border coded BORDER: (V, 4, H, W)
        pad = np.full((V, H + 2, W + 2), BORDER, dtype=np.int64)
        pad[:, 1:-1, 1:-1] = c
        tgt = np.stack([pad[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in MOVES], axis=1)
        bump = (tgt == BORDER) | (tgt == WALL)
        term = (tgt == RED) | (tgt == BLUE)
        rr, cc = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
        tr = rr[None] + MOVES[:, 0, None, None]  # (4, H, W)
        tc = cc[None] + MOVES[:, 1, None, None]
        moved_pos = np.clip(tr, 0, H - 1) * W + np.clip(tc, 0, W - 1)
        stay_pos = np.broadcast_to(rr * W + cc, (4, H, W))
        self.next_pos = np.where(bump, stay_pos[None], moved_pos[None])  # (V, 4, H, W) flat index
        self.term_cost = np.where(tgt == BLUE, 0.0, self.red_cost)  # used where term
        self.is_term = term & ~bump
        self.bump = bump
        # win_diff[u, u2, r, c]: u and u2 differ somewhere in the view window centred at (r, c)
        diff = c[:, None] != c[None, :]  # (V, V, H, W)
        win_diff = np.zeros_like(diff)
        dpad = np.zeros((V, V, 3 * H, 3 * W), dtype=bool)  # generous padding for any view size
        dpad[..., H : 2 * H, W : 2 * W] = diff
        for dr, dc in self.offsets:  # one shifted OR per window offset, not per cell
            if abs(dr) < H and abs(dc) < W:
                win_diff |= dpad[..., H + dr : 2 * H + dr, W + dc : 2 * W + dc]
        # agree[u, u2, a, p]: after action a from p, u2 shows exactly what u shows
        same_target = tgt[:, None] == tgt[None, :]  # (V, V, 4, H, W)
        npos_r, npos_c = self.next_pos // W, self.next_pos % W  # (V, 4, H, W)
        win_at_next = win_diff[np.arange(V)[:, None, None, None, None], np.arange(V)[None, :, None, None, None],
                               npos_r[:, None], npos_c[:, None]]  # (V, V, 4, H, W), u's next position
        agree = same_target & (term[:, None] | ~win_at_next)
        self.agree_mask = (agree * self.bits[None, :, None, None, None]).sum(axis=1)  # (V, 4, H, W) over u2
        self.universe = int(self.bits[self.prior > 0].sum())
        sr, sc = self.origin
        start_agree = ~win_diff[:, :, sr, sc]  # (V, V)
        self.init_masks = {
            u: int((start_agree[u] * self.bits).sum()) & self.universe for u in range(V) if self.prior[u] > 0
        }

    def _enumerate(self) -> None:
        V = self.n
        flat = self.agree_mask.reshape(V, -1)
        seen: set[int] = set()
        todo = sorted(set(self.init_masks.values()))
        while todo:
            s = todo.pop()
            if s in seen:
                continue
            seen.add(s)
            if len(seen) > self.max_subsets:
                raise MtrlxError(
                    f"belief planner: more than {self.max_subsets} belief subsets of {V} hypotheses can occur "
                    "(the hypotheses are told apart piecemeal); raise max_subsets or use fewer hypotheses")
            members = np.flatnonzero((s >> np.arange(V)) & 1)
            for nxt in np.unique(s & flat[members]).tolist():  # one call per subset, all members at once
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
        V, H, W = self.cells.shape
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
        V, H, W = self.cells.shape
        HW = H * W
        eps, cap = self.epsilon, self.red_cost
        agree = self.agree_mask.reshape(V, 4, HW)
        # Cells a member cannot stand on (goals, walls) are never a continuation of a reachable state;
        # pinning them at the cap keeps them from creeping up one per sweep.
        blocked = np.isin(self.cells.reshape(V, HW), (RED, BLUE, WALL))  # (V, HW)
        ps, pu = np.nonzero(member[ids])  # member pairs, grouped by subset (row-major)
        w = self.prior[pu]
        tot = np.bincount(ps, weights=w, minlength=len(ids))
        w = np.divide(w, tot[ps], out=np.zeros_like(w), where=tot[ps] > 0)  # posterior of u given s
        s_of = self.subsets[ids][ps]
        nxt = s_of[:, None, None] & agree[pu]  # (P, 4, HW)
        npos = self.next_pos.reshape(V, 4, HW)[pu]
        term = self.is_term.reshape(V, 4, HW)[pu]
        stay = (nxt == s_of[:, None, None]) & ~term
        child = self.lookup(nxt)
        if (child[~stay & ~term] < 0).any():  # pragma: no cover - enumeration is closed by construction
            raise AssertionError("belief enumeration is not closed")
        # Continuations into strict subsets were solved at lower levels: fixed for this level.
        const = np.where(term, self.term_cost.reshape(V, 4, HW)[pu], np.where(stay, 0.0, J[np.maximum(child, 0), npos]))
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
        r, c = self.origin
        tot = sum(self.prior[u] * self.J[self.lookup(np.array([m]))[0], r, c] for u, m in self.init_masks.items())
        return float(tot / sum(self.prior[u] for u in self.init_masks))

    def consistent(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``(B,)`` bitmask of the hypotheses whose colours match every seen cell of ``image (B, 3, H, W)``."""
        seen = np.asarray(mask).astype(bool)
        # Compare colours directly (palette colours are >= 0.5 apart in some channel, so 0.25 is a
        # safe threshold); this is several times cheaper than decoding every cell to a code.
        img = np.asarray(image, dtype=np.float32)
        off = (np.abs(img[:, None] - self.rgb[None]) > 0.25).any(axis=2)  # (B, S, H, W)
        mismatch = (off & seen[:, None]).any(axis=(2, 3))  # (B, S)
        return ((~mismatch) * self.bits).sum(axis=1) & self.universe

    def bump_consistent(self, last_pos: np.ndarray, last_action: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` bitmask of the hypotheses predicting the bump (or move) seen after ``last_action``."""
        bumped = (np.asarray(pos) == np.asarray(last_pos)).all(axis=1)
        pred = self.bump[:, last_action, last_pos[:, 0], last_pos[:, 1]].T  # (B, S)
        return ((pred == bumped[:, None]) * self.bits).sum(axis=1)

    def value(self, rows: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` expected steps to success of belief rows ``rows`` (>= 0) at positions ``pos (B, 2)``."""
        return self.J[rows, pos[:, 0], pos[:, 1]]

    def hopeless(self, rows: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,) bool``: no planned row, or no member hypothesis offers a success worth having."""
        rows = np.asarray(rows)
        out = rows < 0
        ok = ~out
        out[ok] = self.value(rows[ok], pos[ok]) >= self.red_cost * (1.0 - 1e-9)
        return out


__all__ = ["HARD_MAX_HYPOTHESES", "BeliefPlanner", "merge_duplicates", "success_reachable"]
