"""The framework half of the belief planners: one hypothesis model, and the base every planner builds on.

:class:`BeliefModel` is the hypothesis set and its belief dynamics, built once per hypothesis set
and handed to whichever planner plans it (``select.make_belief_planner`` tries the dense solver, the
reachable-state solver and the search on the *same* model instead of rebuilding it for each);
:class:`Planner` is what a planner is over it (``model``, ``kind``, the agent-facing queries), with
the one constructor from raw hypotheses (:meth:`Planner.over`). :class:`SubsetIndex` maps bitmasks
to dense ids for the planners that grow their state set.

A belief is a *subset* of hypotheses (an int64 bitmask, bit u = hypothesis u): the posterior given
everything seen is the prior restricted to the hypotheses consistent with every seen cell. Hypotheses
in a belief agree on every seen cell, and a step reveals only the window at the new position (plus,
where the view does not cover the neighbours, whether the move bumped), so the next belief when
hypothesis u is true is ``s & agree(u, p, a)``: the members showing what u shows after action a from
p. :class:`BeliefModel` builds those tables once, vectorised over (hypothesis, action, cell), and the
admissible bound of the approximate planner: each hypothesis's own expected steps with the epsilon
noise and full knowledge of the map (``full_info``; knowing the map can only help, so the prior-
weighted mean over a belief's members never exceeds the belief's true value, the QMDP bound).

Identical hypotheses are merged first (their prior summed): they can never be told apart.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
from scipy import ndimage

from mtrlx import limits
from mtrlx.env import MOVES
from mtrlx.errors import MtrlxError
from mtrlx.planning.horizon import bfs_distance
from mtrlx.worlds.world import BLUE, PALETTE_F, RED, WALL

#: Hypotheses one planner accepts by default: ``mtrlx.limits.max_variants()`` (16, raisable with
#: MTRLX_MAX_VARIANTS); bitmasks are int64, so never more than this hard bound.
HARD_MAX_HYPOTHESES = 62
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
    (walls block; red and blue end the walk). One 4-connected labelling per hypothesis (the flood
    fill it replaces took one dilation per step of the longest path: ~0.3 s at 112 x 112)."""
    c = np.asarray(cells)
    S, H, W = c.shape
    r0, c0 = int(pos[0]), int(pos[1])
    out = np.zeros(S, dtype=bool)
    for u in range(S):
        walk = (c[u] != WALL) & (c[u] != RED) & (c[u] != BLUE)
        walk[r0, c0] = True  # the walk starts where the agent stands
        lab, _ = ndimage.label(walk)  # 4-connected
        reach = lab == lab[r0, c0]
        near = reach.copy()  # the cells one step from the reached ones
        near[1:] |= reach[:-1]
        near[:-1] |= reach[1:]
        near[:, 1:] |= reach[:, :-1]
        near[:, :-1] |= reach[:, 1:]
        out[u] = bool((near & (c[u] == BLUE)).any())
    return out


