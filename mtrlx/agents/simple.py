"""Reference agents that need no model: ``random`` and ``oracle``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mtrlx.agents.base import Agent, Info, Obs, PlanningAgent, iters_option
from mtrlx.planning.horizon import world_reach
from mtrlx.planning.valueiter import GAMMA, ITERS, mdp_from_cells, q_table, value_iteration
from mtrlx.worlds.world import World


class RandomAgent(Agent):
    """Uniformly random actions (bumps included): the floor any agent should beat."""

    name: ClassVar[str] = "random"
    defaults: ClassVar[dict[str, Any]] = {}

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        return self.rng.integers(0, 4, size=len(active)).astype(np.int64)


class OracleAgent(PlanningAgent):
    """Knows the variant: value iteration on the true map, epsilon-greedy with persistence tau.

    The ceiling for agents using the paper's planner (gamma 0.95, 40 sweeps). The true maps are
    solved once per variant at construction; ``plan`` only looks the variant's table up, so tau has
    no effect on its values (the map never changes) but it is kept for the same CSV columns.
    """

    name: ClassVar[str] = "oracle"
    # iters: value-iteration sweeps (the paper's 40 reach ~40 cells; auto: from the world)
    defaults: ClassVar[dict[str, Any]] = {**PlanningAgent.defaults, "iters": ITERS}
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {**PlanningAgent.checks, "iters": iters_option}

    def __init__(self, world: World | str, *, runs: Path = Path("runs"), seed: int = 0, **options: Any) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        cells = np.stack([self.world.cells(v) for v in range(self.world.n_variants)])
        mdp = mdp_from_cells(cells)
        V = value_iteration(*mdp, gamma=GAMMA, iters=self.iters)
        self._tables = q_table(V, *mdp, gamma=GAMMA)  # (V, 4, H, W)

    def horizon_reach(self) -> int | None:
        # privileged: the oracle knows the variant maps
        return world_reach(self.world)

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        # The only agent allowed to read the variant (privileged information).
        return self._tables[np.asarray(info["variant"], dtype=np.int64)]
