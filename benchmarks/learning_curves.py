"""Sample-efficiency curves: learned agents against env steps of training, model agents as points.

    nice -n 10 python benchmarks/learning_curves.py --worlds bw-e bw-h --seeds 0 1 2 --steps 300000

For each world and seed: ``train_policy`` (PPO, count bonus unless ``--bonus``) with checkpoints at
``--points`` evenly spaced step counts; each checkpoint is evaluated like any agent
(``mtrlx.evaluate.runner``, ``--episodes`` episodes, epsilon 0.1, evaluation seed = the training seed).
The model agents (mtrl0, mtrl-alpha, mtrl-info, strl) are points at the env steps of their random
collection (the default ``collect``: 2000 episodes, its dataset's lengths summed) with their success
and length from ``results/episodes`` (the committed evaluation); ``bayes`` (exact posterior over
the true variants, the length floor) and ``oracle`` are reference lines.

Writes ``results/learning/curves_<world>.csv`` (one row per algo, seed, checkpoint),
``results/learning/summary.csv`` (mean and 95% interval over seeds, ``mtrlx.evaluate.stats.mean_interval``),
``results/learning/model_points_<world>.csv`` and ``results/figures/learning_curves.png``.
"""

from __future__ import annotations

import argparse
import json
import time
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd

from mtrlx.data.collect import CollectConfig, collect
from mtrlx.evaluate.runner import evaluate, read_csv, world_max_steps
from mtrlx.evaluate.stats import clip_interval, mean_interval
from mtrlx.io_utils import atomic_path, atomic_write_text
from mtrlx.learned.train import TrainConfig, policy_path, train_policy
from mtrlx.registry import get_world

MODEL_AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info")
REFERENCES = ("bayes", "oracle", "strl")  # no collected data: drawn as lines


def learned_rows(world: str, seed: int, a: argparse.Namespace, runs: Path) -> list[dict]:
    w = get_world(world)
    cfg = TrainConfig(algo=a.algo, steps=a.steps, seed=seed, bonus=a.bonus)
    n = cfg.num_envs * cfg.n_steps
    points = sorted({max(n, int(round(a.steps * k / a.points / n)) * n) for k in range(1, a.points)})
    rows: list[dict] = []
    t0 = time.perf_counter()

    def on_ckpt(steps: int, path: Path) -> None:
        df = evaluate(w, a.algo, episodes=a.episodes, seed=seed, runs=runs, options={"policy": str(path)})
        rows.append({"world": world, "algo": a.algo, "bonus": a.bonus, "seed": seed, "steps": steps,
                     "success": float((df["outcome"] == "success").mean()),
                     "length": float(df["steps"].mean()), "train_seconds": _recipe(path)["train_seconds"]})
        print(json.dumps(rows[-1]), flush=True)

    out = policy_path(runs, world, a.algo, seed)
    rec = train_policy(w, cfg, out, checkpoints=points)
    for p in points:  # train_policy saved the checkpoints; evaluated after training
        on_ckpt(p, out.with_name(f"{out.stem}_steps{p}{out.suffix}"))
    on_ckpt(rec["trained_steps"], out)
    print(f"{world} seed {seed}: {rec['trained_steps']} steps trained in {rec['train_seconds']} s, "
          f"{time.perf_counter() - t0:.0f} s with evaluation", flush=True)
    return rows


def _recipe(path: Path) -> dict:
    with zipfile.ZipFile(path) as z:
        return dict(json.loads(z.read("recipe.json")))


def model_points(world: str, episodes_dir: Path) -> list[dict]:
    ds = collect(world, CollectConfig.episodes, 0, persistence=CollectConfig.persistence)
    steps = int(ds.lengths.sum())
    out = []
    for agent in (*MODEL_AGENTS, *REFERENCES):
        files = sorted(episodes_dir.glob(f"{world}__{agent}__seed*.csv"))
        if not files:
            continue
        per_seed = [read_csv(f) for f in files]
        succ = np.array([(d["outcome"] == "success").mean() for d in per_seed])
        length = np.array([d["steps"].mean() for d in per_seed])
        ms, ls, hs = mean_interval(succ)
        ml, ll, hl = mean_interval(length)
        ls, hs = clip_interval(ls, hs, (0.0, 1.0))  # intervals shown stay in the possible range
        ll, hl = clip_interval(ll, hl, (0.0, world_max_steps(world)))
        out.append({"world": world, "agent": agent, "collect_steps": steps if agent in MODEL_AGENTS else 0,
                    "seeds": len(files), "success": float(ms), "success_low": float(ls), "success_high": float(hs),
                    "length": float(ml), "length_low": float(ll), "length_high": float(hl)})
    return out


