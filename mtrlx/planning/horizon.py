"""Horizons that follow the world: grid shortest paths and the sweeps value iteration needs.

The paper's value iteration runs ``ITERS`` (40) sweeps, and a goal farther than the sweeps from the
agent is worth 0: on a 28 x 28 map that is enough, on a winding corridor or a 112 x 112 map it is
not and the agent wanders until the step limit. ``goal_reach(world)`` is the longest shortest path
from the start to a success cell over the variants (every blue cell the start reaches, the farthest
one): that many sweeps value every goal the agent may need from the start. ``iters=auto`` resolves
to ``max(ITERS, reach)`` where ``reach`` is taken from what the *agent* knows, never from the
variant files (issue 36): a model agent's ``goal_reach`` over its model's hypotheses (the decoded
state maps; with a right model exactly the variants', so the paper's 28 x 28 worlds, reach 40 and
33, keep the paper's 40 sweeps and their episodes), an agent with no model the farthest cell of the
open grid (``grid_reach``: every unseen cell may hold a goal), and only the privileged references
(``oracle``, ``bayes``) ``world_reach``.

``bfs_distance`` (``mtrlx.worlds.distance``, re-exported here) is the breadth-first distance on the
4-connected grid, vectorised over a batch of maps; ``mtrl-bayes``'s frontier step, the belief
planners' admissible bound and the directed collector (``mtrlx.data.directed``) use it too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.worlds.cells import BLUE, RED, WALL
from mtrlx.worlds.distance import UNREACHED, bfs_distance, bfs_distance_near

#: The paper's sweeps (kept here so that this module needs nothing of ``valueiter``).
PAPER_ITERS = 40


def goal_reach(cells: np.ndarray, start: tuple[int, int]) -> int:
    """Longest shortest path from ``start`` to a blue cell it reaches, over the maps ``cells (V, H, W)``
    (walls and red cells block; 0 when no blue cell is reachable)."""
    c = np.asarray(cells)
    src = np.zeros(c.shape, dtype=bool)
    src[:, start[0], start[1]] = True
    dist = bfs_distance((c != WALL) & (c != RED) & (c != BLUE), src)
    hit = dist[(c == BLUE) & (dist >= 0)]
    return int(hit.max()) if hit.size else 0


def world_reach(world: Any) -> int:
    """``goal_reach`` of a world's variant maps. Privileged: only the references that read the
    variant files by contract (``oracle``, ``bayes``) may use it."""
    cells = np.stack([world.cells(v) for v in range(world.n_variants)])
    return goal_reach(cells, world.start)


def grid_reach(shape: tuple[int, int], start: tuple[int, int]) -> int:
    """Steps from ``start`` to the farthest cell of an open ``shape`` grid: the horizon of an agent
    that knows nothing of where the goals are (any unseen cell may be one)."""
    H, W = shape
    return int(max(start[0], H - 1 - start[0]) + max(start[1], W - 1 - start[1]))


def resolve_iters(value: int | str, reach: int | Callable[[], int]) -> int:
    """Sweeps for option ``iters``: an int as given, ``"auto"`` -> ``max(PAPER_ITERS, reach)``, where
    ``reach`` (or the call that gives it, made only for ``auto``) comes from what the agent knows."""
    if value == "auto":
        return max(PAPER_ITERS, int(reach() if callable(reach) else reach))
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 1:
        raise MtrlxError(f"option iters must be a positive integer or auto, got {value!r}")
    return int(value)


def reach_warning(agent: str, iters: int, world_name: str, reach: int) -> str | None:
    """One line when the goals the agent knows of lie beyond ``iters`` sweeps from the start (``reach``,
    from the agent's own maps), else None."""
    if reach <= iters:
        return None
    return (f"warning: {agent} runs {iters} value-iteration sweeps but goals of world {world_name} lie up to "
            f"{reach} steps from the start, beyond their reach; pass --option iters=auto (or iters={reach})")


__all__ = ["PAPER_ITERS", "UNREACHED", "bfs_distance", "bfs_distance_near", "goal_reach", "grid_reach", "reach_warning", "resolve_iters", "world_reach"]
