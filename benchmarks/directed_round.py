"""Random data vs a directed second round (``mtrlx collect --explore``) on scale-grid worlds (issue 20).

    nice -n 10 python benchmarks/directed_round.py --runs /tmp/scale20/runs --episodes 1000 --out results/scaling/directed.csv

For every generated world under ``RUNS/worlds`` whose seed-k model exists (``benchmarks/scaling.py``
made them: default collect of 2000 random episodes, default training): (1) the coverage of its random dataset and of ``--episodes`` directed episodes aimed by that
model (``mtrlx.agents.explore``), side by side (``collect.coverage_summary``: the share of samples
that saw the marker, each goal block, the marker with the variant's own good goal); (2) the
dataset and model copied to ``RUNS_directed/``, the directed episodes appended, the VAE and RBM
retrained with the default commands, and ``models.quality.quality_rows`` (held-out maps from a
fresh random collection, the ``alg1`` and ``likelihood`` posteriors) of the model before and after. One CSV row per world, seed
and posterior; rerun, a world already in the CSV is skipped (resumable). ``--md`` writes the table.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mtrlx.agents.explore import explore_round  # noqa: E402
from mtrlx.data.collect import coverage_summary, dataset_path, load_dataset  # noqa: E402
from mtrlx.io_utils import atomic_write_text, git_commit  # noqa: E402
from mtrlx.models.checkpoint import rbm_path  # noqa: E402
from mtrlx.models.quality import quality_rows  # noqa: E402
from mtrlx.models.train import train_models  # noqa: E402
from mtrlx.worlds.world import load_world  # noqa: E402

COV = ("marker", "goal_min", "marker_and_good")
Q = ("states_found", "map_acc_min", "goal_acc_min", "marker_acc_min", "informed_right", "start_share_min")


def one(world_dir: Path, runs: Path, seed: int, episodes: int) -> list[dict]:
    w = load_world(world_dir)
    before = {q["posterior"]: q for q in quality_rows(runs, w, [seed], posteriors=("alg1", "likelihood"),
                                                      train=False)}
    random_ds = load_dataset(dataset_path(runs, w.name, seed), w)
    droot = runs.parent / (runs.name + "_directed")
    (droot / w.name).mkdir(parents=True, exist_ok=True)
    for f in (runs / w.name).glob(f"*seed{seed}.*"):
        shutil.copy2(f, droot / w.name / f.name)
    t0 = time.perf_counter()
    _, both = explore_round(droot, w, seed, episodes)
    t_dir = time.perf_counter() - t0
    directed = both.meta["rounds"][-1]
    n0 = len(random_ds)
    from mtrlx.data.collect import Dataset

    part = Dataset(both.images[n0:], both.masks[n0:], both.variants[n0:], both.lengths[n0:], both.outcomes[n0:],
                   both.meta)
    c_rand, c_dir = coverage_summary(random_ds, w), coverage_summary(part, w)
    t0 = time.perf_counter()
    train_models(droot, w, seed)
    t_train = time.perf_counter() - t0
    rows = []
    for q in quality_rows(droot, w, [seed], posteriors=("alg1", "likelihood")):
        b = before[q["posterior"]]
        rows.append({"world": w.name, "size": w.shape[0], "variants": w.n_variants, "seed": seed,
                     "posterior": q["posterior"], "directed_episodes": episodes, "directed_s": round(t_dir, 1),
                     "retrain_s": round(t_train, 1),
                     **{f"random_{k}": round(c_rand[k], 3) for k in COV},
                     **{f"directed_{k}": round(c_dir[k], 3) for k in COV},
                     **{f"before_{k}": b[k] for k in Q},
                     **{f"after_{k}": q[k] for k in Q}, "commit": git_commit(), "collector": directed["collector"]})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--only", default="", help="comma-separated world names (default: every world there)")
    ap.add_argument("--out", type=Path, default=Path("results/scaling/directed.csv"))
    ap.add_argument("--md", action="store_true", help="only write OUT with .md from the CSV")
    a = ap.parse_args()
    if a.md:
        return write_md(a.out)
    done = pd.read_csv(a.out) if a.out.exists() else pd.DataFrame()
    for wd in sorted((a.runs / "worlds").iterdir()):
        for seed in map(int, a.seeds.split(",")):
            if (a.only and wd.name not in a.only.split(",")) or not rbm_path(a.runs, wd.name, seed).exists():
                continue
            if not done.empty and ((done.world == wd.name) & (done.seed == seed)).any():
                continue
            rows = one(wd, a.runs, seed, a.episodes)
            done = pd.concat([done, pd.DataFrame(rows)], ignore_index=True)
            atomic_write_text(a.out, done.to_csv(index=False))
            print(pd.DataFrame(rows).to_string(index=False), flush=True)
    write_md(a.out)


def write_md(path: Path) -> None:
    d = pd.read_csv(path)
    lines = ["| world | seed | posterior | marker+good: random / directed | goal min: random / directed "
             "| map / goal / marker / informed before -> after | start min before -> after | states found after |",
             "|---|---|---|---|---|---|---|---|"]
    for _, r in d.iterrows():
        lines.append(
            f"| {r.world} | {r.seed} | {r.posterior} | {r.random_marker_and_good:.3f} / {r.directed_marker_and_good:.3f} "
            f"| {r.random_goal_min:.3f} / {r.directed_goal_min:.3f} "
            f"| {r.before_map_acc_min:.3f} / {r.before_goal_acc_min:.3f} / {r.before_marker_acc_min:.3f} / "
            f"{r.before_informed_right:.3f} -> {r.after_map_acc_min:.3f} / {r.after_goal_acc_min:.3f} / "
            f"{r.after_marker_acc_min:.3f} / {r.after_informed_right:.3f} "
            f"| {r.before_start_share_min:.3f} -> {r.after_start_share_min:.3f} | {int(r.after_states_found)} |")
    atomic_write_text(path.with_suffix(".md"), "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
