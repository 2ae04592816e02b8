"""The field's aggregate over every registered world: IQM of normalised scores, probability of
improvement and the performance profile (``mtrlx.analysis.aggregate``), from the every-world table.

Reads ``results/worlds/every_world.csv`` (``benchmarks/every_world.py``: per world, agent and model
seed the success and mean length), runs the ``random`` reference on the same worlds and seeds (it
needs no model: the seed only sets the episodes), normalises each seed's mean per world (random =
0, bayes = 1) and writes ``results/worlds/aggregate.csv``, ``aggregate.md`` and
``performance_profile.png``. Run: ``python benchmarks/aggregate_worlds.py`` (about a minute).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from mtrlx.analysis import aggregate as ag
from mtrlx.evaluate.runner import evaluate
from mtrlx.io_utils import atomic_write_text
from mtrlx.registry import get_world

ROOT = Path(__file__).resolve().parents[1]
PAIRS = (("mtrl-alpha", "mtrl0"), ("mtrl-info", "mtrl0"), ("mtrl-bayes", "mtrl0"), ("mtrl-bayes", "mtrl-info"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", type=Path, default=ROOT / "results" / "worlds" / "every_world.csv")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "worlds")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="Bootstrap seed.")
    a = ap.parse_args()
    t = pd.read_csv(a.table)
    t["final_reward"] = t["success"] - t["failure"]
    rows = [t.rename(columns={"agent": "spec"})[["world", "spec", "seed", "length", "final_reward"]]]
    for world in sorted(t["world"].unique()):
        w = get_world(world)
        for seed in sorted(t["seed"].unique()):
            df = evaluate(w, "random", episodes=a.episodes, seed=int(seed))
            rows.append(pd.DataFrame([{"world": world, "spec": "random", "seed": int(seed),
                                       "length": float(df["steps"].mean()), "final_reward": float(df["final_reward"].mean())}]))
    sm = pd.concat(rows, ignore_index=True)
    scores = {s: ag.normalised_scores(sm, s) for s in ag.SCORES}
    scores = {s: v for s, v in scores.items() if v}
    agg = ag.aggregate_table(scores, seed=a.seed)
    imp = ag.improvement_table(scores, PAIRS, seed=a.seed)
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out / "aggregate.csv", agg.round(6).to_csv(index=False, lineterminator="\n")
                      + "\n" + imp.round(6).to_csv(index=False, lineterminator="\n"))
    n = {s: max(len(x) for x in v.values()) for s, v in scores.items()}
    md = ["# Aggregate over the registered worlds", "",
          f"From `{a.table.relative_to(ROOT) if a.table.is_relative_to(ROOT) else a.table}` "
          f"({', '.join(f'{s}: {k} worlds' for s, k in n.items())}; runs = model seeds; `random` run here with "
          f"{a.episodes} episodes per seed). Scores normalised per world: random = 0, bayes = 1. IQM = interquartile "
          "mean of all runs x worlds, 95% stratified-bootstrap interval (Agarwal et al. 2021). A world where random "
          "and bayes have the same mean cannot normalise that score and is left out of it.", "",
          *ag.markdown(agg, imp), "", "Profile: `performance_profile.png`.", ""]
    atomic_write_text(a.out / "aggregate.md", "\n".join(md))
    main_score = "score_length" if "score_length" in scores else next(iter(scores))
    ag.profile_figure(scores[main_score], a.out / "performance_profile.png",
                      title=f"Every registered world ({main_score}, {n[main_score]} worlds, 3 model seeds)")
    print("\n".join(md))


if __name__ == "__main__":
    main()
