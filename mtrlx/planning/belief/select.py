"""Which belief planner plans a hypothesis set: ``planner=exact|approx|auto`` (docs/agents.md, "Belief planning at scale").

- ``exact``: the dense solver (:class:`~mtrlx.planning.belief.dense.BeliefPlanner`, every cell of every
  subset) where the subsets that occur are few (``MAX_SUBSETS``), else the reachable-state solver
  (:class:`~mtrlx.planning.belief.reachable.ReachablePlanner`) within the memory limit; past that, the
  one-line :class:`~mtrlx.planning.belief.reachable.BeliefTooLarge`.
- ``approx``: the online RTDP-Bel search (:class:`~mtrlx.planning.belief.search.SearchPlanner`).
- ``auto`` (default): ``exact`` where it fits, else ``approx``.

The dense solver is tried first because it is what the project's results were made with (the same
values to the last bit, so the paper worlds' ``bayes`` episodes are unchanged); both exact solvers
agree to the convergence tolerance where both run. The hypothesis model is built once and handed to
each planner tried (a fallback does not rebuild the dynamics).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.planning.belief.dense import BeliefPlanner, TooManySubsets
from mtrlx.planning.belief.model import BeliefModel
from mtrlx.planning.belief.reachable import BeliefTooLarge, ReachablePlanner
from mtrlx.planning.belief.search import DEFAULT_BUDGET, SearchPlanner

PLANNERS = ("auto", "exact", "approx")


class BeliefPlanning(Protocol):
    """What the belief agents use of any of the three planners."""

    kind: str
    universe: int
    red_cost: float

    def q_table(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray: ...
    def values(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray: ...
    def hopeless_at(self, beliefs: np.ndarray, pos: np.ndarray) -> np.ndarray: ...
    def consistent(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray: ...
    def bump_consistent(self, last_pos: np.ndarray, last_action: np.ndarray, pos: np.ndarray) -> np.ndarray: ...
    def expected_steps(self) -> float: ...
    def describe(self) -> str: ...


def make_belief_planner(
    cells: np.ndarray,
    prior: np.ndarray,
    offsets: np.ndarray,
    origin: tuple[int, int],
    *,
    planner: str = "auto",
    epsilon: float,
    red_cost: float = 1000.0,
    tol: float = 1e-7,
    max_sweeps: int = 20_000,
    budget: int = DEFAULT_BUDGET,
    seed: int = 0,
    **kwargs: Any,
) -> Any:
    """The planner ``planner`` asks for (module docstring); a bad name is a one-line ``MtrlxError``."""
    if planner not in PLANNERS:
        raise MtrlxError(f"planner must be one of {', '.join(PLANNERS)}, got {planner!r}")
    model = BeliefModel(cells, prior, offsets, origin, epsilon=epsilon, red_cost=red_cost, **kwargs)
    if planner != "approx":
        try:
            return BeliefPlanner(model, tol=tol, max_sweeps=max_sweeps)
        except TooManySubsets:
            pass
        try:
            return ReachablePlanner(model, tol=tol, max_sweeps=max_sweeps)
        except BeliefTooLarge:
            if planner == "exact":
                raise
    return SearchPlanner(model, budget=budget, seed=seed)


__all__ = ["PLANNERS", "BeliefPlanning", "make_belief_planner"]
