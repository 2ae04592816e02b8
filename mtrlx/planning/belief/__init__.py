"""The belief planners: plan over the subsets of a finite hypothesis set consistent with what was seen.

Framework (what every planner shares), after pomdp-py's ``framework/`` vs ``algorithms/`` split:

- :mod:`~mtrlx.planning.belief.model`: :class:`BeliefModel` (the hypotheses, merged, and their
  belief dynamics, the full-information bound, decided beliefs), :class:`Planner` (the base of the
  planners over one model, :meth:`Planner.over` the one constructor from raw hypotheses) and
  :class:`SubsetIndex`.

Algorithms over one model:

- :mod:`~mtrlx.planning.belief.dense`: :class:`BeliefPlanner`, exact over every cell of every subset;
- :mod:`~mtrlx.planning.belief.reachable`: :class:`ReachablePlanner`, exact over the reachable
  (position, subset) states, bounded by memory;
- :mod:`~mtrlx.planning.belief.search`: :class:`SearchPlanner`, the anytime RTDP-Bel search;
- :mod:`~mtrlx.planning.belief.bounds`: its policy (upper) bounds;
- :mod:`~mtrlx.planning.belief.select`: ``planner=auto|exact|approx`` (:func:`make_belief_planner`).

Hypotheses are plain ``(S, H, W)`` cell arrays: nothing here knows whether they come from a world's
variant files or a trained model.
"""

from __future__ import annotations

from mtrlx.planning.belief.dense import MAX_SUBSETS, BeliefPlanner, TooManySubsets
from mtrlx.planning.belief.model import (
    HARD_MAX_HYPOTHESES,
    BeliefModel,
    Planner,
    SubsetIndex,
    merge_duplicates,
    success_reachable,
)
from mtrlx.planning.belief.reachable import BeliefTooLarge, ReachablePlanner, memory_limit_mb
from mtrlx.planning.belief.search import DEFAULT_BUDGET, SearchPlanner
from mtrlx.planning.belief.select import PLANNERS, BeliefPlanning, make_belief_planner

__all__ = [
    "DEFAULT_BUDGET", "HARD_MAX_HYPOTHESES", "MAX_SUBSETS", "PLANNERS", "BeliefModel", "BeliefPlanner",
    "BeliefPlanning", "BeliefTooLarge", "Planner", "ReachablePlanner", "SearchPlanner", "SubsetIndex",
    "TooManySubsets", "make_belief_planner", "memory_limit_mb", "merge_duplicates", "success_reachable",
]
