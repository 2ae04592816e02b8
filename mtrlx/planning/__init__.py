"""Planning: value iteration over batches of maps, the exact belief-space planner, action selection.

- :mod:`mtrlx.planning.valueiter`: value iteration and Q-bar over K sampled maps (the paper's planner);
- :mod:`mtrlx.planning.naive`: its per-map references (tests and benchmarks only);
- :mod:`mtrlx.planning.horizon`: grid shortest paths and the sweeps value iteration needs;
- :mod:`mtrlx.planning.belief`: the belief planners over a hypothesis set, one subpackage: the
  hypothesis model every planner shares (:mod:`mtrlx.planning.belief.model`), the dense planner over
  every subset (``dense``), exact planning over the reachable (position, belief) states
  (``reachable``), the approximate online search (``search``) with its bounds (``bounds``), and which
  planner plans a hypothesis set (``select``: ``planner=auto|exact|approx``);
- :mod:`mtrlx.planning.acting`: greedy and epsilon-greedy with random tie-breaking;
- :mod:`mtrlx.planning.distinct`: exact deduplication of batches of maps.

May import: the shared modules, :mod:`mtrlx.worlds`, :mod:`mtrlx.env`.
"""

from __future__ import annotations

from mtrlx.planning.acting import epsilon_greedy, greedy
from mtrlx.planning.valueiter import (
    GAMMA,
    ITERS,
    MDP,
    aggregate_q,
    mdp_from_cells,
    mdp_from_rgb,
    q_at,
    q_table,
    q_values,
    value_iteration,
    with_bonus,
)

__all__ = [
    "GAMMA", "ITERS", "MDP", "aggregate_q", "epsilon_greedy", "greedy", "mdp_from_cells", "mdp_from_rgb",
    "q_at", "q_table", "q_values", "value_iteration", "with_bonus",
]
