"""What an agent can ever learn in a grid: cells reachable from the start and cells it can see.

Plain boolean ``(H, W)`` arrays in and out, vectorised (no loop over cells), so that a world of the
largest allowed size is checked in milliseconds whatever its layout: connected components by
hook-and-jump union-find (a few numpy passes, not one per BFS layer, so a long maze costs no more than
an open room), window dilations by prefix sums along each axis.
"""

from __future__ import annotations

import numpy as np


def start_component(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Cells connected to ``start`` through ``free`` cells by 4-neighbour moves (``start`` included)."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    hor = free[:, :-1] & free[:, 1:]
    ver = free[:-1, :] & free[1:, :]
    a = np.concatenate([idx[:, :-1][hor], idx[:-1, :][ver]])
    b = np.concatenate([idx[:, 1:][hor], idx[1:, :][ver]])
    parent = np.arange(h * w)
    while a.size:
        pa, pb = parent[a], parent[b]
        diff = pa != pb
        if not diff.any():
            break
        # Hook the larger root under the smaller one (pa, pb are roots after the jumps below).
        np.minimum.at(parent, np.maximum(pa, pb)[diff], np.minimum(pa, pb)[diff])
        while True:  # pointer jumping until every cell points at its root
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt
        keep = parent[a] != parent[b]  # edges inside one tree are done with
        a, b = a[keep], b[keep]
    root = parent[start[0] * w + start[1]]
    out = (parent == root).reshape(h, w)
    out[start] = True
    return out


def dilate_rect(mask: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """Cells within ``dr`` rows and ``dc`` columns of a ``mask`` cell (a (2dr+1) x (2dc+1) box)."""
    return _dilate_axis(_dilate_axis(mask, dr, 0), dc, 1)


def _dilate_axis(mask: np.ndarray, r: int, axis: int) -> np.ndarray:
    if r <= 0:
        return mask.copy()
    n = mask.shape[axis]
    c = np.cumsum(mask, axis=axis, dtype=np.int64)
    c = np.concatenate([np.zeros_like(np.take(c, [0], axis=axis)), c], axis=axis)
    i = np.arange(n)
    hi = np.take(c, np.minimum(i + r + 1, n), axis=axis)
    lo = np.take(c, np.maximum(i - r, 0), axis=axis)
    return (hi - lo) > 0


def dilate_view(mask: np.ndarray, view_size: int) -> np.ndarray:
    """Cells seen from some ``mask`` cell through the corner-clipped square window of side
    ``view_size`` (the env's view): the union of two boxes, (2r+1) x (2r-1) and (2r-1) x (2r+1)."""
    r = view_size // 2
    if r == 0:
        return mask.copy()
    return dilate_rect(mask, r, r - 1) | dilate_rect(mask, r - 1, r)


def informative_cells(free: np.ndarray, start: tuple[int, int], view_size: int) -> np.ndarray:
    """Cells whose content can change what an agent observes: those seen from a position it can act
    from (the start's component of ``free``, non-wall non-terminal cells), and the 4-neighbours of
    those positions (a wall there is a bump, a terminal ends the episode with its reward).

    Two variants equal on this set of one of them are equal on it for the other (their reachable
    positions coincide), and no action sequence tells them apart."""
    comp = start_component(free, start)
    return dilate_view(comp, view_size) | dilate_rect(comp, 1, 0) | dilate_rect(comp, 0, 1)
