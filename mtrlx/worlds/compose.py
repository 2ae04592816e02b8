"""Compositional families (``mtrlx worlds generate --factors K --test N``): K independent binary
factors, each changing its own part of the map, all 2^K combinations as variants, N of them held out.

The factors, in this order (K of them, 2 <= K <= 4):

The start sits in a middle region between two full-height walls; a goal lies at each side edge,
level with the start, beyond its wall.

1. ``colour``: the marker is green or yellow; green makes the left goal blue, yellow the right one
   (the other is red);
2. ``door``: both side walls have their doorway near the top or near the bottom;
3. ``site``: the marker lies a few rows north of the start or a few rows south of it;
4. ``wall``: beside each goal a wall segment runs in from the edge, above the goals or below them
   (so a goal is entered from one side only).

Exact rows and columns are drawn from the layout seed. Variant stems spell the values
(``colour-door-site-wall``: ``g``/``y``, ``t``/``b``, ``n``/``s``, ``a``/``b``, e.g. ``gtsb``).
Without the marker (K factors, no ``colour``) nothing would say which goal is good, so ``colour``
is always the first factor.

Held out: N combinations drawn from the seed such that the others still show every pair of values
of every pair of factors (pairwise coverage: a model that combines factors has seen each pair
together; ``held_out``). Whether each factor changes the Bayes-optimal path is checked by the
caller (``mtrlx.agents.floors.factor_effects``: an outer layer, it plans), which resamples the
layout seed where a factor can be ignored. Same parameters and seed, same files.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mtrlx import limits
from mtrlx.errors import WorldError
from mtrlx.worlds.world import BLUE, EMPTY, GREEN, RED, START, WALL, YELLOW

FACTORS = ("colour", "door", "site", "wall")
#: Letters of each factor's two values, in stem order.
LETTERS = (("g", "y"), ("t", "b"), ("n", "s"), ("a", "b"))
VERSION = 1


@dataclass(frozen=True)
class ComposeParams:
    """Parameters of one compositional world (all written to its ``world.toml``)."""

    height: int = 28
    width: int = 40
    factors: int = 3
    test: int = 2
    seed: int = 0

    def validate(self) -> None:
        if not 2 <= self.factors <= len(FACTORS):
            raise WorldError(f"--factors must be in 2..{len(FACTORS)}, got {self.factors}")
        if 2**self.factors > limits.max_variants():
            raise WorldError(f"--factors {self.factors} makes {2**self.factors} variants, over MTRLX_MAX_VARIANTS "
                             f"({limits.max_variants()})")
        if not 20 <= self.height <= limits.max_side() or not 24 <= self.width <= limits.max_side():
            raise WorldError(f"compositional worlds need height 20..{limits.max_side()} and width "
                             f"24..{limits.max_side()}, got {self.height} x {self.width}")
        most = 2**self.factors - self.factors - 1  # what pairwise coverage can leave out at most, roughly
        if not 0 <= self.test <= max(1, most):
            raise WorldError(f"--test must be in 0..{max(1, most)} for {self.factors} factors, got {self.test}")


def covers_pairs(combos: np.ndarray) -> bool:
    """Whether the rows of ``combos (n, K)`` (0/1) show all four value pairs of every pair of columns."""
    c = np.asarray(combos, dtype=np.int64)
    return all(len(set((2 * c[:, i] + c[:, j]).tolist())) == 4 for i, j in itertools.combinations(range(c.shape[1]), 2))


def held_out(k: int, n: int, rng: np.random.Generator, tries: int = 2000) -> tuple[int, ...]:
    """``n`` combination indices (row-major over ``itertools.product``) whose removal keeps pairwise
    coverage, drawn from ``rng``; a WorldError when no such draw is found."""
    allc = np.array(list(itertools.product((0, 1), repeat=k)))
    if n == 0:
        return ()
    for _ in range(tries):
        pick = np.sort(rng.choice(len(allc), size=n, replace=False))
        if covers_pairs(np.delete(allc, pick, axis=0)):
            return tuple(int(i) for i in pick)
    raise WorldError(f"no {n} of the {len(allc)} combinations of {k} factors can be held out with every pair of "
                     "factor values still in training; hold out fewer")


@dataclass(frozen=True)
class Composed:
    params: ComposeParams
    variants: np.ndarray  # (2^K, H, W) cell codes
    names: tuple[str, ...]
    test: tuple[str, ...]
    start: tuple[int, int]
    layout: dict[str, Any]
    layout_seed: int

    def toml(self, effects: dict[str, dict[str, Any]] | None = None) -> str:
        p = self.params
        used = ", ".join(FACTORS[: p.factors])
        desc = (f"Generated compositional family (seed {p.seed}): {p.height}x{p.width}, {p.factors} independent "
                f"binary factors ({used}), {len(self.names)} variants, {len(self.test)} held out.")
        lines = [f"description = {json.dumps(desc)}", f"max_steps = {round(200 * (p.height + p.width) / 56)}",
                 "view_size = 5", f"test = [{', '.join(json.dumps(t) for t in self.test)}]", "",
                 "[generated]", 'family = "compositional"', f"version = {VERSION}", f"seed = {p.seed}",
                 f"layout_seed = {self.layout_seed}", f"height = {p.height}", f"width = {p.width}",
                 f"factors = {json.dumps(list(FACTORS[: p.factors]))}", f"held_out = {len(self.test)}",
                 f"layout = {_inline(self.layout)}"]
        for key, val in sorted((effects or {}).items()):
            lines.append(f"{key} = {_inline(val)}")
        return "\n".join(lines) + "\n"


def _inline(d: dict[str, Any]) -> str:
    """A flat dict of numbers, booleans and lists of numbers as a TOML inline table (keys sorted)."""
    return "{ " + ", ".join(f"{k} = {json.dumps(d[k])}" for k in sorted(d)) + " }"


def compose(params: ComposeParams, layout_seed: int | None = None) -> Composed:
    """The variants of one family; ``layout_seed`` (default: the seed) draws the layout, so a caller
    can resample a layout whose factors an optimal agent ignores while keeping the held-out draw."""
    params.validate()
    H, W, K = params.height, params.width, params.factors
    lrng = np.random.default_rng([params.seed if layout_seed is None else layout_seed, 0xC0])
    mid = H // 2
    start = (mid, W // 2 + int(lrng.integers(-2, 3)))
    g = 3  # goal block side
    cl, cr = W // 4 + int(lrng.integers(-1, 2)), W - 1 - W // 4 + int(lrng.integers(-1, 2))  # the side walls
    gap = 3
    doors = (int(lrng.integers(1, 4)), int(lrng.integers(H - 4 - gap, H - 1 - gap)))  # top, bottom doorway rows
    m_w = 4
    sites = ((mid - 6 - int(lrng.integers(0, 2)), start[1] - int(lrng.integers(0, m_w))),
             (mid + 5 + int(lrng.integers(0, 2)), start[1] - int(lrng.integers(0, m_w))))
    seg_len = max(3, cl - 2)
    segs = (mid - g // 2 - 2, mid + g // 2 + 2)  # wall segment rows: above or below the goals
    layout = {"start": list(start), "side_walls": [cl, cr], "door_rows": list(doors), "gap": gap,
              "marker_sites": [list(x) for x in sites], "marker_size": [2, m_w], "goal_side": g,
              "segment_rows": list(segs), "segment_len": seg_len}
    combos = list(itertools.product((0, 1), repeat=K))
    grids, names = [], []
    for cb in combos:
        v = dict(zip(FACTORS, cb + (0,) * (len(FACTORS) - K), strict=True))
        c = np.full((H, W), EMPTY, dtype=np.int8)
        c[:, cl] = WALL
        c[:, cr] = WALL
        d = doors[v["door"]] if K >= 2 else doors[0]
        c[d: d + gap, cl] = EMPTY
        c[d: d + gap, cr] = EMPTY
        if K >= 4:
            r = segs[v["wall"]]
            c[r, 0: seg_len] = WALL
            c[r, W - seg_len: W] = WALL
        colour = GREEN if v["colour"] == 0 else YELLOW
        sr, sc = sites[v["site"]] if K >= 3 else sites[0]
        c[sr: sr + 2, sc: sc + m_w] = colour
        left, right = (BLUE, RED) if v["colour"] == 0 else (RED, BLUE)
        c[mid - g // 2: mid - g // 2 + g, 0:g] = left
        c[mid - g // 2: mid - g // 2 + g, W - g: W] = right
        c[start] = START
        grids.append(c)
        names.append("".join(LETTERS[i][b] for i, b in enumerate(cb)))
    rng = np.random.default_rng([params.seed, 0x7E57])
    test = tuple(names[i] for i in held_out(K, params.test, rng))
    return Composed(params, np.stack(grids), tuple(names), test, start, layout,
                    params.seed if layout_seed is None else layout_seed)


def write_composed(comp: Composed, out: str | Path, *, force: bool = False,
                   effects: dict[str, dict[str, Any]] | None = None) -> list[Path]:
    """Write the folder (a ``.txt`` per variant, ``world.toml``), refusing one that holds world files."""
    from mtrlx.worlds.files import prepare_world_folder, write_ascii_variants

    return write_ascii_variants(prepare_world_folder(out, force=force), list(comp.names), comp.variants,
                                comp.toml(effects))


__all__ = ["FACTORS", "ComposeParams", "Composed", "compose", "covers_pairs", "held_out", "write_composed"]
