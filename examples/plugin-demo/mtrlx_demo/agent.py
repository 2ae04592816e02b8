"""``demo-frontier``: value iteration on the seen map, every unseen cell worth a fixed pseudo-reward.

A model-free agent, to show the agent contract (``mtrlx.agents.base``): options with defaults and
checks (they become CSV columns), ``plan`` returning a Q table ``(n, 4, H, W)`` for the episodes
being replanned; ``PlanningAgent`` does the epsilon-greedy acting and the replanning every
``persist`` steps. Unlike ``strl`` the pseudo-reward does not decay.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from mtrlx.agents.base import Info, Obs, PlanningAgent, non_negative
from mtrlx.planning.valueiter import GAMMA, ITERS, aggregate_q, mdp_from_cells, with_bonus
from mtrlx.worlds.cells import EMPTY, rgb_to_cells


class FrontierAgent(PlanningAgent):
    """Demo plugin agent: plans on the seen map; each unseen cell pays `frontier` once, on entering."""

    name: ClassVar[str] = "demo-frontier"
    defaults: ClassVar[dict[str, Any]] = {**PlanningAgent.defaults, "persist": 1, "frontier": 0.1, "iters": ITERS}
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {**PlanningAgent.checks, "frontier": non_negative}

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        seen = obs["mask"].astype(bool)
        cells = np.where(seen, rgb_to_cells(obs["image"]), EMPTY)
        bonus = np.full(seen.shape, self._options["frontier"], dtype=np.float32)
        mdp = with_bonus(mdp_from_cells(cells[:, None]), bonus[:, None], combine="max", terminal=True,
                         where=~seen[:, None])
        return aggregate_q(*mdp, gamma=GAMMA, iters=self._options["iters"])
