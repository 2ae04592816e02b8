"""``mtrl-bayes`` on every world of the scale grid, each with its own model trained by the defaults.

    nice -n 10 python benchmarks/mtrl_bayes_grid.py --runs /tmp/mbgrid      # 28 / 56 / 112 x 2-16 x 3 markers
    nice -n 10 python benchmarks/mtrl_bayes_grid.py --runs /tmp/mbgrid --sizes 112 &   # a second process
    nice -n 10 python benchmarks/mtrl_bayes_grid.py --md                    # the table from the CSV only

The worlds are those of ``bayes_grid.py`` (``marker-goals`` family, seed ``--seed``, generated into
``RUNS/worlds``). For each, the model is collected and trained with the default commands where
``RUNS`` lacks it (``mtrlx.models.ensure.ensure_models``: 2000 random walks, ``train-vae``,
``train-rbm``; the model is told nothing of the variant count) and ``mtrl-bayes`` runs ``--episodes``
episodes with its defaults (``planner=auto``) on the episode seeds ``bayes_grid.py`` used, so its
mean steps can be read against ``bayes``'s row of ``results/planning/bayes_grid.csv``. Per world:
the hypotheses the model decoded, the planner each episode used, the share of episodes that fell
back (all hypotheses contradicted: the model was wrong there), mean steps against ``bayes``,
success, training CPU seconds and the evaluation's CPU seconds. Resumable: rows already in the CSV
are kept, and processes that share it take turns writing (a file lock), so the grid can be split
between processes by ``--sizes``. Writes ``results/planning/mtrl_bayes_grid.csv`` and ``.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from planning_scale import grid_args, grid_worlds  # noqa: E402  (the grid as the planning benchmarks build it)

OUT = ROOT / "results" / "planning"
KEY = ["size", "variants", "marker"]


def run(world: Any, runs: Path, model_seed: int, episodes: int, explore: int = 0) -> dict[str, Any]:
    from mtrlx.agents.mtrl_bayes import MTRLBayesAgent
    from mtrlx.evaluate.runner import evaluate
    from mtrlx.models.ensure import ensure_models

    c0 = time.process_time()
    ensure_models(runs, world, model_seed)
    if explore:
        directed_round(runs, world, model_seed, explore)
    train_cpu = time.process_time() - c0
    c1 = time.process_time()
    agent = MTRLBayesAgent(world, runs=runs, seed=model_seed)
    df = evaluate(world, "mtrl-bayes", episodes=episodes, seed=0, batch_size=min(100, episodes),
                  runs=runs, agent=agent)
    cpu = time.process_time() - c1
    return {
        "hypotheses": int(len(agent.hypotheses()[0])),
        "planner_used": "+".join(sorted(set(df["planner_used"].astype(str)))),
        "fallback_share": round(float(df["fallback"].mean()), 3),
        "steps": round(float(df["steps"].mean()), 3),
        "success": round(float((df["outcome"] == "success").mean()), 3),
        "train_cpu_s": round(train_cpu, 1), "eval_cpu_s": round(cpu, 1), "directed_episodes": explore,
    }


def directed_round(runs: Path, world: Any, seed: int, episodes: int) -> None:
    """``mtrlx collect --explore EPISODES`` then ``train-vae``, once per model: skipped when the
    dataset already holds a directed round whose model was retrained on it (so a killed run resumes)."""
    import json

    from mtrlx.agents.explore import explore_round
    from mtrlx.data.collect import dataset_path, load_dataset
    from mtrlx.models.checkpoint import json_path, rbm_path, sha256
    from mtrlx.models.train import train_models

    dp = dataset_path(runs, world.name, seed)
    if len(load_dataset(dp, world).meta.get("rounds") or []) < 2:
        explore_round(runs, world, seed, episodes)
    if json.loads(json_path(rbm_path(runs, world.name, seed)).read_text()).get("dataset_sha256") != sha256(dp):
        train_models(runs, world, seed)


def table(m: Any) -> str:
    """The rows of ``m`` (the CSV with ``bayes_steps`` merged in, NaN where bayes_grid lacks the world)."""
    import pandas as pd

    lines = ["| size | variants | marker | directed round | hypotheses | planner used | fallback share | mean steps | bayes "
             "| x bayes | success | train CPU s | eval CPU s |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    m = m.assign(directed_episodes=m["directed_episodes"].fillna(0).astype(int))  # rows from before the option: none
    for r in m.sort_values(KEY).itertuples():
        ratio = "" if pd.isna(r.bayes_steps) else f"{r.steps / r.bayes_steps:.3f}"
        bs = "" if pd.isna(r.bayes_steps) else f"{r.bayes_steps:.2f}"
        directed = str(r.directed_episodes) if r.directed_episodes else "no"
        lines.append(f"| {r.size} | {r.variants} | {r.marker} | {directed} | {r.hypotheses} | {r.planner_used} | "
                     f"{r.fallback_share:.2f} | {r.steps:.2f} | {bs} | {ratio} | {r.success:.2f} | {r.train_cpu_s:.0f} | "
                     f"{r.eval_cpu_s:.1f} |")
    return "\n".join(lines) + "\n"


def write(out: Path, episodes: int, seed: int, grid: list[tuple[int, int, str]]) -> str:
    import pandas as pd

    from mtrlx.io_utils import atomic_write_text

    df = pd.read_csv(out / "mtrl_bayes_grid.csv")
    bayes = pd.read_csv(out / "bayes_grid.csv")
    m = df.merge(bayes[KEY + ["steps"]].rename(columns={"steps": "bayes_steps"}), on=KEY, how="left")
    md = table(m)
    have = set(zip(df["size"], df["variants"], df["marker"], strict=True))
    missing = [f"{z} x {v} {m}" for z, v, m in grid if (z, v, m) not in have]
    if missing:
        md += f"\nNot run ({len(missing)} of {len(grid)} worlds): {', '.join(missing)}.\n"
    worst = df["fallback_share"].max()
    clean = m[(m["fallback_share"] == 0) & m["bayes_steps"].notna()]
    r = clean["steps"] / clean["bayes_steps"]
    rest = m[m["fallback_share"] > 0]
    md += (f"\nSuccess at least {df['success'].min():.2f}; no fallback on {len(clean)} of {len(df)} worlds, where "
           f"mean steps are x{r.min():.3f}-x{r.max():.3f} of `bayes`'s"
           + ("; the rest: " + ", ".join(f"{x.size} x {x.variants} {x.marker} {x.fallback_share:.2f}"
                                       for x in rest.itertuples()) if len(rest) else "")
           + ".\n")
    atomic_write_text(
        out / "mtrl_bayes_grid.md",
        f"**`mtrl-bayes` on the scale grid** ({episodes} episodes per world, family seed {seed}, one model per world)\n\n"
        + md + f"\n{len(df)} worlds; fallback share at most {worst:.2f}. x bayes: mean steps over `bayes`'s on the "
        "same episode seeds (`bayes_grid.csv`); fallback share: episodes whose model hypotheses were all "
        "contradicted; train CPU s: collect + train-vae + train-rbm (and the directed round with its retraining, where the row has "
        "one) where the model was made in this run (0: reused).\n")
    return md


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    grid_args(ap)  # bayes_grid.py's grid, so the rows pair with its
    ap.add_argument("--model-seed", type=int, default=0)
    ap.add_argument("--runs", type=Path, default=Path("runs/mtrl_bayes_grid"))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--explore", type=int, default=0, metavar="N",
                    help="give each model trained here a directed round of N episodes (collect --explore N, then "
                         "train-vae) before it is evaluated; the row records N")
    ap.add_argument("--md", action="store_true", help="only write the .md from the CSV")
    a = ap.parse_args(argv)

    import pandas as pd

    from mtrlx.io_utils import atomic_path, file_lock

    csv = a.out / "mtrl_bayes_grid.csv"
    if not a.md:
        a.out.mkdir(parents=True, exist_ok=True)
        for size, v, marker, w in grid_worlds(a.runs / "worlds", a.sizes, a.variants, a.markers.split(","), a.seed):
            with file_lock(str(csv) + ".lock"):
                done = pd.read_csv(csv) if csv.exists() else pd.DataFrame(columns=KEY)
            if ((done["size"] == size) & (done["variants"] == v) & (done["marker"] == marker)).any():
                continue
            r = {"size": size, "variants": v, "marker": marker, "world": w.name, **run(w, a.runs, a.model_seed, a.episodes, a.explore)}
            print(r, flush=True)
            with file_lock(str(csv) + ".lock"):
                done = pd.read_csv(csv) if csv.exists() else pd.DataFrame()
                with atomic_path(csv) as p:
                    pd.concat([done, pd.DataFrame([r])]).sort_values(KEY).to_csv(p, index=False, lineterminator="\n")
    grid = [(z, v, m) for z in a.sizes for v in a.variants for m in a.markers.split(",")]
    print(write(a.out, a.episodes, a.seed, grid))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
