"""Breadth-first distances on the 4-connected grid, vectorised over a batch of maps.

Grid geometry, below every layer that walks: the directed collector (``mtrlx.data.directed``), the
horizons of ``iters=auto`` and the belief planners' bounds (``mtrlx.planning.horizon`` re-exports
these names). One boolean dilation per distance ring, never a per-cell loop.
"""

from __future__ import annotations

import numpy as np

from mtrlx.errors import MtrlxError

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


__all__ = ["UNREACHED", "bfs_distance", "bfs_distance_near"]
