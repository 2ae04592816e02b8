"""Two readings of the paper's ``R_s = max(R_s(x), B(s))`` for MTRL-alpha, measured side by side.

As written, the bonus goes on every unseen cell, so an unseen cell a sampled map draws red is paid
``max(-1, B) = B > 0`` and stays terminal: the plan no longer avoids predicted red goals
(``bonus_goals=bonus``, the default). The other reading leaves the sampled goals' own rewards and
pays the bonus elsewhere (``bonus_goals=keep``). Both run on the same trained models (seeds) and
the same episode seeds; the difference is paired over seeds (``stats.paired_test``).

Run after ``mtrlx reproduce`` (it reuses its models): ``python benchmarks/bonus_goals.py --runs runs``.
Writes ``results/ablations/bonus_goals.csv`` and ``.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from mtrlx.evaluate.runner import evaluate
from mtrlx.evaluate.stats import paired_test
from mtrlx.io_utils import atomic_write_text
from mtrlx.registry import get_world

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--worlds", default="bw-e,bw-h")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "ablations")
    a = ap.parse_args()
    rows = []
    for world in a.worlds.split(","):
        w = get_world(world)
        for seed in (int(s) for s in a.seeds.split(",")):
            for goals in ("bonus", "keep"):
                df = evaluate(w, "mtrl-alpha", episodes=a.episodes, seed=seed, runs=a.runs,
                              options={"bonus_goals": goals})
                rows.append({"world": world, "seed": seed, "bonus_goals": goals,
                             "success": float((df["outcome"] == "success").mean()),
                             "failure": float((df["outcome"] == "failure").mean()),
                             "length": float(df["steps"].mean())})
                print(rows[-1], flush=True)
    t = pd.DataFrame(rows)
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out / "bonus_goals.csv", t.round(6).to_csv(index=False, lineterminator="\n"))
    L = ["# MTRL-alpha: the bonus on predicted goals (as written) or not", "",
         f"`python benchmarks/bonus_goals.py` ({a.episodes} episodes per model seed, seeds {a.seeds}, the "
         "reproduction's trained models, default options otherwise). Paired over seeds: keep minus as written.", "",
         "| world | metric | as written (bonus) | keep | keep - bonus [95% paired t] | p | seeds keep better / worse |",
         "| :--- | :--- | ---: | ---: | :--- | ---: | :--- |"]
    for world, g in t.groupby("world", sort=False):
        b = g[g["bonus_goals"] == "bonus"].sort_values("seed")
        k = g[g["bonus_goals"] == "keep"].sort_values("seed")
        for m in ("success", "length"):
            r = paired_test(k[m].to_numpy(), b[m].to_numpy(), tuple(int(s) for s in k["seed"]))
            better, worse = (r.above, r.below) if m == "success" else (r.below, r.above)
            L.append(f"| {world} | {m} | {np.mean(b[m]):.3f} | {np.mean(k[m]):.3f} | {r.mean:+.3f} [{r.lo:+.3f}, "
                     f"{r.hi:+.3f}] | {r.p:.2g} | {better} / {worse} |")
    L.append("")
    atomic_write_text(a.out / "bonus_goals.md", "\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
