"""Procedural world families (``mtrlx worlds generate``): the paper's task at any size and up to 16 variants.

Family ``marker-goals`` generalises BW-E / BW-H / quad. A map of H x W cells holds a start cell, a
marker block and V goal blocks (one per variant); each variant paints the marker in its own
pattern and exactly one goal blue (the others red). Everything else is identical in every variant:
that is the family's contract, checked by ``check_world`` on every world written.

- Marker patterns. There are only 4 marker colours (G Y C M). With V <= 4 the marker block is one
  colour; with 5..16 variants it is split into a left and a right half, each of its own colour, so
  4 x 4 = 16 patterns. The V patterns and the variant -> good goal assignment are drawn from the seed.
- Goal blocks (side ``goal_size``, default 3 cells per 28 of the shorter side) are spread evenly
  along the bottom edge when they fit there (V = 2 gives BW's two bottom corners), otherwise along
  the lower half of a U (left edge, bottom edge, right edge); blocks shrink if V do not fit.
- ``marker`` placement relative to the start, which sits near the top: ``on-the-way`` (between the
  start and the goals, in view from the start: BW-E), ``behind`` (above the start, out of view,
  away from the goals: BW-H), ``side`` (level with the start at the left or right edge, out of view).
- ``walls``: that many horizontal interior walls (grey) across the map between the start/marker
  region and the goals, each with two doorways; -1 means one per 28 rows.
- ``max_steps``: default 200 x (H + W) / 56, i.e. 200 at 28 x 28, scaled with the walking distance.

``check_world`` validates any loaded world against the family contract from its cells alone (BFS
reachability of the start's component, every goal, a cell whose view shows the marker; variants
differ exactly on marker and goal cells; every pair of variants has different markers).
Same parameters and seed, same files, byte for byte (no timestamps or versions but ``VERSION``).
"""

from __future__ import annotations

import itertools
import json
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mtrlx import limits
from mtrlx.errors import WorldError
from mtrlx.worlds.world import (
    BLUE,
    CELL_NAMES,
    EMPTY,
    MARKERS,
    RED,
    START,
    WALL,
    World,
    view_offsets,
)

FAMILY = "marker-goals"
VERSION = 1
PLACEMENTS = ("on-the-way", "behind", "side")
MIN_SIDE = 16
MAX_PATTERNS = 16  # two marker halves of 4 colours each