def summarize(curves: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (world, algo, steps), g in curves.groupby(["world", "algo", "steps"]):
        ms, ls, hs = mean_interval(g["success"].to_numpy())
        ml, ll, hl = mean_interval(g["length"].to_numpy())
        ls, hs = clip_interval(ls, hs, (0.0, 1.0))
        ll, hl = clip_interval(ll, hl, (0.0, world_max_steps(world)))
        vals = {"success": ms, "success_low": ls, "success_high": hs, "length": ml, "length_low": ll,
                "length_high": hl}
        rows.append({"world": world, "algo": algo, "steps": steps, "seeds": len(g),
                     **{k: float(v) for k, v in vals.items()}})
    return pd.DataFrame(rows).round(4)


def figure(summary: pd.DataFrame, points: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = list(dict.fromkeys(summary["world"]))
    fig, axes = plt.subplots(2, len(worlds), figsize=(5.5 * len(worlds), 7), squeeze=False)
    for j, world in enumerate(worlds):
        s = summary[summary["world"] == world].sort_values("steps")
        p = points[points["world"] == world]
        for i, (m, label) in enumerate((("success", "success rate"), ("length", "mean episode length"))):
            ax = axes[i, j]
            for algo, g in s.groupby("algo"):
                ax.plot(g["steps"], g[m], marker=".", label=f"{algo} + count bonus (training steps)")
                # 3 seeds give wide skewness-corrected intervals: drawn clipped to the possible range
                top = 1.0 if m == "success" else float(g[m].max() if g[m].max() > 200 else 200)
                ax.fill_between(g["steps"], g[f"{m}_low"].fillna(g[m]).clip(0, top),
                                g[f"{m}_high"].fillna(g[m]).clip(0, top), alpha=0.25)
            for _, r in p.iterrows():
                if r["agent"] in MODEL_AGENTS:
                    ax.errorbar([r["collect_steps"]], [r[m]], yerr=[[r[m] - r[f"{m}_low"]], [r[f"{m}_high"] - r[m]]],
                                fmt="o", capsize=3, label=f"{r['agent']} (collection steps)")
                else:
                    style = {"bayes": ("--", "k"), "oracle": (":", "grey"), "strl": ("-.", "tab:brown")}[r["agent"]]
                    ax.axhline(r[m], ls=style[0], color=style[1], label=f"{r['agent']} (reference, no training)")
            ax.set_xscale("log")
            ax.set_xlabel("env steps used")
            ax.set_ylabel(label)
            ax.set_title(f"{world}: {label}")
        axes[0, j].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", nargs="+", default=["bw-e", "bw-h"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=300_000)
    ap.add_argument("--points", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--algo", default="ppo")
    ap.add_argument("--bonus", default="count")
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--out", type=Path, default=Path("results/learning"))
    ap.add_argument("--episodes-dir", type=Path, default=Path("results/episodes"))
    ap.add_argument("--only-figure", action="store_true", help="Redraw from the CSVs already in --out.")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.only_figure:  # one file per world, so that worlds can run in separate processes
        for world in a.worlds:
            pts = pd.DataFrame(model_points(world, a.episodes_dir))
            atomic_write_text(a.out / f"model_points_{world}.csv", pts.round(4).to_csv(index=False))
            curves = pd.DataFrame([r for seed in a.seeds for r in learned_rows(world, seed, a, a.runs)])
            atomic_write_text(a.out / f"curves_{world}.csv", curves.to_csv(index=False))
    curves = pd.concat([pd.read_csv(p) for p in sorted(a.out.glob("curves_*.csv"))])
    pts = pd.concat([pd.read_csv(p) for p in sorted(a.out.glob("model_points_*.csv"))])
    summary = summarize(curves)
    atomic_write_text(a.out / "summary.csv", summary.to_csv(index=False))
    figure(summary, pts, Path("results/figures/learning_curves.png"))
    print(summary.to_string())


if __name__ == "__main__":
    main()
