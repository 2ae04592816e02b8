"""Families of layouts (``mtrlx worlds generate --layouts N --test M``): N variants, each its own map.

Unlike the marker-goals and compositional families, where variants share one layout and differ in a
marker and goals, every variant here draws its own interior walls. What all layouts share:

- one start cell, near the top centre (row ``2 s``, column ``W // 2``, s = min(H, W) / 28);
- two goal blocks of side ``3 s`` in the bottom corners; the marker's colour names the good one
  (green: the left goal is blue and the right red; yellow: the other way round);
- the top band (rows above ``9 s``) is open: the marker lies there, at one of ``SITES`` (a 2 s x 2 s
  block in the top-left or top-right corner, or at the left or right edge lower down), out of view
  from the start, so an agent must look before it knows which goal is good.

What each layout draws (from the seed): its marker site and colour, and 1..``max_walls`` full-width
horizontal walls in the band between the top band and the goals, at least 3 s rows apart, each with
1 or 2 doorways of width 2 s. A layout whose walls put a goal cell more than ``40 s`` moves from the start
is redrawn (the paper's 40 value-iteration sweeps must reach both goals from the start: with 62-move
detours the ``oracle`` at default settings walked at random from the start in 7-16% of episodes).
Layouts are redrawn until all N differ (an agent can tell every pair
apart: ``World`` checks it from the cells on every load), and every one is checked
(``check_layout``): both goal blocks can be entered from the start, and the marker is seen before it
matters, i.e. some reachable cell shows it nearer the start (in moves) than the nearest goal cell.

Paired (the default): layouts come in twins, the same walls and site in both colours, so the walls
never say which goal is good and an agent that knows the whole family must still look at the marker
(unpaired, each layout drawing its own colour, ``bayes`` over the family read the colour off the
walls: 38.3 moves on the test layouts against the oracle's 38.9, no detour at all). Held out: M
layouts, whole twins where paired, drawn from the seed such that the train layouts still show every marker site
with both colours (a model trained on them has seen each site and each colour's goal). The world is
written as one ``variants.grids`` file (``mtrlx.worlds.grids``) plus ``world.toml`` with
``test = [...]`` and the recipe under ``[generated]``. Same parameters and seed, same bytes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mtrlx import limits
from mtrlx.errors import WorldError
from mtrlx.worlds.cells import BLUE, EMPTY, GREEN, RED, START, WALL, YELLOW
from mtrlx.worlds.visibility import dilate_rect, dilate_view
from mtrlx.worlds.world import World

FAMILY = "layouts"
VERSION = 1
SITES = ("top-left", "top-right", "left", "right")
COLOURS = ((GREEN, "green"), (YELLOW, "yellow"))
MIN_SIDE = 20
#: Draws of one layout (and of the held-out set) before giving up: far more than a valid family needs.
TRIES = 200


@dataclass(frozen=True)
class LayoutParams:
    """Parameters of one family (all written to its ``world.toml``)."""

    height: int = 28
    width: int = 28
    layouts: int = 24
    test: int = 6
    max_walls: int | None = None  # walls per layout at most; None: 2 per 28 rows
    seed: int = 0
    #: Layouts in pairs, the same walls and site in both colours (so the walls never name the good
    #: goal: only the marker does); held out by pairs. False: every layout draws its own colour.
    paired: bool = True

    def validate(self) -> None:
        for name, v in (("height", self.height), ("width", self.width)):
            if not MIN_SIDE <= v <= limits.max_side():
                raise WorldError(f"--{name} for --layouts must be in {MIN_SIDE}..{limits.max_side()}, got {v}")
        most = limits.max_variants()
        if not 2 <= self.layouts <= most:
            raise WorldError(f"--layouts must be in 2..{most} (MTRLX_MAX_VARIANTS), got {self.layouts}")
        if not 0 <= self.test <= self.layouts - len(SITES) * len(COLOURS):
            raise WorldError(f"--test must be in 0..{max(0, self.layouts - len(SITES) * len(COLOURS))} for "
                             f"{self.layouts} layouts (the train layouts must show every site in both colours)")
        if self.max_walls is not None and not 1 <= self.max_walls <= self.wall_room():
            raise WorldError(f"--max-walls must be in 1..{self.wall_room()} for height {self.height}, got {self.max_walls}")
        if self.seed < 0:
            raise WorldError(f"seed must be non-negative, got {self.seed}")

    @property
    def scale(self) -> float:
        return min(self.height, self.width) / 28

    def band(self) -> tuple[int, int]:
        """First and last row an interior wall may take."""
        s = self.scale
        return round(9 * s), self.height - self.goal_side() - 3

    def goal_side(self) -> int:
        return max(1, round(3 * self.scale))

    def gap(self) -> int:
        return max(3, round(3 * self.scale))

    def wall_room(self) -> int:
        lo, hi = self.band()
        return max(1, (hi - lo) // self.gap() + 1)

    def walls(self) -> int:
        return self.max_walls if self.max_walls is not None else min(self.wall_room(), max(1, round(2 * self.height / 28)))

    def horizon(self) -> int:
        """Most moves from the start to either goal: the value-iteration agents' default 40 sweeps
        (the paper's 40 value-iteration iterations) reach both goals from the start at 28 x 28 (scaled with the side)."""
        return round(40 * self.scale)

    def max_steps(self) -> int:
        return round(200 * (self.height + self.width) / 56)


@dataclass(frozen=True)
class Family:
    """A generated family before it is written."""

    params: LayoutParams
    variants: np.ndarray  # (N, H, W) int8 cell codes
    names: tuple[str, ...]
    test: tuple[str, ...]
    start: tuple[int, int]
    sites: tuple[int, ...]  # per layout: index into SITES
    colours: tuple[int, ...]  # per layout: 0 green, 1 yellow

    def toml(self) -> str:
        p = self.params
        desc = (f"Generated family of layouts (seed {p.seed}): {p.height}x{p.width}, {p.layouts} layouts, "
                f"{len(self.test)} held out; each draws 1..{p.walls()} walls with doorways and a marker site; "
                "green marker: left goal good, yellow: right.")
        lines = [f"description = {json.dumps(desc)}", f"max_steps = {p.max_steps()}", "view_size = 5",
                 f"test = [{', '.join(json.dumps(t) for t in self.test)}]", "",
                 "[generated]", f"family = {json.dumps(FAMILY)}", f"version = {VERSION}", f"seed = {p.seed}",
                 f"height = {p.height}", f"width = {p.width}", f"layouts = {p.layouts}", f"held_out = {p.test}",
                 f"max_walls = {p.walls()}", f"paired = {json.dumps(p.paired)}",
                 f"start = [{self.start[0]}, {self.start[1]}]",
                 f"sites = {json.dumps(list(SITES))}"]
        return "\n".join(lines) + "\n"


def site_corners(p: LayoutParams) -> list[tuple[int, int, int]]:
    """``(row, col, side)`` of each marker site (SITES order)."""
    s, W = p.scale, p.width
    m = max(2, round(2 * s))
    low = round(6 * s)
    return [(0, max(0, round(s)), m), (0, W - m - max(0, round(s)), m), (low, 0, m), (low, W - m, m)]


def _draw_walls(p: LayoutParams, rng: np.random.Generator) -> np.ndarray:
    """``(H, W)`` bool: one layout's interior walls."""
    H, W = p.height, p.width
    lo, hi = p.band()
    gap, door = p.gap(), max(2, round(2 * p.scale))
    n = int(rng.integers(1, p.walls() + 1))
    walls = np.zeros((H, W), dtype=bool)
    rows: list[int] = []
    for _ in range(TRIES):  # rows at least `gap` apart
        rows = sorted(int(r) for r in rng.choice(np.arange(lo, hi + 1), size=n, replace=False))
        if all(b - a >= gap for a, b in zip(rows, rows[1:], strict=False)):
            break
    else:
        rows = rows[:1]
    for r in rows:
        walls[r] = True
        for _ in range(int(rng.integers(1, 3))):
            c = int(rng.integers(0, W - door + 1))
            walls[r, c:c + door] = False
    return walls


def _bfs(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Moves from ``start`` to each ``free`` cell (-1: unreachable), one dilation per BFS layer (the
    layouts are open rooms: their diameter is a few times the side)."""
    dist = np.full(free.shape, -1, dtype=np.int64)
    front = np.zeros(free.shape, dtype=bool)
    front[start] = True
    d = 0
    while front.any():
        dist[front] = d
        d += 1
        grown = dilate_rect(front, 1, 0) | dilate_rect(front, 0, 1)
        front = grown & free & (dist < 0)
    return dist


def check_layout(cells: np.ndarray, start: tuple[int, int], view_size: int, *, source: str,
                 max_goal_moves: int | None = None) -> None:
    """One layout's contract, as a one-line WorldError naming ``source``: both goal blocks can be
    entered from the start (within ``max_goal_moves`` moves, where given), and a reachable cell that
    shows the marker lies nearer the start than every cell next to a goal (the marker is seen before
    it matters)."""
    goal = (cells == RED) | (cells == BLUE)
    marker = (cells == GREEN) | (cells == YELLOW)
    free = (cells != WALL) & ~goal
    dist = _bfs(free, start)
    reach = dist >= 0
    inf = np.iinfo(np.int64).max
    entry = dilate_rect(reach, 1, 0) | dilate_rect(reach, 0, 1)
    W = cells.shape[1]
    for side, a, b in (("left", 0, W // 2), ("right", W // 2, W)):
        block = np.zeros_like(goal)
        block[:, a:b] = goal[:, a:b]
        if not (entry & block).any():
            raise WorldError(f"{source}: the {side} goal block cannot be reached from the start")
        if max_goal_moves is not None:
            # its farthest enterable cell: what planning.horizon.goal_reach (the agents' sweeps check) measures
            moves = int(dist[reach & (dilate_rect(block, 1, 0) | dilate_rect(block, 0, 1))].max()) + 1
            if moves > max_goal_moves:
                raise WorldError(f"{source}: a cell of the {side} goal block is {moves} moves from the start, "
                                 f"more than {max_goal_moves}")
    near_goal = reach & (dilate_rect(goal, 1, 0) | dilate_rect(goal, 0, 1))
    d_goal = int(dist[near_goal].min()) if near_goal.any() else inf
    # cells from which the marker is in view: the view of the marker, dilated back (the view is symmetric)
    sees = reach & dilate_view(marker, view_size)
    if not sees.any():
        raise WorldError(f"{source}: no reachable cell shows the marker")
    if int(dist[sees].min()) >= d_goal:
        raise WorldError(f"{source}: the marker is first seen {int(dist[sees].min())} moves from the start, not "
                         f"before the nearest goal ({d_goal} moves)")


def generate_layouts(params: LayoutParams) -> Family:
    """The family's layouts (deterministic in ``params``), each checked, all distinct, M held out."""
    p = params
    p.validate()
    H, W, N = p.height, p.width, p.layouts
    rng = np.random.default_rng([VERSION, p.seed, H, W, N, p.walls(), 0x1A])
    start = (round(2 * p.scale), W // 2)
    g = p.goal_side()
    corners = site_corners(p)
    grids: list[np.ndarray] = []
    keys: set[bytes] = set()
    sites: list[int] = []
    colours: list[int] = []
    for i in range(N):
        for _ in range(TRIES):
            # the first 8 layouts take every (site, colour) once, so any family shows them all
            site, col = (i // 2 % len(SITES), i % 2) if i < len(SITES) * len(COLOURS) else \
                (int(rng.integers(len(SITES))), int(rng.integers(len(COLOURS))))
            c = np.full((H, W), EMPTY, dtype=np.int8)
            if p.paired and i % 2:  # the walls and site of layout i - 1 in the other colour
                site, col = sites[-1], 1 - colours[-1]
                c[grids[-1] == WALL] = WALL
            else:
                c[_draw_walls(p, rng)] = WALL
            r0, c0, m = corners[site]
            c[r0:r0 + m, c0:c0 + m] = COLOURS[col][0]
            left, right = (BLUE, RED) if col == 0 else (RED, BLUE)
            c[H - g:, :g] = left
            c[H - g:, W - g:] = right
            c[start] = START
            key = c.tobytes()
            if key in keys:
                continue
            try:
                check_layout(c, start, 5, source=f"layout {i}", max_goal_moves=p.horizon())
            except WorldError:
                continue
            break
        else:
            raise WorldError(f"no valid distinct layout {i} of {N} found in {TRIES} draws for {H}x{W} (seed {p.seed}); "
                             "ask for fewer layouts or a larger world")
        keys.add(key)
        grids.append(c)
        sites.append(site)
        colours.append(col)
    names = tuple(f"l{i:03d}_{COLOURS[colours[i]][1]}-{SITES[sites[i]]}" for i in range(N))
    test = _held_out(p, sites, colours, np.random.default_rng([VERSION, p.seed, N, p.test, 0x7E57]))
    # the World checks what every loader checks: limits, and no two layouts an agent cannot tell apart
    World(name="layouts", variants=np.stack(grids), variant_names=names, weights=np.full(N, 1.0 / N), start=start,
          max_steps=p.max_steps(), test=tuple(names[i] for i in test))
    return Family(p, np.stack(grids), names, tuple(names[i] for i in test), start, tuple(sites), tuple(colours))


def _held_out(p: LayoutParams, sites: list[int], colours: list[int], rng: np.random.Generator) -> list[int]:
    """``p.test`` layout indices whose removal leaves every (site, colour) pair in training."""
    if p.test == 0:
        return []
    pairs = np.array(sites) * len(COLOURS) + np.array(colours)
    for _ in range(TRIES):
        if p.paired:  # whole pairs (a held-out layout's twin in the other colour is held out too)
            twins = rng.choice(p.layouts // 2, size=(p.test + 1) // 2, replace=False)
            pick = np.sort(np.stack([2 * twins, 2 * twins + 1], axis=1).ravel()[:p.test])
        else:
            pick = np.sort(rng.choice(p.layouts, size=p.test, replace=False))
        if len(set(np.delete(pairs, pick).tolist())) == len(SITES) * len(COLOURS):
            return [int(i) for i in pick]
    raise WorldError(f"no {p.test} of {p.layouts} layouts can be held out with every marker site in both colours "
                     "left in training; hold out fewer")


def write_family(fam: Family, out: str | Path, *, force: bool = False) -> list[Path]:
    """Write ``variants.grids`` and ``world.toml`` into ``out`` (refused where it holds world files,
    unless ``force``: then those are removed first, so no stale variant lingers)."""
    from mtrlx.io_utils import atomic_write_text
    from mtrlx.worlds.files import prepare_world_folder
    from mtrlx.worlds.grids import GRIDS_FILE, format_grids

    out = prepare_world_folder(out, force=force, also=(GRIDS_FILE,))
    atomic_write_text(out / GRIDS_FILE, format_grids(fam.variants, fam.names))
    atomic_write_text(out / "world.toml", fam.toml())
    return [out / GRIDS_FILE, out / "world.toml"]


__all__ = ["FAMILY", "SITES", "Family", "LayoutParams", "check_layout", "generate_layouts", "site_corners",
           "write_family"]
