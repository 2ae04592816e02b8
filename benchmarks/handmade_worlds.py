"""Hand-made worlds of kinds the generator does not make, written as world folders (issue 36).

    python benchmarks/handmade_worlds.py            # (re)writes tests/worlds/<name>/
    python benchmarks/handmade_worlds.py --check    # exit 1 if a folder differs from what this writes

Kinds (all 28 x 28, the paper's 5 x 5 view; the goal blocks 2 x 2, one blue per variant, the rest red):

- ``code8``: three 2 x 2 marker blocks along the bottom read as three bits (green/yellow,
  cyan/magenta, green/yellow) naming one of 8 goal blocks (two rows of four across the middle),
  equally likely; ``code8-skew`` the same maps with weights 0.30 0.20 0.15 0.10 0.10 0.05 0.05 0.05;
- ``code16``: four marker blocks (four bits) naming one of 16 goal blocks (a 4 x 4 grid), equally likely;
- ``corridor``: a winding two-cell corridor (five legs), the marker in a pocket off the second leg,
  four goal pockets at the far end (``max_steps`` 400);
- ``rooms``: four rooms behind walls with one-cell doors, a goal in each room's far corner, the
  marker in an alcove of the start's own room;
- ``goals12``: 12 goals scattered over the map, named by two marker blocks at the left edge (first
  block green/yellow/cyan/magenta, second green/yellow/cyan).

None of them is registered or under ``worlds/``: they are what a user brings. ``tests/worlds/`` holds
the folders this writes, so that tests and benchmarks load them by path.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "worlds"
N = 28
MARK = {0: ("G", "Y"), 1: ("C", "M")}  # bit colours of an even / odd marker block


def blank() -> np.ndarray:
    return np.full((N, N), ".", dtype="<U1")


def block(g: np.ndarray, r: int, c: int, ch: str, h: int = 2, w: int = 2) -> None:
    g[r : r + h, c : c + w] = ch


def goals_of(g: np.ndarray, sites: list[tuple[int, int]], good: int) -> None:
    for k, (r, c) in enumerate(sites):
        block(g, r, c, "B" if k == good else "R")


def code_world(bits: int, sites: list[tuple[int, int]], marker_cols: list[int]) -> list[np.ndarray]:
    out = []
    for v in range(2**bits):
        g = blank()
        g[0, 14] = "S"
        goals_of(g, sites, v)
        for b, c in enumerate(marker_cols):
            block(g, 25, c, MARK[b % 2][(v >> b) & 1])
        out.append(g)
    return out


def code8() -> list[np.ndarray]:
    sites = [(r, c) for r in (8, 16) for c in (2, 9, 17, 24)]
    return code_world(3, sites, [6, 13, 20])


def code16() -> list[np.ndarray]:
    sites = [(r, c) for r in (4, 9, 14, 19) for c in (2, 9, 17, 24)]
    return code_world(4, sites, [4, 10, 16, 22])


def corridor() -> list[np.ndarray]:
    base = blank()
    base[:, :] = "#"
    legs = [1, 7, 13, 19, 25]  # rows of the two-cell legs, joined alternately at the right and left
    for i, r in enumerate(legs):
        base[r : r + 2, 1:27] = "."
        if i + 1 < len(legs):
            c = 25 if i % 2 == 0 else 1
            base[r : legs[i + 1] + 2, c : c + 2] = "."
    base[1, 1] = "S"
    base[9:11, 12:14] = "."  # the marker pocket below the second leg (which runs from right to left)
    sites = [(22, 4), (22, 10), (22, 16), (22, 22)]  # goal pockets above the last leg
    for r, c in sites:
        base[r : r + 3, c : c + 2] = "."
    out = []
    for v in range(4):
        g = base.copy()
        g[10, 12:14] = "GYCM"[v]
        for k, (r, c) in enumerate(sites):
            g[r : r + 2, c : c + 2] = "B" if k == v else "R"
        out.append(g)
    return out


def rooms() -> list[np.ndarray]:
    base = blank()
    base[13:15, :] = "#"
    base[:, 13:15] = "#"
    for sl in ((slice(13, 15), slice(5, 7)), (slice(13, 15), slice(21, 23)),
               (slice(5, 7), slice(13, 15)), (slice(21, 23), slice(13, 15))):
        base[sl] = "."  # a two-cell door in each arm of the cross
    base[2, 2] = "S"
    base[8, 7:12] = "#"  # an alcove in the start's room, open to the bottom: the marker inside
    base[8:11, 7] = "#"
    base[8:11, 11] = "#"
    sites = [(0, 26), (26, 0), (26, 26), (0, 10)]
    out = []
    for v in range(4):
        g = base.copy()
        g[9, 8:11] = "GYCM"[v]
        goals_of(g, sites, v)
        out.append(g)
    return out


def goals12() -> list[np.ndarray]:
    sites = [(1, 8), (1, 16), (1, 24), (7, 12), (7, 20), (12, 8), (12, 24), (17, 14), (20, 21),
             (24, 8), (25, 16), (25, 24)]
    out = []
    for v in range(12):
        g = blank()
        g[13, 1] = "S"
        goals_of(g, sites, v)
        block(g, 4, 0, "GYCM"[v % 4])
        block(g, 22, 0, "GYC"[v // 4])
        out.append(g)
    return out


WORLDS = {
    "code8": (code8, None, 200, "three marker bits along the bottom name one of 8 goal blocks"),
    "code8-skew": (code8, [0.30, 0.20, 0.15, 0.10, 0.10, 0.05, 0.05, 0.05], 200,
                   "code8 with non-uniform weights"),
    "code16": (code16, None, 200, "four marker bits along the bottom name one of 16 goal blocks"),
    "corridor": (corridor, None, 400, "a winding corridor, the marker in a pocket, four goal pockets at the end"),
    "rooms": (rooms, None, 200, "four rooms with one-cell doors, a goal in each, the marker in an alcove"),
    "goals12": (goals12, None, 200, "12 goals scattered, named by two marker blocks at the left edge"),
}


def files(name: str) -> dict[str, str]:
    make, weights, steps, desc = WORLDS[name]
    maps = make()
    out = {f"v{v:02d}.txt": "\n".join("".join(row) for row in g) + "\n" for v, g in enumerate(maps)}
    toml = f'description = "{desc}"\nmax_steps = {steps}\nview_size = 5\n'
    if weights is not None:
        toml += "weights = [" + ", ".join(f"{w:g}" for w in weights) + "]\n"
    out["world.toml"] = toml
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args(argv)
    bad = []
    for name in WORLDS:
        folder = OUT / name
        for fname, text in files(name).items():
            p = folder / fname
            if a.check:
                if not p.exists() or p.read_text() != text:
                    bad.append(str(p))
            else:
                folder.mkdir(parents=True, exist_ok=True)
                p.write_text(text)
    if bad:
        print("out of date:", *bad, sep="\n  ")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
