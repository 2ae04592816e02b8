"""The state count's exact bounds (``mtrlx.models.conflicts``): a clique of conflicting samples
bounds the count from below, a colouring's templates explain every sample. On the hand-made code
worlds the classification EM alone missed states that the data show (docs/robustness.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mtrlx.data.collect import collect
from mtrlx.models import conflicts
from mtrlx.models.state_count import count_states
from mtrlx.models.state_maps import informative_mask
from mtrlx.worlds.world import World, load_world

WORLDS = Path(__file__).parent / "worlds"


def _views(maps: np.ndarray, n: int, p: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    which = rng.integers(0, len(maps), n)
    return maps[which], rng.random((n, maps.shape[1])) < p, which


def test_bounds_meet_on_partial_views_of_three_maps() -> None:
    maps = np.array([[1, 2, 3, 3, 0, 0], [2, 3, 1, 3, 0, 4], [3, 1, 2, 0, 4, 0]])
    o, s, _ = _views(maps, 300, 0.4, 0)
    lower, temps = conflicts.exact_bounds(o, s)
    assert lower == len(temps) == 3
    # Every sample agrees with some template on every cell it saw (a template's -1: unseen by its class).
    fit = (((o[:, None] != temps[None]) & (temps[None] >= 0) & s[:, None]).sum(2) == 0).any(1)
    assert fit.all()


def test_maximal_views_cover_every_sample() -> None:
    maps = np.array([[1, 2, 3, 4], [2, 1, 4, 3]])
    o, s, _ = _views(maps, 200, 0.5, 1)
    keep, cover, conf = conflicts.maximal_views(o, s)
    assert conf.shape == (keep.size, keep.size) and not conf.diagonal().any()
    # A sample's cover saw every cell it saw, in the same colour.
    assert (~s | (s[cover] & (o[cover] == o))).all()
    assert set(cover.tolist()) <= set(keep.tolist())


def test_clique_is_a_proof() -> None:
    conf = np.zeros((5, 5), dtype=bool)
    for i, j in ((0, 1), (1, 2), (0, 2), (3, 4)):
        conf[i, j] = conf[j, i] = True
    clique = conflicts.largest_clique(conf)
    assert sorted(clique.tolist()) == [0, 1, 2]
    col = conflicts.colouring(conf)
    assert col.max() + 1 == 3 and not (conf & (col[:, None] == col[None])).any()


@pytest.mark.parametrize("name, seed, states", [
    ("code8-skew", 0, 8),  # used to find 7: the 0.05 map's 19 samples were taken for the noise allowance
    ("code8-skew", 1, 8),
    ("code16", 0, 16),  # used to find 12: the EM left 67 samples contradicted at 14 templates
])
def test_every_state_of_the_code_worlds_is_found(name: str, seed: int, states: int) -> None:
    ds = collect(load_world(WORLDS / name), 2000, seed)
    found = count_states(ds, informative_mask(ds.images, ds.masks))
    assert found.n_states == states
    assert found.lower_bound == states  # the clique proves no fewer maps explain the data


def test_an_exact_pick_never_consults_the_graph() -> None:
    # Where the EM's pick explains every sample (BW-E), the count is the EM's, as before.
    from mtrlx.env import resolve_world

    ds = collect(resolve_world("bw-e"), 2000, 0)
    found = count_states(ds, informative_mask(ds.images, ds.masks))
    assert found.n_states == 2 and found.start == "greedy" and found.lower_bound == 1
    assert found.contradicted[-1] == 0


def code_world(bits: int) -> World:
    """A hand-made world of ``2^bits`` maps (no generator makes it): an open 13 x 13 room, a row of
    ``bits`` marker cells across the top (green 0, yellow 1), the blue goal in the bottom-left corner
    on even codes and the bottom-right on odd ones, red in the other."""
    from mtrlx.worlds.cells import BLUE, EMPTY, GREEN, RED, START, YELLOW

    n = 2 ** bits
    maps = np.full((n, 13, 13), EMPTY, dtype=np.int8)
    for k in range(n):
        for b in range(bits):
            maps[k, 0, 2 + 2 * b] = YELLOW if k >> b & 1 else GREEN
        maps[k, 12, 0], maps[k, 12, 12] = (RED, BLUE) if k & 1 else (BLUE, RED)
        maps[k, 6, 6] = START
    return World(name=f"code{n}-room", variants=maps, variant_names=tuple(f"c{k:03d}" for k in range(n)),
                 weights=np.full(n, 1.0 / n), start=(6, 6), max_steps=120)


def test_a_family_of_many_maps_is_counted_by_the_graph_alone() -> None:
    # 32 maps: a clique proves >= 24, so the colouring stands without the EM search (which fits every
    # count from 1 on the way: hours at 56 maps)
    ds = collect(code_world(5), 3000, 0)
    found = count_states(ds, informative_mask(ds.images, ds.masks))
    assert found.start == "colouring" and found.lower_bound == 32
    assert found.n_states == 32 and found.contradicted[-1] == 0
    # the templates are the 32 true maps, cell by cell, on the 7 cells that vary (5 markers, 2 goals)
    w = code_world(5)
    var = found.maps[0] >= 0
    assert var.sum() == 7
    truth = {tuple(w.cells(k)[var].tolist()) for k in range(32)}
    assert {tuple(m[var].tolist()) for m in found.maps} == truth
