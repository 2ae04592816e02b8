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
and provenance, and ``<out>/every_world_summary.md`` (the README's compact table and the counts its
prose cites; ``--md`` rewrites it from the CSV). Nothing here is tuned per world.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import pandas as pd

from mtrlx.data.collect import CollectConfig
from mtrlx.io_utils import atomic_write_text, provenance
from mtrlx.models.ensure import ensure_models
from mtrlx.models.vae import VAEConfig
from mtrlx.registry import get_world, worlds

AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info", "mtrl-bayes", "bayes")


def ensure_model(runs: Path, world: str, seed: int, episodes: int, vae_epochs: int | None) -> float:
    """Collect and train what (world, seed) lacks (``models.ensure``); returns the seconds it took."""
    t = time.perf_counter()
    cfg = None if vae_epochs is None else VAEConfig(epochs=vae_epochs)
    made = ensure_models(runs, get_world(world), seed, episodes=episodes, vae_config=cfg)
    return time.perf_counter() - t if made else 0.0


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


def with_ratio(df: pd.DataFrame) -> tuple[pd.DataFrame, pd.Series]:
    """``df`` with ``ratio`` (length over ``bayes``'s on the same world and seed), and ``bayes``'s
    length by (world, seed)."""
    ref = df[df["agent"] == "bayes"].set_index(["world", "seed"])["length"]
    return df.assign(ratio=[r.length / ref[(r.world, r.seed)] for r in df.itertuples()]), ref


def table(df: pd.DataFrame) -> str:
    if "fallback" not in df:  # rows from before the record existed
        df = df.assign(fallback=float("nan"))
    df, _ = with_ratio(df)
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


def summary(df: pd.DataFrame) -> str:
    """The README's compact table: per world and agent "success, x length ratio" (means over seeds),
    ``bayes``'s mean length, then the counts the prose cites, all computed here from the rows."""
    df, ref = with_ratio(df)
    agents = [a for a in AGENTS if a != "bayes" and a in set(df["agent"])]
    g = df.groupby(["world", "agent"]).agg(success=("success", "mean"), ratio=("ratio", "mean"))
    lines = ["| world | " + " | ".join(agents) + " | bayes length |", "|---|" + "---|" * len(agents) + "---:|"]
    for w in sorted(set(df["world"])):
        cells = [f"{g.loc[(w, a), 'success']:.2f}, x{g.loc[(w, a), 'ratio']:.2f}" for a in agents]
        lines.append(f"| {w} | " + " | ".join(cells) + f" | {ref[w].mean():.1f} |")
    mb = df[df["agent"] == "mtrl-bayes"]
    if len(mb):
        worst = mb.loc[mb["ratio"].idxmax()]
        fb = mb["fallback"].mean() if "fallback" in mb else float("nan")
        lines += ["", f"`mtrl-bayes` over {mb['world'].nunique()} worlds x {mb['seed'].nunique()} model seeds: success "
                  f"{mb['success'].min():.3f} at worst, mean length x{mb.groupby('world')['ratio'].mean().min():.3f}-"
                  f"x{mb.groupby('world')['ratio'].mean().max():.3f} of `bayes` per world (worst seed x{worst['ratio']:.3f}, "
                  f"{worst['world']} seed {int(worst['seed'])})"
                  + ("." if pd.isna(fb) else f", fallback share {fb:.3f} of episodes.")]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--worlds", nargs="*", default=None, help="default: every registered world")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--collect", type=int, default=CollectConfig().episodes)
    ap.add_argument("--vae-epochs", type=int, default=None)
    ap.add_argument("--runs", type=Path, default=Path("runs/every_world"))
    ap.add_argument("--out", type=Path, default=Path("results/worlds"))
    ap.add_argument("--md", action="store_true", help="only write every_world_summary.md from the CSV in --out")
    args = ap.parse_args()
    if args.md:
        atomic_write_text(args.out / "every_world_summary.md", summary(pd.read_csv(args.out / "every_world.csv")))
        return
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
    atomic_write_text(args.out / "every_world_summary.md", summary(df))
    print(f"wrote {args.out / 'every_world.csv'} and {args.out / 'every_world.md'}")


if __name__ == "__main__":
    main()