class BeliefModel:
    """Validated, merged hypotheses and their belief dynamics (module docstring).

    ``cells (S, H, W)`` merged, ``prior``, ``index`` (input row -> merged row), ``next_pos``,
    ``is_term``, ``term_cost``, ``bump`` ``(S, 4, H, W)``, ``agree_mask (S, 4, H, W)`` bitmasks,
    ``universe`` (the hypotheses of positive prior), ``init_masks`` (hypothesis -> first belief at
    ``origin``).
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
        max_hypotheses: int | None = None,
        merge: bool = True,
    ) -> None:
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
            why = ("its beliefs are int64 bitmasks" if most == HARD_MAX_HYPOTHESES
                   else "MTRLX_MAX_VARIANTS" if max_hypotheses is None else "the caller's bound")
            raise MtrlxError(f"belief planner handles at most {most} distinct hypotheses ({why}), got {len(cells)}")
        self.cells = cells
        self.prior = prior
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.origin = (int(origin[0]), int(origin[1]))
        self.epsilon = float(epsilon)
        self.red_cost = float(red_cost)
        self.rgb = np.moveaxis(PALETTE_F[cells], -1, 1).astype(np.float32)  # (S, 3, H, W)
        self.bits = 1 << np.arange(len(cells), dtype=np.int64)
        self._full: np.ndarray | None = None
        self._build_dynamics()

    @property
    def n(self) -> int:
        """Number of (merged) hypotheses."""
        return int(self.cells.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.cells.shape[1]), int(self.cells.shape[2])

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
        # view_agree[u, p]: the hypotheses showing what u shows in the window centred at p
        self.view_agree = ((~win_diff) * self.bits[None, :, None, None]).sum(axis=1).reshape(V, H * W)
        self.agree_mask = (agree * self.bits[None, :, None, None, None]).sum(axis=1)  # (V, 4, H, W) over u2
        self.universe = int(self.bits[self.prior > 0].sum())
        sr, sc = self.origin
        start_agree = ~win_diff[:, :, sr, sc]  # (V, V)
        self.init_masks = {
            u: int((start_agree[u] * self.bits).sum()) & self.universe for u in range(V) if self.prior[u] > 0
        }
        # hypotheses with the same moves, goals and goal costs everywhere (they may differ in what
        # they show, e.g. a marker's colours): a belief inside one such class is decided, its value
        # the class's full-information value, whatever is still unknown
        dyn = np.concatenate([self.next_pos.reshape(V, -1), np.where(self.is_term, 1 + (tgt == BLUE), 0).reshape(V, -1)],
                             axis=1)
        _, cls = np.unique(dyn, axis=0, return_inverse=True)
        cls = np.asarray(cls).reshape(-1)
        self.dyn_class = cls
        self.class_masks = np.array([int(self.bits[cls == k].sum()) for k in range(int(cls.max()) + 1)], dtype=np.int64)

    def decided(self, subsets: np.ndarray) -> np.ndarray:
        """``(N,) bool``: every member of the subset has the same dynamics (``dyn_class``): what is
        left unknown changes no move's outcome, so the full-information value is the belief's exact
        value and there is nothing left to plan (a single hypothesis is the simplest case)."""
        s = np.asarray(subsets, dtype=np.int64)
        return ((s[..., None] & ~self.class_masks) == 0).any(axis=-1)

    def deciding(self, sub: int) -> np.ndarray:
        """``(H * W,) bool``: the cells whose view alone decides the subset, whichever member is
        true (what the window there shows leaves only members of the true one's ``dyn_class``)."""
        us = np.flatnonzero(self.members(np.array([sub]))[0])
        other = ~self.class_masks[self.dyn_class[us]]  # (k,) the members each must rule out
        return ((sub & self.view_agree[us] & other[:, None]) == 0).all(axis=0)

    def members(self, subsets: np.ndarray) -> np.ndarray:
        """``(..., S) bool``: which hypotheses each bitmask holds."""
        return ((np.asarray(subsets, dtype=np.int64)[..., None] >> np.arange(self.n)) & 1).astype(bool)

    def full_info(self, *, tol: float = 1e-9, max_sweeps: int = 100_000) -> np.ndarray:
        """``(S, H * W)`` expected steps to success of each hypothesis known for sure, with the noise.

        Started from the shortest path (a lower bound: the noise only adds steps), with cells from
        which no success is reachable pinned at ``red_cost``, so value iteration climbs only the
        noise's extra steps (tens of sweeps), never one step per sweep to the cap. Cached."""
        if self._full is not None:
            return self._full
        S, H, W = self.cells.shape
        HW = H * W
        c = self.cells
        dist = bfs_distance((c != WALL) & (c != RED) & (c != BLUE), c == BLUE).reshape(S, HW)
        cap, eps = self.red_cost, self.epsilon
        J = np.where(dist < 0, cap, dist).astype(np.float64)
        npos = self.next_pos.reshape(S, 4, HW)
        term = self.is_term.reshape(S, 4, HW)
        tcost = np.broadcast_to(self.term_cost, self.is_term.shape).reshape(S, 4, HW)
        rows = np.arange(S)[:, None, None]
        for _ in range(max_sweeps):
            Q = 1.0 + np.where(term, tcost, J[rows, npos])
            Qx = (1.0 - eps) * Q + eps * Q.mean(axis=1, keepdims=True)
            Jn = np.minimum(Qx.min(axis=1), cap)
            done = float(np.abs(Jn - J).max()) < tol
            J = Jn
            if done:
                break
        self._full = J
        return J

    def consistent(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``(B,)`` bitmask of the hypotheses whose colours match every seen cell of ``image (B, 3, H, W)``."""
        seen = np.asarray(mask).astype(bool)
        # Compare colours directly (palette colours are >= 0.5 apart in some channel, so 0.25 is a
        # safe threshold); this is several times cheaper than decoding every cell to a code.
        img = np.asarray(image, dtype=np.float32)
        off = (np.abs(img[:, None] - self.rgb[None]) > 0.25).any(axis=2)  # (B, S, H, W)
        mismatch = (off & seen[:, None]).any(axis=(2, 3))  # (B, S)
        return ((~mismatch) * self.bits).sum(axis=1) & self.universe

    def consistent_new(self, image: np.ndarray, mask: np.ndarray, checked: np.ndarray) -> np.ndarray:
        """``consistent`` over the cells of ``mask`` not in ``checked (B, H, W) bool`` only (all of
        the ``universe`` where there are none). The seen map only grows and a seen cell keeps its
        colour, so a belief intersected with this at every step equals one intersected with
        ``consistent`` (the same colour test, cell by cell), at the cost of the newly seen cells only
        (``consistent`` on every seen cell took 80% of ``bayes``'s step time at 112 x 112)."""
        b, r, c = np.nonzero(np.asarray(mask).astype(bool) & ~checked)
        img = np.asarray(image, dtype=np.float32)
        off = (np.abs(img[b, :, r, c][:, None, :] - self.rgb[:, :, r, c].transpose(2, 0, 1)) > 0.25).any(axis=2)
        hit, hyp = np.nonzero(off)  # (new cell, hypothesis) pairs that disagree
        mismatch = np.zeros((len(img), self.n), dtype=bool)
        mismatch[b[hit], hyp] = True
        return ((~mismatch) * self.bits).sum(axis=1) & self.universe

    def bump_consistent(self, last_pos: np.ndarray, last_action: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """``(B,)`` bitmask of the hypotheses predicting the bump (or move) seen after ``last_action``."""
        bumped = (np.asarray(pos) == np.asarray(last_pos)).all(axis=1)
        pred = self.bump[:, last_action, last_pos[:, 0], last_pos[:, 1]].T  # (B, S)
        return ((pred == bumped[:, None]) * self.bits).sum(axis=1)



class SubsetIndex:
    """Bitmask -> dense id, grown as subsets are found (sorted array + searchsorted: vectorised)."""

    def __init__(self) -> None:
        self.sorted = np.zeros(0, dtype=np.int64)
        self.ids = np.zeros(0, dtype=np.int64)
        self.masks = np.zeros(0, dtype=np.int64)  # id -> bitmask

    def __len__(self) -> int:
        return len(self.masks)

    def find(self, masks: np.ndarray) -> np.ndarray:
        """Ids of ``masks`` (-1 where unknown)."""
        m = np.asarray(masks, dtype=np.int64)
        if not len(self.sorted):
            return np.full(m.shape, -1, dtype=np.int64)
        i = np.minimum(np.searchsorted(self.sorted, m), len(self.sorted) - 1)
        return np.where(self.sorted[i] == m, self.ids[i], -1)

    def add(self, masks: np.ndarray) -> np.ndarray:
        """Ids of ``masks``, new ones appended in order of first appearance."""
        uniq, inv = np.unique(np.asarray(masks, dtype=np.int64), return_inverse=True)
        got = self.find(uniq)
        new = uniq[got < 0]
        if new.size:
            got[got < 0] = np.arange(len(self.masks), len(self.masks) + new.size)
            self.masks = np.concatenate([self.masks, new])
            order = np.argsort(self.masks, kind="stable")
            self.sorted, self.ids = self.masks[order], order.astype(np.int64)
        return got[np.asarray(inv).reshape(-1)].reshape(np.shape(masks))


P = TypeVar("P", bound="Planner")


class Planner:
    """A planner over one :class:`BeliefModel` (``model``): the queries the belief agents make.

    Subclasses take ``model`` and their own options; :meth:`over` builds the model from raw
    hypotheses first. The belief bookkeeping (``universe``, ``consistent_new``, ``bump_consistent``)
    is the model's, the same whichever planner acts on it."""

    kind: ClassVar[str] = ""

    def __init__(self, model: BeliefModel) -> None:
        self.model = model

    @classmethod
    def over(
        cls: type[P],
        cells: np.ndarray,
        prior: np.ndarray,
        offsets: np.ndarray,
        origin: tuple[int, int],
        *,
        epsilon: float,
        red_cost: float = 1000.0,
        max_hypotheses: int | None = None,
        merge: bool = True,
        **options: Any,
    ) -> P:
        """The planner over the hypotheses ``cells (S, H, W)`` with ``prior (S,)`` (``BeliefModel``'s
        arguments), with this planner's ``options``."""
        model = BeliefModel(cells, prior, offsets, origin, epsilon=epsilon, red_cost=red_cost,
                            max_hypotheses=max_hypotheses, merge=merge)
        return cls(model, **options)

    # the model's, for the agents
    @property
    def universe(self) -> int:
        return self.model.universe

    @property
    def red_cost(self) -> float:
        return self.model.red_cost

    @property
    def cells(self) -> np.ndarray:
        return self.model.cells

    @property
    def prior(self) -> np.ndarray:
        return self.model.prior

    @property
    def index(self) -> np.ndarray:
        return self.model.index

    @property
    def init_masks(self) -> dict[int, int]:
        return self.model.init_masks

    def consistent(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return self.model.consistent(image, mask)

    def consistent_new(self, image: np.ndarray, mask: np.ndarray, checked: np.ndarray) -> np.ndarray:
        return self.model.consistent_new(image, mask, checked)

    def bump_consistent(self, last_pos: np.ndarray, last_action: np.ndarray, pos: np.ndarray) -> np.ndarray:
        return self.model.bump_consistent(last_pos, last_action, pos)

    def nbytes(self) -> int:
        """Bytes of the planner's arrays and its model's (what a cache entry of it holds)."""
        return sum(v.nbytes for o in (self, self.model) for v in vars(o).values() if isinstance(v, np.ndarray))


__all__ = ["HARD_MAX_HYPOTHESES", "BeliefModel", "Planner", "SubsetIndex", "merge_duplicates", "success_reachable"]
