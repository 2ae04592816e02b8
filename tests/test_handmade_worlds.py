"""The hand-made worlds of tests/worlds/ load, are what benchmarks/handmade_worlds.py writes, and read as stated."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from mtrlx.worlds.cells import BLUE, CYAN, GREEN, MAGENTA, RED, YELLOW
from mtrlx.worlds.world import load_world

ROOT = Path(__file__).resolve().parent.parent
WORLDS = ROOT / "tests" / "worlds"


def test_folders_are_what_the_script_writes() -> None:
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "handmade_worlds.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_code8_reads_three_bits_naming_the_blue_goal() -> None:
    w = load_world(WORLDS / "code8")
    assert w.shape == (28, 28) and w.n_variants == 8 and np.allclose(w.weights, 1 / 8)
    sites = [(r, c) for r in (8, 16) for c in (2, 9, 17, 24)]
    for v in range(8):
        cells = w.cells(v)
        bits = [cells[25, 6] == YELLOW, cells[25, 13] == MAGENTA, cells[25, 20] == YELLOW]
        assert cells[25, 6] in (GREEN, YELLOW) and cells[25, 13] in (CYAN, MAGENTA) and cells[25, 20] in (GREEN, YELLOW)
        assert sum(int(b) << k for k, b in enumerate(bits)) == v
        goal = [cells[r : r + 2, c : c + 2] for r, c in sites]
        assert [bool((g == BLUE).all()) for g in goal] == [k == v for k in range(8)]
        assert all((g == RED).all() for k, g in enumerate(goal) if k != v)


def test_the_other_kinds_load() -> None:
    got = {p.name: load_world(p) for p in sorted(WORLDS.iterdir()) if p.is_dir()}
    made = {"code16": 16, "code8": 8, "code8-skew": 8, "corridor": 4, "goals12": 12, "rooms": 4}
    # benchmarks/handmade_worlds.py's worlds (others beside them are other tests' hand-made worlds)
    assert {k: got[k].n_variants for k in made if k in got} == made
    assert np.allclose(got["code8-skew"].weights, [0.30, 0.20, 0.15, 0.10, 0.10, 0.05, 0.05, 0.05])
    assert got["corridor"].max_steps == 400
