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
   instead of following a plan made before it saw the decisive cell. An earlier prototype measured the stale plan
   as the cause of MTRL-0's failures (it walks into a red goal it can already see).

Between those events the agent replans every ``persist`` steps as MTRL-0 does. A sampled map that
shows no success anywhere (a model fault, measured on some trained seeds) gets a reach-the-frontier
pseudo-reward instead (:meth:`MTRLInfoAgent.with_frontier`), so the agent explores rather than wanders.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from mtrlx.agents.base import Info, Obs, probability
from mtrlx.agents.bonus import maps_to_cells, overlay_seen, sample_disagreement, view_bonus
from mtrlx.agents.mtrl import MTRL0Agent
from mtrlx.planning.valueiter import GAMMA, MDP, aggregate_q, mdp_from_cells, with_bonus
from mtrlx.worlds.world import EMPTY, START


def is_settled(hidden_probs: np.ndarray, tol: float) -> np.ndarray:
    """``(B,)`` bool: every hidden unit's probability is within ``tol`` of 0 or 1.

    For the RBM's independent Bernoulli units that means (almost) every sample would draw the same
    hidden state, hence the same map; for a categorical posterior (the exact test sampler) it means
    the posterior is (almost) one-hot.
    """
    p = np.asarray(hidden_probs, dtype=np.float64).reshape(len(hidden_probs), -1)
    return np.asarray((np.minimum(p, 1.0 - p) <= tol).all(axis=1))


class MTRLInfoAgent(MTRL0Agent):
    """Project's own: sample-disagreement bonus where decisive cells come into view; no stale plans once settled."""

    name: ClassVar[str] = "mtrl-info"
    defaults: ClassVar[dict[str, Any]] = {
        **MTRL0Agent.defaults, "posterior": "likelihood", "alpha": 0.3, "settle": 0.02, "settled_replan": True,
        "frontier": 0.05,
        # the project's own agent plans as far as the world needs (40 on the paper's worlds: the same
        # episodes as the paper's sweeps there)
        "iters": "auto",
    }
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {**MTRL0Agent.checks, "settle": probability}

    def capabilities_needed(self) -> tuple[str, ...]:
        # the settle test reads the model's hidden probabilities; without it the agent needs none
        return ("settle",) if self._options["settled_replan"] else ()

    def with_frontier(self, mdp: MDP, seen: np.ndarray) -> MDP:
        """Samples that promise no success anywhere get a reach-the-frontier pseudo-reward.

        A sampled map with no positive cell gives the planner nothing to go for, so a settled agent
        would wander until it happens to see a goal (measured with VAEs that decoded a variant with no
        blue goal). There the agent falls back to exploring: every unseen cell pays ``frontier`` once,
        on entering (terminal in the planner), as STRL's pseudo-reward does. Samples that show a
        success are left alone, so with a good model this never fires.
        """
        f = self._options["frontier"]
        hopeless = np.asarray(~(mdp.reward > 0).any(axis=(-2, -1)))  # (n, K)
        if f <= 0 or not hopeless.any():
            return mdp
        where = hopeless[..., None, None] & ~seen[:, None]
        return with_bonus(mdp, np.full(where.shape, f, dtype=np.float32), combine="max", terminal=True, where=where)

    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        H, W = self.world.shape
        self.settled = np.zeros(batch_size, dtype=bool)
        #: The map a settled plan was made on, and whether it is current (-1: no settled plan).
        self.plan_cells = np.full((batch_size, H, W), -1, dtype=np.int8)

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
        # A settled plan is only as good as its map: when a newly seen cell contradicts it (a model
        # fault, e.g. a goal of the wrong colour), replan now instead of following it into red.
        surprised = np.zeros_like(self.settled)
        s = np.flatnonzero(active & self.settled & ~newly & (self.plan_cells[:, 0, 0] >= 0))
        if s.size:
            seen = obs["mask"][s].astype(bool)
            codes = maps_to_cells(obs["image"][s])
            codes[codes == START] = EMPTY
            surprised[s] = (seen & (codes != self.plan_cells[s])).any(axis=(1, 2))
        return due | newly | surprised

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
            cells = maps_to_cells(maps)
            cells[cells == START] = EMPTY
            self.plan_cells[idx[s]] = cells[:, 0]
            mdp = self.with_frontier(mdp_from_cells(cells), o["mask"].astype(bool))
            table[s] = aggregate_q(*mdp, gamma=GAMMA, iters=self.iters)
            mean[s] = maps[:, 0]
        if u.size:
            self.plan_cells[idx[u]] = -1
            o = {k: v[u] for k, v in obs.items() if isinstance(v, np.ndarray)}
            maps = self.sample_maps(o)  # (n, K, 3, H, W)
            codes = maps_to_cells(maps)
            seen = o["mask"].astype(bool)
            mdp = self.with_frontier(mdp_from_cells(codes), seen)
            b = view_bonus(sample_disagreement(codes), seen, self.world.offsets, self._options["alpha"])
            # Paid on non-terminal cells only: a goal is never worth entering "to look".
            mdp = with_bonus(mdp, b[:, None], combine="max", where=~mdp.terminal)
            table[u] = aggregate_q(*mdp, gamma=GAMMA, iters=self.iters)
            mean[u] = maps.mean(axis=1)
            bonus[u] = b
        if self.record_trace:
            self._record(idx, mean, bonus)
        return table


__all__ = ["MTRLInfoAgent", "is_settled"]
