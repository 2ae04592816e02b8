"""Exact bounds on the number of maps, from the samples' conflicts (the state count's second search).

On the variable cells a seen cell shows its true colour (``state_count``'s premise), so two samples
of one map never disagree on a cell both saw. Call two samples *in conflict* when they do: they
cannot share a map. A set of samples with no conflict among them can: partial views that agree
pairwise agree jointly (every cell one of them saw has the one colour all of them that saw it saw),
so one template, the union of their views, explains them all. Hence

- a *colouring* of the conflict graph with ``C`` colours is ``C`` templates that explain every
  sample (an upper bound on the fewest maps, with the templates), and
- a *clique*, ``L`` samples in conflict pairwise, proves that no fewer than ``L`` maps explain the
  data (a lower bound, whatever the search).

Why this exists beside the classification EM: the EM's local optima. Measured on the hand-made
``tests/worlds/code16`` (16 maps, four marker bits and 16 goal blocks; seed 0, 2000 random walks)
the 16 true maps explain every sample, yet the EM from its three starts still left 67 samples
contradicted at 14 templates and the count stopped at 12; and on ``code8-skew`` (weights 0.30 ...
0.05) 18-19 samples of the 0.05 map, all explained by an eighth template, were taken for the noise
allowance and the count stopped at 7. Both are a search's failure, not the data's.

Cost: a sample whose view another's contains (and agrees with) adds no conflict of its own, so
only the *maximal* views enter the graph (``maximal_views``); one matrix product over the
(cell, colour) pairs present gives both the conflicts and the containments. Colouring: DSatur
(Brelaz 1979) then iterated greedy passes (Culberson 1992: recolouring in an order that keeps the
classes together never needs more colours, and often fewer); clique: greedy from each of the
highest-degree views.
"""

from __future__ import annotations

import numpy as np

#: Iterated-greedy passes after DSatur (each one O(n^2); stops early once no pass saves a colour
#: for ``PATIENCE`` passes).
PASSES = 60
PATIENCE = 15
#: Greedy clique searches, from the views of highest degree.
CLIQUE_STARTS = 32