@dataclass(frozen=True)
class FamilyParams:
    """Parameters of one generated world (all written to its ``world.toml``)."""

    height: int = 28
    width: int = 28
    variants: int = 2
    marker: str = "on-the-way"
    walls: int = 0
    goal_size: int | None = None
    goals: int | None = None  # goal blocks; None: one per variant (then every variant has its own good goal)
    max_steps: int | None = None
    seed: int = 0

    def validate(self) -> None:
        for name, v in (("height", self.height), ("width", self.width)):
            if not MIN_SIDE <= v <= limits.max_side():  # mtrlx.limits: what every loader accepts
                raise WorldError(f"world {name} must be in {MIN_SIDE}..{limits.max_side()}, got {v}")
        most = min(MAX_PATTERNS, limits.max_variants())
        if not 2 <= self.variants <= most:
            raise WorldError(f"variants must be in 2..{most}, got {self.variants}")
        if self.marker not in PLACEMENTS:
            raise WorldError(f"unknown marker placement {self.marker!r} (known: {', '.join(PLACEMENTS)})")
        if self.walls < -1 or self.walls > 8:
            raise WorldError(f"walls must be -1 (one per 28 rows) or 0..8, got {self.walls}")
        if self.goals is not None and not 2 <= self.goals <= self.variants:
            raise WorldError(f"goals must be in 2..{self.variants} (the variants), got {self.goals}")
        if self.goal_size is not None and not 1 <= self.goal_size <= min(self.height, self.width) // 4:
            raise WorldError(f"goal_size must be in 1..{min(self.height, self.width) // 4}, got {self.goal_size}")
        if self.max_steps is not None:
            limits.check_max_steps("--max-steps", self.max_steps, self.height, self.width)
        if self.seed < 0:
            raise WorldError(f"seed must be non-negative, got {self.seed}")

    def scaled_max_steps(self) -> int:
        return self.max_steps if self.max_steps is not None else round(200 * (self.height + self.width) / 56)

    def n_walls(self) -> int:
        return max(1, self.height // 28) if self.walls == -1 else self.walls


@dataclass
class Generated:
    """A generated world before it is written: cells ``(V, H, W)`` int8, file stems, world.toml text."""

    params: FamilyParams
    variants: np.ndarray
    names: tuple[str, ...]
    toml: str
    marker_cells: np.ndarray  # (H, W) bool
    goal_blocks: list[tuple[int, int, int]]  # (row, col, side) per goal, goal i is blue in variant good[i]
    start: tuple[int, int]


def _goal_slots(H: int, W: int, V: int, g: int, top: int) -> list[tuple[int, int]] | None:
    """Top-left corners of V goal blocks of side g, spread evenly, 1 free cell between blocks; None if
    they do not fit."""
    if V * (g + 1) - 1 <= W:  # all on the bottom edge, corners included
        return [(H - g, round(i * (W - g) / (V - 1))) for i in range(V)]
    # Side cells stop g + 1 rows above the bottom blocks, so that path steps are never shorter
    # (in Chebyshev distance) than in path index: spacing >= g + 1 in index cannot overlap.
    path = [(r, 0) for r in range(top, H - 2 * g)] + [(H - g, c) for c in range(W - g + 1)]
    path += [(r, W - g) for r in range(H - 2 * g - 1, top - 1, -1)]
    pos = [path[round(i * (len(path) - 1) / (V - 1))] for i in range(V)]
    for (r1, c1), (r2, c2) in itertools.combinations(pos, 2):
        if max(abs(r1 - r2), abs(c1 - c2)) < g + 1:  # blocks touch or overlap
            return None
    return pos


def generate(params: FamilyParams) -> Generated:
    """Lay out one world of the family (deterministic in ``params``, seed included) and check it."""
    p = params
    p.validate()
    H, W, V = p.height, p.width, p.variants
    G = p.goals or V
    seed_key = [VERSION, p.seed, H, W, V, PLACEMENTS.index(p.marker), p.walls + 1] + ([p.goals] if p.goals else [])
    rng = np.random.default_rng(seed_key)
    s = min(H, W) / 28
    layout = np.full((H, W), EMPTY, dtype=np.int8)
    # Marker block: 2 x 6 cells at 28 (BW's is 2-3 x 6), even width so it splits into two halves.
    mh, mw = max(1, round(2 * s)), max(2, 2 * round(3 * s))
    jit = max(0, round(2 * s))
    sc = W // 2 + int(rng.integers(-jit, jit + 1))
    if p.marker == "on-the-way":
        sr = 0
        mr = 2  # in the start window (radius 2), like BW-E's marker below its start
        mc = int(np.clip(sc - mw // 2 + int(rng.integers(-jit, jit + 1)), 0, W - mw))
    elif p.marker == "behind":
        mr = 0
        sr = mh + max(3, round(5 * s))  # out of view: BW-H's start is 5 rows below its marker
        mc = int(np.clip(sc - mw // 2 + int(rng.integers(-jit, jit + 1)), 0, W - mw))
    else:  # side: level with the start, at the left or the right edge, out of view
        sr = max(1, round(4 * s))
        mr = max(0, sr - mh // 2)
        mc = 0 if rng.random() < 0.5 else W - mw
    start = (sr, sc)
    marker = np.zeros((H, W), dtype=bool)
    marker[mr:mr + mh, mc:mc + mw] = True
    top_end = max(sr + 1, mr + mh)  # first row below the start/marker region
    # Goals: lower part of the map.
    g0 = p.goal_size if p.goal_size is not None else max(1, round(3 * s))
    goal_top = max(top_end + 3, H // 2)
    slots = None
    for g in range(g0, 0, -1):
        slots = _goal_slots(H, W, G, g, goal_top)
        if slots is not None:
            break
    if slots is None:
        raise WorldError(f"{G} goal blocks do not fit along the lower edges of a {H}x{W} world")
    goal_mask = np.zeros((H, W), dtype=bool)
    for r, c in slots:
        goal_mask[r:r + g, c:c + g] = True
    # Interior walls: evenly spaced rows strictly between the top region and the goals.
    n_walls = p.n_walls()
    if n_walls:
        lo, hi = top_end + 1, int(min(r for r, _ in slots)) - 2  # wall rows in [lo, hi]
        if hi - lo + 1 < 2 * n_walls - 1:
            raise WorldError(f"no room for {n_walls} interior wall(s) between rows {lo} and {hi} of a {H}x{W} world")
        door = max(1, round(2 * s))
        for i in range(n_walls):
            # floor spacing >= 2 rows: walls never touch, so every doorway leads somewhere
            row = lo + i * (hi - lo) // (n_walls - 1) if n_walls > 1 else (lo + hi) // 2
            wall_cols = ~goal_mask[row]
            halves = [(0, W // 2 - door), (W // 2, W - door)]
            for a, b in halves:  # one doorway in each half of the wall
                c = int(rng.integers(a, max(a, b) + 1))
                wall_cols[c:c + door] = False
            layout[row, wall_cols] = WALL
    # Variants: V of the marker patterns, and which goal is blue for each (both from the seed).
    k = 1 if V <= 4 else 2
    patterns = list(itertools.product(range(4), repeat=k))
    chosen = sorted(int(i) for i in rng.choice(len(patterns), size=V, replace=False))
    # variant v's blue goal is slot good[v]; with fewer goals than variants each goal is good for
    # V / G variants (rounded), which then differ only in their markers
    good = rng.permutation(np.arange(V) % G)
    grids, names = [], []
    for v in range(V):
        grid = layout.copy()
        pat = patterns[chosen[v]]
        half = mw // k
        for j, col in enumerate(pat):
            grid[mr:mr + mh, mc + j * half:mc + (j + 1) * half] = MARKERS[col]
        for i, (r, c) in enumerate(slots):
            grid[r:r + g, c:c + g] = BLUE if i == good[v] else RED
        grid[start] = START
        grids.append(grid)
        names.append(f"v{v:02d}_" + "-".join(CELL_NAMES[MARKERS[c]] for c in pat))
    cells = np.stack(grids)
    params_out = FamilyParams(**{**asdict(p), "goal_size": g})
    gen = Generated(params_out, cells, tuple(names), "", marker, [(r, c, g) for r, c in slots], start)
    gen.toml = _toml(gen, p)
    check_cells(cells, start, view_offsets(5), source=f"generated {H}x{W} world (seed {p.seed})")
    return gen


def _toml(gen: Generated, asked: FamilyParams) -> str:
    p = gen.params
    n_walls = asked.n_walls()
    where = {"on-the-way": "on the way from the start to the goals", "behind": "behind the start, away from the goals",
             "side": "off to one side of the start"}[p.marker]
    desc = (f"Generated ({FAMILY} family, seed {p.seed}): {p.height}x{p.width}, {p.variants} variants, marker "
            f"{where}, {n_walls} interior wall(s) with doorways; the marker pattern says which goal is blue.")
    lines = [f"description = {json.dumps(desc)}", f"max_steps = {p.scaled_max_steps()}", "view_size = 5", "",
             "[generated]", f"family = {json.dumps(FAMILY)}", f"version = {VERSION}", f"seed = {p.seed}",
             f"height = {p.height}", f"width = {p.width}", f"variants = {p.variants}", f"goals = {len(gen.goal_blocks)}",
             f"marker = {json.dumps(p.marker)}", f"walls = {n_walls}", f"goal_size = {p.goal_size}",
             f"start = [{gen.start[0]}, {gen.start[1]}]"]
    return "\n".join(lines) + "\n"


def write(gen: Generated, out: Path, *, force: bool = False) -> list[Path]:
    """Write the world folder (one ``.txt`` per variant plus ``world.toml``), each file atomically.

    An existing folder with world files is refused unless ``force`` (then its old variant files are
    removed first, so no stale variant lingers)."""
    from mtrlx.worlds.files import prepare_world_folder, write_ascii_variants

    return write_ascii_variants(prepare_world_folder(out, force=force), list(gen.names), gen.variants, gen.toml)


def generate_world(params: FamilyParams, out: Path, *, force: bool = False) -> list[Path]:
    """Generate, check and write one world folder; returns the files written."""
    return write(generate(params), out, force=force)


# ----------------------------------------------------------------------------- validity


def reachable(layout: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """``(H, W)`` bool: cells the agent can stand on, from ``start``, without entering a wall or a goal."""
    H, W = layout.shape
    free = (layout != WALL) & (layout != RED) & (layout != BLUE)
    seen = np.zeros((H, W), dtype=bool)
    seen[start] = True
    q = deque([start])
    while q:
        r, c = q.popleft()
        for dr, dc in ((-1, 0), (1, 0), (0, 1), (0, -1)):
            y, x = r + dr, c + dc
            if 0 <= y < H and 0 <= x < W and free[y, x] and not seen[y, x]:
                seen[y, x] = True
                q.append((y, x))
    return seen


def check_cells(cells: np.ndarray, start: tuple[int, int], offsets: np.ndarray, *, source: str) -> None:
    """Check the family contract on ``(V, H, W)`` cell codes; raise a one-line WorldError naming ``source``.

    1. walls and the start are the same in every variant; every variant has exactly one blue goal block;
    2. variants differ exactly on the marker and goal cells (every such cell differs somewhere, no other does);
    3. every pair of variants has different marker cells (the marker identifies the variant);
    4. from the start, every goal cell's block can be entered and some reachable cell sees a marker cell.
    """
    V, H, W = cells.shape
    if ((cells == WALL) != (cells[0] == WALL)).any() or (cells[:, start[0], start[1]] != START).any():
        raise WorldError(f"{source}: walls or start differ between variants")
    is_marker = np.isin(cells, MARKERS)
    is_goal = (cells == RED) | (cells == BLUE)
    should = is_marker.any(0) | is_goal.any(0)
    if ((is_marker != is_marker[0]) | (is_goal != is_goal[0])).any():
        raise WorldError(f"{source}: marker or goal cells are not in the same places in every variant")
    differs = (cells != cells[0]).any(0)
    if (differs != should).any():
        r, c = np.argwhere(differs != should)[0]
        what = "differs between variants but is no marker or goal" if differs[r, c] else "is the same in every variant"
        raise WorldError(f"{source}: cell ({r}, {c}) {what}")
    for a, b in itertools.combinations(range(V), 2):
        if (cells[a][is_marker[0]] == cells[b][is_marker[0]]).all():
            raise WorldError(f"{source}: variants {a} and {b} show the same marker")
    layout = cells[0].copy()
    layout[is_marker[0]] = EMPTY
    reach = reachable(layout, start)
    near = np.zeros((H, W), dtype=bool)  # cells next to a reachable one: enterable
    for dr, dc in ((-1, 0), (1, 0), (0, 1), (0, -1)):
        near[max(dr, 0):H + min(dr, 0), max(dc, 0):W + min(dc, 0)] |= \
            reach[max(-dr, 0):H + min(-dr, 0), max(-dc, 0):W + min(-dc, 0)]
    from mtrlx.worlds.blocks import label_blocks

    for v in range(V):
        blue = label_blocks(cells[v] == BLUE)
        if blue.max() != 1:
            raise WorldError(f"{source}: variant {v} has {blue.max()} blue goal blocks, expected 1")
    goals = label_blocks(is_goal[0])
    for lab in range(1, goals.max() + 1):
        if not (near & (goals == lab)).any():
            r, c = np.argwhere(goals == lab)[0]
            raise WorldError(f"{source}: goal block at ({r}, {c}) cannot be reached from the start")
    rr, cc = np.nonzero(reach)
    seen = np.zeros((H, W), dtype=bool)
    for dr, dc in offsets:
        y, x = rr + dr, cc + dc
        ok = (y >= 0) & (y < H) & (x >= 0) & (x < W)
        seen[y[ok], x[ok]] = True
    if not (seen & is_marker[0]).any():
        raise WorldError(f"{source}: no reachable cell shows the marker")


def check_world(world: World) -> None:
    """Check a loaded world (e.g. a generated folder) against the family contract (``check_cells``)."""
    check_cells(np.asarray(world.variants), world.start, world.offsets, source=str(world.path or world.name))
