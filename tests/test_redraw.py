"""The re-draw's hypotheses (``mtrlx.agents.redraw``) on hand-made states whose walls differ: a family
of layouts, not one layout with objects that move. ``product`` keeps the goal colouring as uncertain as
the model's prior says whatever walls the view happens to match; ``overlay`` hands it to the state
whose walls match best."""

from __future__ import annotations

import numpy as np
import pytest

from mtrlx.agents.redraw import overlay_hypotheses, product_hypotheses, redraw_hypotheses
from mtrlx.worlds.cells import BLUE, EMPTY, GREEN, RED, WALL, YELLOW


def grid(rows: list[str]) -> np.ndarray:
    code = {".": EMPTY, "#": WALL, "B": BLUE, "R": RED, "G": GREEN, "Y": YELLOW}
    return np.array([[code[c] for c in r] for r in rows], dtype=np.int64)


# Two training layouts, 6 x 9: different walls, opposite markers (green: blue on the left).
SA = grid(["G........", ".........", "####..###", ".........", "#........", "B.......R"])
SB = grid(["........Y", ".........", "###..####", ".........", "........#", "R.......B"])
STATES = np.stack([SA, SB])
PRIOR = np.array([0.5, 0.5])


def seen_top_rows(truth: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray]:
    seen = np.zeros(truth.shape, dtype=bool)
    seen[:rows, 2:7] = True  # the middle of the top rows: no marker, no goal
    return np.where(seen, truth, EMPTY), seen


# A layout neither state shows (a second doorway at column 1, no wall in row 4); in the seen window its
# wall row is A's.
TRUTH = grid(["........Y", ".........", "#.##..###", ".........", ".........", "R.......B"])


def colour_mass(maps: np.ndarray, w: np.ndarray) -> float:
    """Weight share of the hypotheses whose left goal is blue."""
    left = maps[:, -1, 0] == BLUE
    return float(w[left].sum() / w.sum())


def test_product_keeps_the_colouring_as_the_prior_says_when_the_walls_favour_one_state() -> None:
    codes, seen = seen_top_rows(TRUTH, 3)
    maps, w = product_hypotheses(STATES, PRIOR, codes, seen, None, cell_noise=1e-3, most=16)
    assert colour_mass(maps, w) == pytest.approx(0.5, abs=1e-12)
    # the overlay gives it to the state whose walls match the seen ones (A: blue left)
    om, ow = overlay_hypotheses(STATES, PRIOR, codes, seen, None, cell_noise=1e-3, most=16)
    assert colour_mass(om, ow) > 0.999


def test_product_walls_are_the_seen_ones_and_those_every_state_draws() -> None:
    codes, seen = seen_top_rows(TRUTH, 3)
    maps, _ = product_hypotheses(STATES, PRIOR, codes, seen, None, cell_noise=1e-3, most=16)
    assert len(maps) == 2  # one wall map x two object sets
    for m in maps:
        assert (m[seen] == codes[seen]).all()  # what was seen, cell by cell
        # unseen cells of row 2 that both states wall (columns 0-1 and 7-8... A: 0-3, 6-8; B: 0-2, 5-8)
        assert (m[2, [0, 1, 2]] == WALL).all() and (m[2, [7, 8]] == WALL).all()
        # the states disagree on row 4's walls: open in the sure map
        assert m[4, 0] == EMPTY and m[4, 8] == EMPTY
    assert {tuple(m[0, [0, 8]]) for m in maps} == {(GREEN, EMPTY), (EMPTY, YELLOW)}


def test_particles_bring_their_walls_beside_the_sure_map() -> None:
    codes, seen = seen_top_rows(TRUTH, 3)
    particle = TRUTH.copy()
    particle[4, 3] = WALL  # a particle's wall no state draws
    maps, w = product_hypotheses(STATES, PRIOR, codes, seen, np.stack([particle] * 2), cell_noise=1e-3, most=16)
    assert len(maps) == 4  # (sure map, the particles' map) x two object sets
    assert (maps[:, 4, 3] == WALL).sum() == 2
    assert w[maps[:, 4, 3] == WALL].sum() == pytest.approx(w[maps[:, 4, 3] != WALL].sum())
    # redraw_max bounds the set, half of it for object sets: with two maps, the likelier object set
    # (the first on a tie) on both wall maps
    few, _ = product_hypotheses(STATES, PRIOR, codes, seen, np.stack([particle] * 2), cell_noise=1e-3, most=2)
    assert len(few) == 2 and sorted(few[:, 4, 3].tolist()) == [EMPTY, WALL]
    assert (few[:, 0, 0] == GREEN).all()
    # without particles the whole set goes to object sets, on the sure map
    alone, _ = product_hypotheses(STATES, PRIOR, codes, seen, None, cell_noise=1e-3, most=2)
    assert len(alone) == 2 and {tuple(m[0, [0, 8]]) for m in alone} == {(GREEN, EMPTY), (EMPTY, YELLOW)}


def test_a_seen_object_rules_out_the_states_that_disagree_with_it() -> None:
    codes, seen = seen_top_rows(TRUTH, 3)
    seen[0, 8] = True  # the yellow marker in view
    codes[0, 8] = YELLOW
    maps, w = redraw_hypotheses("product", STATES, PRIOR, codes, seen, None, cell_noise=1e-3, most=16)
    assert colour_mass(maps, w) < 1e-3  # blue is on the right now
    # a state's objects are never drawn over what was seen
    assert (maps[:, 0, 8] == YELLOW).all()


def test_where_the_states_share_their_walls_product_is_the_overlay() -> None:
    # one layout, the objects move (every registered world): the sure walls are the layout's
    a = grid(["G........", ".........", "####..###", ".........", "B.......R"])
    b = grid(["........Y", ".........", "####..###", ".........", "R.......B"])
    states = np.stack([a, b])
    codes, seen = seen_top_rows(a, 2)
    pm, pw = product_hypotheses(states, PRIOR, codes, seen, None, cell_noise=1e-3, most=16)
    om, ow = overlay_hypotheses(states, PRIOR, codes, seen, None, cell_noise=1e-3, most=16)
    assert (pm == om).all() and np.allclose(pw / pw.sum(), ow / ow.sum())
