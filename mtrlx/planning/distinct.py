"""Exact deduplication of a batch of arrays: which of N maps are byte-for-byte the same.

The model agents plan on K maps per episode sampled from a posterior with ``2^n_hidden`` distinct
decoded maps (Algorithm 1), so after the seen cells are overlaid most of the B x K maps repeat one
another (at most 2 distinct per episode on BW-E / BW-H). Every per-map computation that is a pure
function of the map's bytes (nearest palette colour, value iteration, Q tables) can run once per
distinct map and be gathered back; the gathered result is bit-identical to computing every copy.

``distinct(*arrays)`` compares the maps by their bytes (so ``-0.0`` and ``0.0`` count as different
maps, which only costs a missed saving, never a wrong answer): a 64-bit multiplicative hash per map
picks candidate groups, then every map is compared in full with its group's representative; if any
comparison fails (a hash collision) the exact sort-based ``np.unique`` over the maps' bytes decides
instead. No Python loop runs over maps.
"""

from __future__ import annotations

import numpy as np

from mtrlx.errors import MtrlxError

#: Odd 64-bit multipliers (one per word position), fixed so that hashing is deterministic.
_MIX = np.uint64(0x9E3779B97F4A7C15)
_mult_cache: dict[int, np.ndarray] = {}


def _multipliers(n: int) -> np.ndarray:
    m = _mult_cache.get(n)
    if m is None:
        m = np.random.default_rng(n).integers(0, 2**63, n, dtype=np.uint64) * np.uint64(2) + np.uint64(1)
        _mult_cache[n] = m
    return m


def _rows(a: np.ndarray, n: int) -> np.ndarray:
    """The bytes of each of the ``n`` maps of ``a`` as ``(n, words)`` unsigned integers."""
    flat = np.ascontiguousarray(a).reshape(n, -1).view(np.uint8)
    nbytes = flat.shape[1]
    for dt in (np.uint64, np.uint32, np.uint16):
        if nbytes % np.dtype(dt).itemsize == 0:
            return flat.view(dt)
    return flat


def distinct(*arrays: np.ndarray, axes: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Group the maps of ``arrays`` (each ``(*lead, ...)`` with the same ``lead``, the first ``axes``
    axes) by exact byte equality across all the arrays together.

    Returns ``(first, inverse)``: ``first`` (U,) int64 is the flat index of one representative of each
    distinct map (in order of first occurrence) and ``inverse`` (N,) int64 maps each flat map to its
    representative's position in ``first``, so ``x.reshape(N, ...)[first][inverse]`` equals ``x``.
    """
    if not arrays:
        raise MtrlxError("distinct needs at least one array")
    lead = arrays[0].shape[:axes]
    if any(a.shape[:axes] != lead for a in arrays):
        raise MtrlxError(f"distinct: arrays must share their first {axes} axes, got {[a.shape for a in arrays]}")
    n = int(np.prod(lead, dtype=np.int64))
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    rows = [_rows(a, n) for a in arrays]
    h = np.zeros(n, dtype=np.uint64)
    with np.errstate(over="ignore"):  # wrap-around is the hash
        for r in rows:
            h = h * _MIX + (r.astype(np.uint64, copy=False) * _multipliers(r.shape[1])).sum(axis=1, dtype=np.uint64)
    _, first, inverse = np.unique(h, return_index=True, return_inverse=True)
    rep = first[inverse]
    if not all(np.array_equal(r[rep], r) for r in rows):  # a collision: decide exactly by the bytes
        packed = np.ascontiguousarray(np.concatenate([r.view(np.uint8) for r in rows], axis=1))
        keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    # Renumber in order of first occurrence so the result does not depend on hash values.
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return first[order].astype(np.int64), rank[inverse.ravel()].astype(np.int64)


def distinct_per_row(maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group the K maps of each of B rows of ``maps (B, K, ...)`` by exact byte equality, row by row.

    Returns ``(kept, slots)``: ``kept (B, D)`` the sample index of each distinct map of the row
    (first occurrences in order; D is the most any row has, shorter rows repeat their first map) and
    ``slots (B, K)`` each sample's position in its row's ``kept``, so that
    ``take_along_axis(maps, kept)[b, slots[b, k]]`` equals ``maps[b, k]``.
    """
    m = np.asarray(maps)
    if m.ndim < 2:
        raise MtrlxError(f"distinct_per_row expects maps of shape (B, K, ...), got {m.shape}")
    B, K = m.shape[:2]
    row_id = np.broadcast_to(np.arange(B, dtype=np.int64)[:, None, None], (B, K, 1))
    first, inverse = distinct(row_id, m, axes=2)  # the row id keeps rows apart
    if first.size == 0:
        return np.zeros((B, 0), dtype=np.int64), np.zeros((B, K), dtype=np.int64)
    # ``first`` is in order of first occurrence, so each row's groups are consecutive.
    row_of = first // K
    counts = np.bincount(row_of, minlength=B)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    local = np.arange(first.size) - start[row_of]
    kept = np.repeat((first[start] % K)[:, None], max(1, int(counts.max())), axis=1)
    kept[row_of, local] = first % K
    slots = (inverse - start[row_of[inverse]]).reshape(B, K)
    return kept, slots


__all__ = ["distinct", "distinct_per_row"]
