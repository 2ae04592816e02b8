"""Every registered world: the model agents beside their limit ``bayes`` (issue 9's table).

    nice -n 10 python benchmarks/every_world.py [--worlds W ...] [--seeds 3] [--episodes 500]
        [--collect 2000] [--vae-epochs 40] [--runs runs/every_world] [--out results/worlds]

For each world and model seed k (0 .. seeds - 1): collect ``--collect`` random episodes (the
collector's defaults otherwise) and train the VAE + RBM with the default configs (``--vae-epochs``
overrides the VAE's epochs only), unless ``runs/.../<world>/rbm_seed<k>.pt`` is already there; then
evaluate ``mtrl0``, ``mtrl-alpha``, ``mtrl-info``, ``mtrl-bayes`` and ``bayes`` with their default
options for ``--episodes`` episodes with evaluation seed k. Writes ``<out>/every_world.csv`` (one row
per world, agent and seed) and ``<out>/every_world.md`` (means over seeds, the worst seed's success,
each agent's mean length as a ratio to ``bayes``'s on the same episodes' seeds, and ``mtrl-bayes``'s
fallback share, from the episodes' ``fallback`` record), with the command
and provenance. Nothing here is tuned per world.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import pandas as pd

from mtrlx.data.collect import CollectConfig, collect, dataset_path, save_dataset
from mtrlx.io_utils import atomic_write_text, provenance
from mtrlx.models.checkpoint import rbm_path
from mtrlx.models.train import train_models
from mtrlx.models.vae import VAEConfig
from mtrlx.registry import get_world, worlds

AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info", "mtrl-bayes", "bayes")


def ensure_model(runs: Path, world: str, seed: int, episodes: int, vae_epochs: int | None) -> float:
    """Collect and train (world, seed) unless its RBM exists; returns the seconds it took."""
    if rbm_path(runs, world, seed).exists():
        return 0.0
    t = time.perf_counter()
    w = get_world(world)
    save_dataset(collect(w, episodes, seed), dataset_path(runs, world, seed))
    cfg = VAEConfig() if vae_epochs is None else VAEConfig(epochs=vae_epochs)
    train_models(runs, w, seed, vae_config=cfg)
    return time.perf_counter() - t


def run(worlds_: list[str], seeds: int, episodes: int, runs: Path, collect_n: int, vae_epochs: int | None) -> pd.DataFrame:
    from mtrlx.evaluate.runner import evaluate

    rows = []
    for world in worlds_:
        for seed in range(seeds):
            train_s = ensure_model(runs, world, seed, collect_n, vae_epochs)
            for agent in AGENTS:
                t = time.perf_counter()
                df = evaluate(world, agent, episodes=episodes, seed=seed, runs=runs)
                rows.append({
                    "world": world, "agent": agent, "seed": seed, "episodes": len(df),
                    "success": float((df["outcome"] == "success").mean()),
                    "failure": float((df["outcome"] == "failure").mean()),
                    "timeout": float((df["outcome"] == "timeout").mean()),
                    "length": float(df["steps"].mean()),
                    # record `fallback` (mtrl-bayes only): its model's hypotheses all contradicted
                    "fallback": float(df["fallback"].mean()) if "fallback" in df else float("nan"),
                    "eval_seconds": round(time.perf_counter() - t, 2), "train_seconds": round(train_s, 1),
                })
                print(json.dumps(rows[-1]), flush=True)
    return pd.DataFrame(rows)


def table(df: pd.DataFrame) -> str:
    if "fallback" not in df:  # rows from before the record existed
        df = df.assign(fallback=float("nan"))
    ref = df[df["agent"] == "bayes"].set_index(["world", "seed"])["length"]
    df = df.assign(ratio=[r.length / ref[(r.world, r.seed)] for r in df.itertuples()])
    g = df.groupby(["world", "agent"], sort=False).agg(
        seeds=("seed", "nunique"), success=("success", "mean"), worst=("success", "min"),
        length=("length", "mean"), ratio=("ratio", "mean"), worst_ratio=("ratio", "max"),
        fallback=("fallback", "mean"))
    lines = ["| world | agent | seeds | success (mean) | success (worst seed) | length (mean) | ratio to bayes (mean) "
             "| ratio (worst seed) | fallback share |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (w, a), r in g.iterrows():
        fb = "–" if pd.isna(r.fallback) else f"{r.fallback:.3f}"  # only mtrl-bayes has a fallback
        lines.append(f"| {w} | {a} | {int(r.seeds)} | {r.success:.3f} | {r.worst:.3f} | {r.length:.2f} | {r.ratio:.3f} "
                     f"| {r.worst_ratio:.3f} | {fb} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--worlds", nargs="*", default=None, help="default: every registered world")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--collect", type=int, default=CollectConfig().episodes)
    ap.add_argument("--vae-epochs", type=int, default=None)
    ap.add_argument("--runs", type=Path, default=Path("runs/every_world"))
    ap.add_argument("--out", type=Path, default=Path("results/worlds"))
    args = ap.parse_args()
    names = args.worlds or worlds.names()
    t = time.perf_counter()
    df = run(names, args.seeds, args.episodes, args.runs, args.collect, args.vae_epochs)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "every_world.csv", df.to_csv(index=False, float_format="%.6g"))
    cmd = "python " + " ".join(shlex.quote(a) for a in ["benchmarks/every_world.py", *sys.argv[1:]])
    prov = provenance()
    md = [
        "# Every world: the model agents beside their limit `bayes`", "",
        f"Command: `{cmd}` ({time.perf_counter() - t:.0f} s; collect {args.collect} episodes, "
        f"VAE epochs {args.vae_epochs or VAEConfig().epochs}, default RBM; {args.episodes} evaluation episodes "
        f"per (world, agent, seed), evaluation seed = model seed; default agent options).", "",
        "`ratio to bayes` = the agent's mean length / `bayes`'s mean length on the same seed's episodes; "
        "`mtrl-bayes` knows the trained model only, `bayes` the variant files; `fallback share` = the share of "
        "its episodes whose model hypotheses were all contradicted, so it fell back (CSV record `fallback`).", "",
        table(df), "",
        f"Provenance: commit {prov.get('git_commit', '?')}; " + ", ".join(f"{k} {v}" for k, v in prov.items() if k != "git_commit"),
        "",
    ]
    atomic_write_text(args.out / "every_world.md", "\n".join(md))
    print(f"wrote {args.out / 'every_world.csv'} and {args.out / 'every_world.md'}")


if __name__ == "__main__":
    main()
