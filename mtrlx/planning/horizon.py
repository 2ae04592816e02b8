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

``bfs_distance`` is the breadth-first distance on the 4-connected grid, vectorised over a batch of
maps (one boolean dilation per distance ring, never a per-cell loop); ``mtrl-bayes``'s frontier
step and the belief planners' admissible bound use it too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.worlds.cells import BLUE, RED, WALL

#: The paper's sweeps (kept here so that this module needs nothing of ``valueiter``).
PAPER_ITERS = 40
UNREACHED = -1


def _grow(m: np.ndarray) -> np.ndarray:
    """The 4-neighbourhood of ``m (..., H, W)`` (the cells themselves excluded)."""
    g = np.zeros_like(m)
    g[..., 1:, :] |= m[..., :-1, :]
    g[..., :-1, :] |= m[..., 1:, :]
    g[..., :, 1:] |= m[..., :, :-1]
    g[..., :, :-1] |= m[..., :, 1:]
    return g


def bfs_distance(passable: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """``(..., H, W) int64`` steps from the nearest source through passable cells (``UNREACHED``
    where none leads). A source is at 0 whatever it is; a non-passable cell gets the distance at
    which it is first *entered* but is never expanded (a goal ends the walk, a wall is not entered:
    pass ``passable`` accordingly). One dilation per ring, vectorised over the leading axes."""
    return bfs_distance_near(passable, sources)[0]


def bfs_distance_near(
    passable: np.ndarray, sources: np.ndarray, near: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``bfs_distance`` grown only as far as the cells ``near (B, 2)`` (row, col; one per map of a
    ``(B, H, W)`` batch) need: it stops once every such cell and its four neighbours have their
    distance. Returns ``(dist, radius (B,))``: every value ``<= radius`` is exact, a cell farther
    away reads ``UNREACHED``; ``radius`` is ``iinfo.max`` where the growth ran out (the field is
    complete). A walker that reads only its cell and neighbours may reuse the field while its
    cell's distance stays ``< radius``. Without ``near``, the complete field, as ``bfs_distance``.

    Why: a walker aims at the nearest target, which is usually a few rings away, while the full
    field of a 112 x 112 map takes hundreds of rings."""
    passable = np.asarray(passable, dtype=bool)
    front = np.asarray(sources, dtype=bool).copy()
    expand = passable | front  # a source is expanded whatever it is
    dist = np.where(front, 0, UNREACHED).astype(np.int64)
    reached = front.copy()
    full = np.iinfo(np.int64).max
    if near is not None:
        if dist.ndim != 3 or np.shape(near) != (dist.shape[0], 2):
            raise MtrlxError(f"near must be (B, 2) for maps (B, H, W), got {np.shape(near)} for {dist.shape}")
        rows = np.arange(dist.shape[0])
        nr, nc = np.asarray(near)[:, 0], np.asarray(near)[:, 1]
    d = 0
    while front.any():
        if near is not None:
            here = dist[rows, nr, nc]
            wait = (here == UNREACHED) | (here >= d)  # the cell or a neighbour not settled yet
            wait[wait] = front[wait].any((1, 2))  # ... and more to come
            if not wait.any():
                return dist, np.where(front.any((1, 2)), d, full)
        d += 1
        front = _grow(front & expand) & ~reached
        dist[front] = d
        reached |= front
    return dist, np.full(dist.shape[:1] if dist.ndim else (), full, dtype=np.int64)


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
