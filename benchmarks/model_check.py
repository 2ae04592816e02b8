"""Do a world's trained posteriors decode the right maps?  One row per (world, seed).

    python benchmarks/model_check.py --runs runs --worlds bw-h,bw-e --seeds 0,1,2 [--posteriors alg1,likelihood]

For each hidden state's decoded map (nearest palette colour, start as empty) the best-matching
variant and the cells it gets wrong, split into marker cells and goal cells (cells that differ
between variants: markers are the non-terminal ones, goals the terminal ones). A model whose goal
block is wrong sends every model agent to the wrong goal, whatever its exploration.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mtrlx.agents.mtrl import load_sampler
from mtrlx.registry import get_world
from mtrlx.worlds.world import BLUE, RED


def check(world_name: str, runs: Path, seed: int, posterior: str = "alg1") -> dict[str, object]:
    w = get_world(world_name)
    truth = np.stack([w.cells(v) for v in range(w.n_variants)])  # (V, H, W)
    decisive = w.distinguishing_mask()
    goal = decisive & np.isin(truth, (RED, BLUE)).any(0)
    marker = decisive & ~goal
    cells = load_sampler(w, runs, seed, posterior).state_cells()  # (S, H, W)
    wrong = cells[:, None] != truth[None]  # (S, V, H, W)
    best = wrong.sum((2, 3)).argmin(1)  # best variant per state
    wb = wrong[np.arange(len(cells)), best]
    covered = len(set(best.tolist())) == w.n_variants
    return {
        "world": w.name, "seed": seed, "posterior": posterior, "states": len(cells), "variants_covered": covered,
        "wrong_cells": int(wb.sum()), "wrong_marker_cells": int((wb & marker).sum()),
        "wrong_goal_cells": int((wb & goal).sum()),
        # ok: every variant has a state, markers all right, at most 2 goal cells off (BW-E's corner).
        "ok": bool(covered and not (wb & marker).any() and (wb & goal).sum() <= 2),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--worlds", default="bw-h,bw-e")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--posteriors", default="alg1,likelihood", help="alg1 decodes with vae_seed<k>.pt, likelihood with the tuned one")
    args = ap.parse_args(argv)
    for wn in args.worlds.split(","):
        for s in (int(x) for x in args.seeds.split(",")):
            for post in args.posteriors.split(","):
                print(check(wn, args.runs, s, post))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
