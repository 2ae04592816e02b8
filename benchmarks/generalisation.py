"""The generalisation table: every agent on the train and the held-out (test) variants of
compositional worlds, models and policies trained on the train variants only.

    nice -n 10 python benchmarks/generalisation.py run --runs /tmp/gen     # resumable, CSVs per run
    python benchmarks/generalisation.py report --runs /tmp/gen            # results/generalisation/

Worlds: two generated families (``mtrlx worlds generate --factors 3 --test 2 --seed 1`` and
``--factors 4 --test 3 --seed 1``, 28 x 40, written to ``RUNS/worlds``) and the hand-made
``tests/worlds/comp3`` (28 x 40) and ``comp3b`` (24 x 36). Per world and model seed (11, 12, 13):
the default pipeline (``ensure_models``: 2000 random walks on the train variants, ``train-vae``,
``train-rbm``), then each agent on ``--episodes`` episodes of ``--split train`` and of ``--split
test`` (evaluation seed = the model seed, so every agent of a seed meets the same episodes and
``x bayes`` is paired). ``mtrl-bayes [states only]`` is ``mtrl-bayes`` on the model's hidden states
without composing (``PosteriorSampler(compose=False)``), the ablation of ``mtrlx.models.factors``.
PPO and RL² (``train-policy`` defaults but ``--steps``, 500k) train on the train variants of the
generated K = 3 world (one world: each run took ~5 minutes of the loaded 2-core machine).
``--episodes`` (100) per split for the planning and learned agents, ``--sample-episodes`` (40; the
first seed of gen-k3, gen-k4: 100) for the agents that sample maps and replan by value iteration. Each run's guard: the dataset holds no held-out variant.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OUT = ROOT / "results" / "generalisation"
SEEDS = (11, 12, 13)
MODEL_AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info", "mtrl-bayes", "mtrl-bayes [states only]")
LEARNED = ("ppo", "rl2")
REFERENCE = ("bayes", "oracle")
LEARNED_WORLDS = ("gen-k3",)
#: Agents that sample maps and run value iteration at every replan: fewer episodes (CPU).
SAMPLING = ("mtrl0", "mtrl-alpha", "mtrl-info")


def worlds(runs: Path) -> dict[str, Path]:
    from mtrlx.agents.floors import generate_compositional
    from mtrlx.worlds.compose import ComposeParams

    out = {}
    for name, k, n in (("gen-k3", 3, 2), ("gen-k4", 4, 3)):
        d = runs / "worlds" / name
        if not (d / "world.toml").exists():
            generate_compositional(ComposeParams(height=28, width=40, factors=k, test=n, seed=1), d)
        out[name] = d
    for name in ("comp3", "comp3b"):
        out[name] = ROOT / "tests" / "worlds" / name
    return out


def _agent(world: Any, label: str, runs: Path, seed: int) -> Any:
    from mtrlx.evaluate.runner import make_agent

    if label == "mtrl-bayes [states only]":
        from mtrlx.agents.mtrl_bayes import MTRLBayesAgent
        from mtrlx.models.sampler import PosteriorSampler

        return MTRLBayesAgent(world, sampler=PosteriorSampler.load(runs, world, seed, compose=False), runs=runs, seed=seed)
    return make_agent(world, label, runs=runs, seed=seed, options={})


def run(runs: Path, episodes: int, sample_episodes: int, steps: int, only: list[str] | None,
        seeds: tuple[int, ...] = SEEDS) -> None:
    from mtrlx.data.collect import dataset_path, load_dataset
    from mtrlx.evaluate.runner import evaluate, write_csv
    from mtrlx.models.ensure import ensure_models
    from mtrlx.worlds.world import load_world

    for name, folder in worlds(runs).items():
        if only and name not in only:
            continue
        w = load_world(folder, name=name)
        for seed in seeds:
            t0 = time.time()
            ensure_models(runs, w, seed)
            ds = load_dataset(dataset_path(runs, name, seed), w)
            assert not set(ds.meta["variant_names"]) & set(w.test), "training data hold a test variant"
            assert len(ds.meta["variant_names"]) == w.n_variants - len(w.test)
            labels = list(REFERENCE) + list(MODEL_AGENTS)
            if name in LEARNED_WORLDS:
                labels += _train_learned(runs, w, seed, steps)
            for label in labels:
                for split in ("train", "test"):
                    p = runs / "episodes" / f"{name}__{label.replace(' ', '_')}__seed{seed}_{split}.csv"
                    if p.exists():
                        continue
                    n = sample_episodes if label in SAMPLING else episodes
                    df = evaluate(w, label.split(" ")[0], episodes=n, seed=seed, runs=runs, split=split,
                                  agent=_agent(w, label, runs, seed))
                    df.insert(1, "label", label)
                    p.parent.mkdir(parents=True, exist_ok=True)
                    write_csv(df, p)
            print(f"{name} seed {seed}: {time.time() - t0:.0f} s", flush=True)


def _train_learned(runs: Path, w: Any, seed: int, steps: int) -> list[str]:
    from mtrlx.learned.rl2 import RL2Config, train_rl2
    from mtrlx.learned.train import TrainConfig, policy_path, train_policy

    for algo in LEARNED:
        p = policy_path(runs, w.name, algo, seed)
        if p.exists():
            continue
        if algo == "rl2":
            train_rl2(w, RL2Config(steps=steps, seed=seed), p)
        else:
            train_policy(w, TrainConfig(algo="ppo", steps=steps, seed=seed), p)
    return list(LEARNED)


def table(runs: Path, pattern: str = "*.csv") -> pd.DataFrame:
    """Per (world, agent, split): the rates over the seeds of the episode CSVs ``pattern`` names (each
    world's ``bayes`` among them: ``x bayes`` is paired)."""
    from mtrlx.evaluate.stats import clip_interval, mean_interval

    files = sorted((runs / "episodes").glob(pattern))
    df = pd.concat([pd.read_csv(f) for f in files], ignore_index=True)
    df["ok"] = (df["outcome"] == "success").astype(float)
    if "fallback" not in df.columns:
        df["fallback"] = np.nan
    per = df.groupby(["world", "label", "split", "seed"]).agg(
        success=("ok", "mean"), length=("steps", "mean"), fallback=("fallback", "mean"),
        episodes=("ok", "size")).reset_index()
    ref = per[per["label"] == "bayes"].set_index(["world", "split", "seed"])["length"]
    per["x_bayes"] = per["length"].to_numpy() / ref.loc[list(zip(per["world"], per["split"], per["seed"],
                                                                 strict=True))].to_numpy()
    rows = []
    for (world, label, split), g in per.groupby(["world", "label", "split"], sort=False):
        row: dict[str, Any] = {"world": world, "agent": label, "split": split, "seeds": len(g),
                               "episodes": int(g["episodes"].sum())}
        for m in ("success", "length", "x_bayes", "fallback"):
            x = g[m].to_numpy(float)
            if np.isnan(x).all():
                row[m] = row[f"{m}_lo"] = row[f"{m}_hi"] = np.nan
                continue
            mean, lo, hi = mean_interval(x)
            bounds = (0.0, 1.0) if m in ("success", "fallback") else (0.0, np.inf)
            lo, hi = clip_interval(float(lo), float(hi), bounds)
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = float(mean), float(lo), float(hi)
        rows.append(row)
    t = pd.DataFrame(rows)
    order = {a: i for i, a in enumerate(REFERENCE + MODEL_AGENTS + LEARNED)}
    t = t.sort_values(["world", "agent", "split"], key=lambda s: s.map(order) if s.name == "agent" else s,
                      kind="stable").reset_index(drop=True)
    verdict = []
    for _, r in t.iterrows():
        if r["split"] != "test" or r["agent"] in REFERENCE:
            verdict.append("")
            continue
        ok = r["success"] >= 0.95 and r["x_bayes"] <= 1.10
        verdict.append("generalises" if ok else
                       f"does not generalise (test success {r['success']:.2f}, x{r['x_bayes']:.2f} bayes)")
    t["verdict"] = verdict
    return t.round(4)


def composition(runs: Path) -> pd.DataFrame:
    """Per world and model seed: the model's hidden states, the composed hypotheses, the factors
    found, and how many held-out variants' maps are among the hypotheses, cell for cell."""
    from mtrlx.models.sampler import PosteriorSampler
    from mtrlx.worlds.world import load_world

    rows = []
    for name, folder in worlds(runs).items():
        w = load_world(folder, name=name)
        truth = np.stack([w.cells(v) for v in range(w.n_variants)])
        for seed in SEEDS:
            try:
                s = PosteriorSampler.load(runs, w, seed)
            except Exception:  # not trained (yet)
                continue
            cells, _ = s.hypotheses()
            fac = s.factoring
            found = [n for v, n in enumerate(w.variant_names) if (cells == truth[v]).all((1, 2)).any()]
            rows.append({"world": name, "seed": seed, "states": len(s._decoded()[1]), "hypotheses": len(cells),
                         "factors": getattr(fac, "n_factors", 0), "why_not": getattr(fac, "reason", ""),
                         "train_maps_exact": sum(n not in w.test for n in found),
                         "train_variants": w.n_variants - len(w.test),
                         "held_out_maps_exact": sum(n in w.test for n in found), "held_out": len(w.test)})
    return pd.DataFrame(rows)


def markdown(t: pd.DataFrame) -> str:
    def cell(r: pd.Series, m: str, nd: int) -> str:
        if pd.isna(r[m]):
            return "–"
        return f"{r[m]:.{nd}f} [{r[f'{m}_lo']:.{nd}f}, {r[f'{m}_hi']:.{nd}f}]"

    out = ["| world | agent | split | success | mean length | x bayes | fallback | verdict |",
           "|---|---|---|---|---|---|---|---|"]
    for _, r in t.iterrows():
        out.append(f"| {r['world']} | {r['agent']} | {r['split']} | {cell(r, 'success', 3)} | {cell(r, 'length', 1)} "
                   f"| {cell(r, 'x_bayes', 3)} | {cell(r, 'fallback', 3)} | {r['verdict']} |")
    return "\n".join(out) + "\n"


def figure(t: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ws = list(dict.fromkeys(t["world"]))
    fig, axes = plt.subplots(len(ws), 2, figsize=(13, 2.7 * len(ws)), squeeze=False)
    for row, w in zip(axes, ws, strict=True):
        g = t[(t["world"] == w) & (t["agent"] != "bayes")]
        agents = list(dict.fromkeys(g["agent"]))
        x = np.arange(len(agents))
        for ax, m, top in ((row[0], "success", 1.05), (row[1], "x_bayes", None)):
            for j, (split, colour) in enumerate((("train", "#4c72b0"), ("test", "#dd8452"))):
                s = g[g["split"] == split].set_index("agent").reindex(agents)
                val = s[m].to_numpy(float)
                err = np.abs(np.vstack([val - s[f"{m}_lo"].to_numpy(float), s[f"{m}_hi"].to_numpy(float) - val]))
                ax.bar(x + (j - 0.5) * 0.38, val, 0.38, yerr=np.nan_to_num(err), color=colour, label=split, capsize=2)
            ax.set_xticks(x, [a.replace(" [", "\n[") for a in agents], fontsize=7)
            if top:
                ax.set_ylim(0, top)
            else:
                ax.axhline(1.0, color="k", lw=0.8)
                ax.set_ylim(0, min(4.5, float(np.nanmax(g[m])) * 1.15))
            ax.set_ylabel("success" if m == "success" else "mean length / bayes")
            ax.set_title(f"{w}: {'success' if m == 'success' else 'length x bayes (paired)'}, train vs held-out "
                         "variants, 3 model seeds", fontsize=8)
            ax.legend(fontsize=7)
    fig.tight_layout()
    from mtrlx.io_utils import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def report(runs: Path) -> None:
    from mtrlx.io_utils import atomic_write_text

    t = table(runs)
    c = composition(runs)
    OUT.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT / "table.csv", t.to_csv(index=False))
    atomic_write_text(OUT / "composition.csv", c.to_csv(index=False))
    cm = ["| world | seed | hidden states | hypotheses | factors | train maps exact | held-out maps exact | nothing composed because |",
          "|---|---|---|---|---|---|---|---|"]
    cm += [f"| {r.world} | {r.seed} | {r.states} | {r.hypotheses} | {r.factors} | {r.train_maps_exact} of "
           f"{r.train_variants} | {r.held_out_maps_exact} of {r.held_out} | {r.why_not} |" for r in c.itertuples()]
    atomic_write_text(OUT / "table.md", markdown(t) + "\n" + "\n".join(cm) + "\n")
    figure(t, OUT / "generalisation.png")
    print(markdown(t))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("run", "report"))
    ap.add_argument("--runs", type=Path, default=Path("runs/generalisation"))
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--sample-episodes", type=int, default=40, help="episodes of mtrl0, mtrl-alpha, mtrl-info")
    ap.add_argument("--steps", type=int, default=500_000, help="PPO / RL2 env steps")
    ap.add_argument("--worlds", nargs="*", default=None)
    ap.add_argument("--seeds", nargs="*", type=int, default=list(SEEDS), help="a subset, to split the work")
    a = ap.parse_args()
    if a.what == "run":
        run(a.runs, a.episodes, a.sample_episodes, a.steps, a.worlds, tuple(a.seeds))
    else:
        report(a.runs)


if __name__ == "__main__":
    main()
