"""``mtrl-info``: the project's own exploration signal from the same VAE + RBM posterior.

Two changes to MTRL-alpha, both world-agnostic (nothing here knows where markers or goals are):

1. **Where the K samples disagree, not where the Jacobian is large.** At each replan the K sampled
   maps are compared cell by cell; ``d(q)`` = the fraction of samples off the majority colour at
   unseen cell q (0 where they agree). It is nonzero exactly where looking would tell the sampled
   MDPs apart, so it is an information-gain proxy that vanishes once the posterior has settled (the
   Jacobian does not: it stays large on the marker after it has been seen). The bonus is paid not on
   q itself (often a goal or far away) but on every non-terminal cell p from which q comes into view:
   ``B(p) = alpha * max over the view window of d`` (a dilation by the view offsets), combined as
   ``max(R, B)`` like the paper's default. The agent therefore walks to the nearest spot that *shows*
   a decisive cell, not into it. With ``alpha`` about 0.3 a bonus region is worth more than a goal
   ~30 steps away (``B / (1 - gamma)``), so the agent looks before it commits; more saturates.
2. **No stale plans once the posterior has settled.** At every step one encoder pass gives the RBM's
   hidden probabilities; when each is within ``settle`` of 0 or 1 the posterior has settled on one
   map, and the agent replans at once on that map alone (its MAP estimate, no new sampling, no bonus)
   instead of following a plan made before it saw the decisive cell. SPEC 8 measured the stale plan
   as the cause of MTRL-0's failures (it walks into a red goal it can already see).

Between those events the agent replans every ``persist`` steps as MTRL-0 does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from ..planning import GAMMA, ITERS, aggregate_q, mdp_from_cells, with_bonus
from .base import Info, Obs, probability
from .bonus import maps_to_cells, overlay_seen, sample_disagreement, view_bonus
from .mtrl import MTRL0Agent


def is_settled(hidden_probs: np.ndarray, tol: float) -> np.ndarray:
    """``(B,)`` bool: every hidden unit's probability is within ``tol`` of 0 or 1.

    For the RBM's independent Bernoulli units that means (almost) every sample would draw the same
    hidden state, hence the same map; for a categorical posterior (the exact test sampler) it means
    the posterior is (almost) one-hot.
    """
    p = np.asarray(hidden_probs, dtype=np.float64).reshape(len(hidden_probs), -1)
    return (np.minimum(p, 1.0 - p) <= tol).all(axis=1)


class MTRLInfoAgent(MTRL0Agent):
    """Project's own: sample-disagreement bonus where decisive cells come into view; no stale plans once settled."""

    name: ClassVar[str] = "mtrl-info"
    defaults: ClassVar[dict[str, Any]] = {**MTRL0Agent.defaults, "alpha": 0.3, "settle": 0.02, "settled_replan": True}
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {**MTRL0Agent.checks, "settle": probability}

    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        self.settled = np.zeros(batch_size, dtype=bool)

    # -------------------------------------------------------------- when to replan
    def replan_mask(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        due = super().replan_mask(obs, info, active)
        if not self._options["settled_replan"]:
            return due
        idx = np.flatnonzero(active)
        now = np.zeros_like(self.settled)
        if idx.size:
            probs = self.sampler.hidden_probs(obs["image"][idx], obs["mask"][idx])
            now[idx] = is_settled(probs, self._options["settle"])
        newly = now & ~self.settled
        self.settled = np.where(active, now, self.settled)
        return due | newly

    # -------------------------------------------------------------- planning
    def settled_maps(self, obs: Obs) -> np.ndarray:
        """``(n, 1, 3, H, W)`` the settled posterior's own map, seen cells as observed."""
        est = getattr(self.sampler, "map_estimate", None)
        if est is not None:
            m = est(obs["image"], obs["mask"])[:, None]
        elif hasattr(self.sampler, "state_probs") and hasattr(self.sampler, "state_maps"):
            # PosteriorSampler: the decoded map of the most probable hidden state.
            best = self.sampler.state_probs(obs["image"], obs["mask"]).argmax(axis=1)
            m = self.sampler.state_maps()[best][:, None]
        else:
            # A settled posterior draws the same hidden state whatever the uniforms are, so a fixed
            # generator gives its map without touching the episode's own random stream.
            m = self.sampler.sample(obs["image"], obs["mask"], 1, np.random.default_rng(0))
        return overlay_seen(m, obs["image"], obs["mask"])

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        H, W = self.world.shape
        table = np.empty((len(idx), 4, H, W), dtype=np.float32)
        mean = np.zeros((len(idx), 3, H, W), dtype=np.float32)
        bonus = np.zeros((len(idx), H, W), dtype=np.float32)
        settled = self.settled[idx] if self._options["settled_replan"] else np.zeros(len(idx), dtype=bool)
        s, u = np.flatnonzero(settled), np.flatnonzero(~settled)
        if s.size:
            o = {k: v[s] for k, v in obs.items() if isinstance(v, np.ndarray)}
            maps = self.settled_maps(o)
            table[s] = aggregate_q(*mdp_from_cells(maps_to_cells(maps)), gamma=GAMMA, iters=ITERS)
            mean[s] = maps[:, 0]
        if u.size:
            o = {k: v[u] for k, v in obs.items() if isinstance(v, np.ndarray)}
            maps = self.sample_maps(o)  # (n, K, 3, H, W)
            codes = maps_to_cells(maps)
            mdp = mdp_from_cells(codes)
            seen = o["mask"].astype(bool)
            b = view_bonus(sample_disagreement(codes), seen, self.world.offsets, self._options["alpha"])
            # Paid on non-terminal cells only: a goal is never worth entering "to look".
            mdp = with_bonus(mdp, b[:, None], combine="max", where=~mdp.terminal)
            table[u] = aggregate_q(*mdp, gamma=GAMMA, iters=ITERS)
            mean[u] = maps.mean(axis=1)
            bonus[u] = b
        if self.record_trace:
            self._record(idx, mean, bonus)
        return table


__all__ = ["MTRLInfoAgent", "is_settled"]