def _views(o: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-hot ``(n, P)`` float32 of each sample's seen (cell, colour) pairs, over the pairs that
    occur, and ``(n, K)`` float32 seen flags."""
    code = np.where(s, o, -1)
    pairs = []
    for k in range(code.shape[1]):
        for c in np.unique(code[:, k]):
            if c >= 0:
                pairs.append(code[:, k] == c)
    hot = np.stack(pairs, 1).astype(np.float32) if pairs else np.zeros((len(o), 0), np.float32)
    return hot, s.astype(np.float32)


def maximal_views(o: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(keep, cover, conflict)``: the indices of the samples whose views no other contains
    (identical views kept once), for every sample one kept sample whose view contains its own
    (``cover (n,)``, itself where kept), and the kept samples' conflict matrix ``(m, m)`` bool.
    ``o``, ``s``: ``(n, K)`` codes and seen flags on the variable cells."""
    n = len(o)
    code = np.where(s, o, -1)
    _, first, inv = np.unique(code, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    hot, seen = _views(o[first], s[first])
    agree = hot @ hot.T  # cells both saw in the same colour
    both = seen @ seen.T  # cells both saw
    size = seen.sum(1)
    # u is contained in v when every cell u saw v saw in the same colour (and v saw more: the
    # unique views differ).
    inside = (agree >= size[:, None] - 0.5) & (size[None, :] > size[:, None] + 0.5)
    kept = ~inside.any(1)
    kidx = np.flatnonzero(kept)
    # A contained view's cover: the kept view containing it with the most cells (any one will do;
    # containment is transitive, so a kept one exists).
    cont = inside[:, kidx] * (size[kidx][None, :] + 1.0)
    cover_u = np.where(kept, np.searchsorted(kidx, np.arange(len(first))), cont.argmax(1))
    conflict = (both[np.ix_(kidx, kidx)] - agree[np.ix_(kidx, kidx)]) > 0.5
    keep = first[kidx]
    cover = keep[cover_u[inv]] if n else np.zeros(0, np.int64)
    return keep, cover, conflict


def _dsatur(conf: np.ndarray) -> np.ndarray:
    m = len(conf)
    col = np.full(m, -1, dtype=np.int64)
    deg = conf.sum(1)
    sat = np.zeros((m, m + 1), dtype=bool)  # sat[v, c]: a neighbour of v has colour c
    for _ in range(m):
        free = col < 0
        nsat = sat.sum(1)
        key = np.where(free, nsat * (m + 1) + deg, -1)
        v = int(key.argmax())
        c = int(np.flatnonzero(~sat[v])[0])
        col[v] = c
        sat[conf[v], c] = True
    return col


def _greedy(conf: np.ndarray, order: np.ndarray) -> np.ndarray:
    m = len(conf)
    col = np.full(m, -1, dtype=np.int64)
    for v in order:
        used = np.zeros(m + 1, dtype=bool)
        nb = col[conf[v]]
        used[nb[nb >= 0]] = True
        col[v] = int(np.flatnonzero(~used)[0])
    return col


def colouring(conf: np.ndarray, seed: int = 0) -> np.ndarray:
    """``(m,)`` colours of a proper colouring of ``conf`` with few colours (DSatur, then iterated
    greedy passes with the classes in reverse, largest-first or random order)."""
    m = len(conf)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    col = _dsatur(conf)
    rng = np.random.default_rng(seed)
    best, still = int(col.max()) + 1, 0
    for p in range(PASSES):
        k = int(col.max()) + 1
        size = np.bincount(col, minlength=k)
        if p % 3 == 0:
            rank = -np.arange(k)  # reverse order of the classes
        elif p % 3 == 1:
            rank = size  # largest first
        else:
            rank = -rng.permutation(k)
        classes = np.argsort(-rank, kind="stable")
        order = np.concatenate([np.flatnonzero(col == c) for c in classes])
        col = _greedy(conf, order)
        now = int(col.max()) + 1
        still = 0 if now < best else still + 1
        best = min(best, now)
        if still >= PATIENCE:
            break
    return col


def largest_clique(conf: np.ndarray) -> np.ndarray:
    """Indices of samples in conflict pairwise (a greedy clique; the largest of ``CLIQUE_STARTS``
    searches, each from one of the views of highest degree)."""
    m = len(conf)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    deg = conf.sum(1)
    best: list[int] = []
    for v in np.argsort(-deg, kind="stable")[:CLIQUE_STARTS]:
        clique = [int(v)]
        cand = conf[v].copy()
        while cand.any():
            # The candidate with the most neighbours among the candidates keeps the most room.
            inner = conf[np.ix_(cand, cand)].sum(1)
            u = int(np.flatnonzero(cand)[int(inner.argmax())])
            clique.append(u)
            cand &= conf[u]
        if len(clique) > len(best):
            best = clique
    return np.asarray(best, dtype=np.int64)


def templates_of(o: np.ndarray, s: np.ndarray, classes: np.ndarray, n: int) -> np.ndarray:
    """``(n, K)`` templates: per class, the colour its samples saw on each cell (-1: none saw it)."""
    out = np.full((n, o.shape[1]), -1, dtype=np.int64)
    for c in range(n):
        rows = classes == c
        if rows.any():
            seen = s[rows].any(0)
            # A conflict-free class shows one colour per cell: the largest code seen is that colour.
            out[c, seen] = np.where(s[rows], o[rows], -1).max(0)[seen]
    return out


def exact_bounds(o: np.ndarray, s: np.ndarray, seed: int = 0) -> tuple[int, np.ndarray]:
    """``(lower, templates)``: the size of a clique of conflicting samples (no fewer maps explain
    the data) and a colouring's templates ``(C, K)`` (-1: unseen), which explain every sample."""
    keep, _, conf = maximal_views(o, s)
    col = colouring(conf, seed)
    C = int(col.max()) + 1 if col.size else 1
    lower = max(1, int(largest_clique(conf).size))
    return lower, templates_of(o[keep], s[keep], col, C)


__all__ = ["colouring", "exact_bounds", "largest_clique", "maximal_views", "templates_of"]
