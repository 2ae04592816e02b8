"""The exact Bayes-optimal reference agent over the world's own variant files (``bayes``).

Belief. The posterior over variants given everything seen is the prior restricted to the variants
consistent with every seen cell, so a belief is a *subset* S of variants. Variants in S agree on every
seen cell, and a step reveals only the window at the new position (plus, in a world whose view does
not cover the neighbours, whether the move bumped), so the next belief for true variant u is
``S & agree(u, p, a)``: the variants showing the same thing as u after action a from p. The belief
dynamics therefore depend only on (subset, position, action), and the planning state is
(position, subset) with the subsets enumerated from the start window's partition (at most 2**V).

Objective. Minimise the expected number of steps to success: cost 1 per step, entering blue ends it,
entering red costs ``red_cost`` (default 1000, far above any path, so red is never chosen while
success is reachable; it still happens under epsilon noise), and no state is worse than ``red_cost``
(giving up). The step limit is not modelled (the optimum is far inside it on the paper's worlds).

Planned with the noise. The agent acts epsilon-greedily like every other agent, so the Bellman backup
is over the *executed* action: with probability epsilon a uniformly random one of the 4 (bumps
included). Its expected length is then the floor for any agent under the same epsilon and view.
Values are solved to convergence once at construction (a few hundred vectorised sweeps over
(subset, variant, action, cell)); acting is a table look-up, so ``persist`` defaults to 1.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..env import MOVES
from ..errors import MtrlxError
from ..world import BLUE, RED, WALL, World, cells_to_rgb
from .base import Info, Obs, PlanningAgent, non_negative

MAX_VARIANTS = 8
_BORDER = -1


class BayesAgent(PlanningAgent):
    """Exact Bayes-optimal agent over the world's variant files, planned with the epsilon noise."""

    name: ClassVar[str] = "bayes"
    defaults: ClassVar[dict[str, Any]] = {**PlanningAgent.defaults, "persist": 1, "red_cost": 1000.0}
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {**PlanningAgent.checks, "red_cost": non_negative}

    def __init__(
        self,
        world: World | str,
        *,
        runs: Path = Path("runs"),
        seed: int = 0,
        tol: float = 1e-7,
        max_sweeps: int = 20_000,
        **options: Any,
    ) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        w = self.world
        if w.n_variants > MAX_VARIANTS:
            raise MtrlxError(f"agent bayes handles at most {MAX_VARIANTS} variants; world {w.name} has {w.n_variants}")
        self.cells = np.stack([w.cells(v) for v in range(w.n_variants)]).astype(np.int64)  # (V, H, W)
        self.prior = np.asarray(w.weights, dtype=np.float64)
        self._rgb = cells_to_rgb(self.cells).astype(np.float32)  # (V, 3, H, W), start as empty
        self._build_dynamics()
        self._enumerate_beliefs()
        self._solve(tol=tol, max_sweeps=max_sweeps)

    # -------------------------------------------------------------- model
    def _build_dynamics(self) -> None:
        V, H, W = self.cells.shape
        c = self.cells
        # content of the target cell of each action, the border coded _BORDER: (V, 4, H, W)
        pad = np.full((V, H + 2, W + 2), _BORDER, dtype=np.int64)
        pad[:, 1:-1, 1:-1] = c
        tgt = np.stack([pad[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in MOVES], axis=1)
        bump = (tgt == _BORDER) | (tgt == WALL)
        term = (tgt == RED) | (tgt == BLUE)
        rr, cc = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
        tr = rr[None] + MOVES[:, 0, None, None]  # (4, H, W)
        tc = cc[None] + MOVES[:, 1, None, None]
        moved_pos = np.clip(tr, 0, H - 1) * W + np.clip(tc, 0, W - 1)
        stay_pos = np.broadcast_to(rr * W + cc, (4, H, W))
        self.next_pos = np.where(bump, stay_pos[None], moved_pos[None])  # (V, 4, H, W) flat index
        self.term_cost = np.where(tgt == BLUE, 0.0, float(self._options["red_cost"]))  # used where term
        self.is_term = term & ~bump
        self.bump = bump
        # win_diff[u, u2, r, c]: u and u2 differ somewhere in the view window centred at (r, c)
        diff = c[:, None] != c[None, :]  # (V, V, H, W)
        win_diff = np.zeros_like(diff)
        dpad = np.zeros((V, V, H + 2 * H, W + 2 * W), dtype=bool)  # generous padding for any view size
        dpad[..., H : 2 * H, W : 2 * W] = diff
        for dr, dc in self.world.offsets:  # one shifted OR per window offset, not per cell
            if abs(dr) < H and abs(dc) < W:
                win_diff |= dpad[..., H + dr : 2 * H + dr, W + dc : 2 * W + dc]
        self.win_diff = win_diff
        # agree[u, u2, a, p]: after action a from p, u2 shows exactly what u shows
        same_target = tgt[:, None] == tgt[None, :]  # (V, V, 4, H, W)
        npos_r, npos_c = self.next_pos // W, self.next_pos % W  # (V, 4, H, W)
        win_at_next = win_diff[np.arange(V)[:, None, None, None, None], np.arange(V)[None, :, None, None, None],
                               npos_r[:, None], npos_c[:, None]]  # (V, V, 4, H, W), u's next position
        agree = same_target & (term[:, None] | ~win_at_next)
        bits = (1 << np.arange(V, dtype=np.int64))[None, :, None, None, None]
        self.agree_mask = (agree * bits).sum(axis=1)  # (V, 4, H, W) bitmask over u2
        self.universe = int(sum(1 << u for u in range(V) if self.prior[u] > 0))
        sr, sc = self.world.start
        start_agree = ~win_diff[:, :, sr, sc]  # (V, V)
        self.init_masks = {
            u: int(sum(1 << u2 for u2 in range(V) if start_agree[u, u2])) & self.universe
            for u in range(V)
            if self.prior[u] > 0
        }

    def _enumerate_beliefs(self) -> None:
        V = self.cells.shape[0]
        order: list[int] = []
        index: dict[int, int] = {}
        todo = sorted(set(self.init_masks.values()))
        while todo:
            s = todo.pop()
            if s in index:
                continue
            index[s] = len(order)
            order.append(s)
            for u in range(V):
                if s >> u & 1:
                    for n in np.unique(s & self.agree_mask[u]).tolist():
                        if n not in index:
                            todo.append(int(n))
        self.subsets = np.array(order, dtype=np.int64)
        self.subset_index = np.full(1 << V, -1, dtype=np.int64)
        self.subset_index[self.subsets] = np.arange(len(order))

    def _solve(self, *, tol: float, max_sweeps: int) -> None:
        V, H, W = self.cells.shape
        S = len(self.subsets)
        eps = float(self._options["epsilon"])
        cap = float(self._options["red_cost"])
        member = (self.subsets[:, None] >> np.arange(V)[None, :]) & 1  # (S, V)
        wS = member * self.prior[None, :]
        tot = wS.sum(1, keepdims=True)
        wnorm = np.divide(wS, tot, out=np.zeros_like(wS), where=tot > 0)  # posterior of u given S
        nxt = self.subsets[:, None, None, None, None] & self.agree_mask[None]  # (S, V, 4, H, W)
        nxt_idx = self.subset_index[nxt]
        nxt_idx = np.where(member[:, :, None, None, None] > 0, nxt_idx, 0)  # non-members carry weight 0
        if (nxt_idx < 0).any():  # pragma: no cover - enumeration is closed by construction
            raise AssertionError("belief enumeration is not closed")
        flat_idx = (nxt_idx * (H * W) + self.next_pos[None]).reshape(S, V, 4, H * W)
        term = self.is_term.reshape(1, V, 4, H * W)  # the same for every subset: broadcast, not copied
        tcost = self.term_cost.reshape(1, V, 4, H * W)
        wn = wnorm[:, :, None, None]
        # Cells no member lets the agent stand on (goals, walls) are never a continuation of a
        # reachable state; pinning them at the cap keeps them from creeping up one per sweep.
        cell = self.cells.reshape(V, H * W)
        blocked = (cell == RED) | (cell == BLUE) | (cell == WALL)  # (V, HW)
        pinned = ((member[:, :, None] > 0) & blocked[None]).any(axis=1).reshape(-1)  # (S*HW,)
        J = np.where(pinned, cap, 0.0)
        Q = np.zeros((S, 4, H * W))
        self.sweeps = 0
        while self.sweeps < max_sweeps:
            self.sweeps += 1
            cont = np.where(term, tcost, J[flat_idx])
            Q = 1.0 + (wn * cont).sum(axis=1)  # (S, 4, HW): expected cost of *executing* each action
            Qx = (1.0 - eps) * Q + eps * Q.mean(axis=1, keepdims=True)  # intended action under noise
            Jn = np.where(pinned, cap, np.minimum(Qx.min(axis=1), cap).reshape(-1))
            delta = float(np.abs(Jn - J).max())
            J = Jn
            if delta < tol:
                break
        self.J = J.reshape(S, H, W)
        self.Q = ((1.0 - eps) * Q + eps * Q.mean(axis=1, keepdims=True)).reshape(S, 4, H, W)

    # -------------------------------------------------------------- queries
    def expected_steps(self) -> float:
        """Expected episode length from the start (ignoring the step limit), prior-weighted."""
        sr, sc = self.world.start
        tot = 0.0
        for u, m in self.init_masks.items():
            tot += self.prior[u] * self.J[self.subset_index[m], sr, sc]
        return float(tot / sum(self.prior[u] for u in self.init_masks))

    def belief_of(self, obs: Obs) -> np.ndarray:
        """``(B,)`` bitmask of the variants consistent with every seen cell."""
        seen = obs["mask"].astype(bool)
        # Compare colours directly (palette colours are >= 0.5 apart in some channel, so 0.25 is a
        # safe threshold); this is several times cheaper than decoding every cell to a code.
        img = np.asarray(obs["image"], dtype=np.float32)
        off = (np.abs(img[:, None] - self._rgb[None]) > 0.25).any(axis=2)  # (B, V, H, W)
        mismatch = (off & seen[:, None]).any(axis=(2, 3))  # (B, V)
        bits = 1 << np.arange(self.cells.shape[0], dtype=np.int64)
        return ((~mismatch) * bits).sum(axis=1) & self.universe

    # -------------------------------------------------------------- acting
    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        self.belief = np.full(batch_size, self.universe, dtype=np.int64)
        self._last_pos: np.ndarray | None = None
        self._last_action = np.zeros(batch_size, dtype=np.int64)

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        pos = np.array(obs["position"], dtype=np.int64)  # a copy: the env may reuse its buffer
        belief = self.belief & self.belief_of(obs)
        if self._last_pos is not None:
            # a bump (or not) is evidence too where the view does not show the neighbours
            bumped = (pos == self._last_pos).all(axis=1)
            pred = self.bump[:, self._last_action, self._last_pos[:, 0], self._last_pos[:, 1]].T  # (B, V)
            bits = 1 << np.arange(self.cells.shape[0], dtype=np.int64)
            belief &= ((pred == bumped[:, None]) * bits).sum(axis=1)
        active = np.asarray(active, dtype=bool)
        self.belief = np.where(active, belief, self.belief)
        actions = super().act(obs, info, active)
        self._last_pos = pos
        self._last_action = actions
        return actions

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        s = self.subset_index[self.belief[idx]]
        if (s < 0).any():
            raise MtrlxError("bayes: observation inconsistent with every variant of the world (wrong world?)")
        return -self.Q[s].astype(np.float32)  # higher is better for the shared epsilon-greedy
