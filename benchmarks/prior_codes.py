"""The state prior from episodes (issue 36, item 1): ``mtrl-bayes`` against ``bayes`` on hand-made code worlds.

    nice -n 10 python benchmarks/prior_codes.py --runs /tmp/prior --worlds code8 --seeds 0   # one model
    nice -n 10 python benchmarks/prior_codes.py --runs /tmp/prior                              # the table
    nice -n 10 python benchmarks/prior_codes.py --sensitivity --worlds code8                   # prior perturbed

Worlds: ``tests/worlds/<name>`` (``benchmarks/handmade_worlds.py``). Per (world, model seed): the
model is collected and trained by the default pipeline where ``--runs`` lacks it
(``ensure_models``: 2000 random walks, train-vae, train-rbm; the prior is
``mtrlx.models.prior``'s Dirichlet posterior mean), then ``bayes`` and ``mtrl-bayes`` (defaults) run
the same ``--episodes`` episodes (evaluation seed ``--eval-seed``), and so does ``mtrl-bayes`` over the
same hypotheses with the previous estimator's prior (the maximum-likelihood weights the RBM's JSON
records as ``state_prior.ml_weights``), so both estimators are compared on the same model. Columns:
mean steps, the ratio to ``bayes``, the paired difference per episode with its 95% t interval,
fallback share, the prior's range, its fitted concentration, and whether the model's hypotheses are
the variant files (scoring only: no agent reads them).

``--sensitivity``: ``bayes``'s own planner over the variant files with the prior perturbed, ``w_k
exp(sigma z_k)`` renormalised (``z ~ N(0, 1)``, ``--draws`` draws per sigma), against ``bayes`` on the
same episodes: what a prior error of a given size costs. Writes ``results/planning/prior_codes.csv``
/ ``.md`` (or ``prior_sensitivity.*``). Resumable: rows already in the CSV are kept.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "results" / "planning"
WORLDS = ROOT / "tests" / "worlds"


def paired(a: Any, b: Any) -> dict[str, float]:
    from mtrlx.evaluate.stats import t_interval

    d = b["steps"].to_numpy(float) - a["steps"].to_numpy(float)
    m, lo, hi = t_interval(d)
    base = float(a["steps"].mean())
    return {"steps": round(float(b["steps"].mean()), 3), "ratio": round(float(b["steps"].mean()) / base, 4),
            "diff": round(float(m), 3), "diff_lo": round(float(lo), 3), "diff_hi": round(float(hi), 3),
            "ratio_hi": round((base + float(hi)) / base, 4),
            "success": round(float((b["outcome"] == "success").mean()), 4)}


def variants_of(world: Any) -> np.ndarray:
    return np.stack([world.cells(v) for v in range(world.n_variants)]).astype(np.int64)


def model_rows(world: Any, runs: Path, seed: int, episodes: int, eval_seed: int, bayes_df: Any,
               estimators: tuple[str, ...] = ("episodes-dirichlet", "ml-samples")) -> list[dict[str, Any]]:
    from mtrlx.agents.mtrl_bayes import MTRLBayesAgent
    from mtrlx.evaluate.runner import evaluate
    from mtrlx.models.checkpoint import rbm_path
    from mtrlx.models.ensure import ensure_models

    c0 = time.process_time()
    ensure_models(runs, world, seed)
    train_cpu = time.process_time() - c0
    meta = json.loads(rbm_path(runs, world.name, seed).with_suffix(".json").read_text())
    sp = meta.get("state_prior") or {}
    agent = MTRLBayesAgent(world, runs=runs, seed=seed)
    cells, prior = agent.hypotheses()
    V = variants_of(world)
    # scoring only: which variant file each hypothesis equals (-1: none)
    match = [int(np.flatnonzero((V == c).all(axis=(1, 2)))[0]) if (V == c).all(axis=(1, 2)).any() else -1 for c in cells]
    right = sorted(set(match)) == list(range(world.n_variants)) and -1 not in match
    out = []
    for est, ag in (("episodes-dirichlet", agent),
                    ("ml-samples", MTRLBayesAgent(world, runs=runs, seed=seed,
                                                  hypotheses=(cells, np.asarray(sp.get("ml_weights", prior)))))):
        if est not in estimators:
            continue
        df = evaluate(world, "mtrl-bayes", episodes=episodes, seed=eval_seed, batch_size=min(500, episodes),
                      runs=runs, agent=ag)
        p = np.asarray(ag.hypotheses()[1])
        out.append({"world": world.name, "model_seed": seed, "estimator": est, "episodes": episodes,
                    "bayes_steps": round(float(bayes_df["steps"].mean()), 3), **paired(bayes_df, df),
                    "fallback_share": round(float(df["fallback"].mean()), 4),
                    "prior_min": round(float(p.min()), 4), "prior_max": round(float(p.max()), 4),
                    "concentration": round(float(sp.get("concentration", float("nan"))), 3),
                    "hypotheses": len(cells), "hypotheses_are_variants": bool(right),
                    "train_cpu_s": round(train_cpu, 1)})
    return out


def sensitivity_rows(world: Any, sigmas: list[float], draws: int, episodes: int, eval_seed: int, bayes_df: Any) -> list[dict[str, Any]]:
    from mtrlx.agents.mtrl_bayes import MTRLBayesAgent
    from mtrlx.evaluate.runner import evaluate

    V = variants_of(world)
    w = np.asarray(world.weights, dtype=np.float64)
    out = []
    for sigma in sigmas:
        rng = np.random.default_rng([int(1000 * sigma), eval_seed])
        for k in range(draws):
            p = w * np.exp(sigma * rng.standard_normal(len(w)))
            p /= p.sum()
            ag = MTRLBayesAgent(world, hypotheses=(V, p))
            df = evaluate(world, "mtrl-bayes", episodes=episodes, seed=eval_seed, batch_size=min(500, episodes), agent=ag)
            out.append({"world": world.name, "sigma": sigma, "draw": k, "episodes": episodes,
                        "max_rel_error": round(float(np.abs(p / w - 1).max()), 4),
                        "bayes_steps": round(float(bayes_df["steps"].mean()), 3), **paired(bayes_df, df)})
            print(out[-1], flush=True)
    return out


def markdown(rows: list[dict[str, Any]], cols: list[str]) -> str:
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    return head + "".join("| " + " | ".join(str(r.get(c, "")) for c in cols) + " |\n" for r in rows)


def main(argv: list[str] | None = None) -> int:
    import pandas as pd

    from mtrlx.evaluate.runner import evaluate
    from mtrlx.io_utils import atomic_path
    from mtrlx.registry import get_world

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("/tmp/prior_runs"))
    ap.add_argument("--worlds", default="code8,code8-skew,code16")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--episodes", type=int, default=3000)
    ap.add_argument("--eval-seed", type=int, default=0)
    ap.add_argument("--estimators", default="episodes-dirichlet,ml-samples",
                    help="which priors to run mtrl-bayes with (comma-separated)")
    ap.add_argument("--sensitivity", action="store_true")
    ap.add_argument("--sigmas", default="0.05,0.1,0.2,0.4")
    ap.add_argument("--draws", type=int, default=4)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    name = "prior_sensitivity" if a.sensitivity else "prior_codes"
    csv = a.out / f"{name}.csv"
    old = pd.read_csv(csv).to_dict("records") if csv.exists() else []
    rows: list[dict[str, Any]] = list(old)
    for wname in a.worlds.split(","):
        world = get_world(WORLDS / wname)
        bayes_df = evaluate(world, "bayes", episodes=a.episodes, seed=a.eval_seed, batch_size=min(500, a.episodes))
        if a.sensitivity:
            rows = [r for r in rows if r["world"] != world.name]
            rows += sensitivity_rows(world, [float(s) for s in a.sigmas.split(",")], a.draws, a.episodes,
                                     a.eval_seed, bayes_df)
        else:
            for seed in (int(s) for s in a.seeds.split(",")):
                rows = [r for r in rows if not (r["world"] == world.name and int(r["model_seed"]) == seed)]
                new = model_rows(world, a.runs, seed, a.episodes, a.eval_seed, bayes_df,
                                 tuple(a.estimators.split(",")))
                rows += new
                for r in new:
                    print({k: r[k] for k in ("world", "model_seed", "estimator", "ratio", "diff", "diff_lo",
                                             "diff_hi", "fallback_share", "prior_min", "prior_max")}, flush=True)
        a.out.mkdir(parents=True, exist_ok=True)
        df = pd.DataFrame(rows)
        with atomic_path(csv) as p:
            df.to_csv(p, index=False)
        cols = list(df.columns)
        with atomic_path(a.out / f"{name}.md") as p:
            Path(p).write_text(f"`python benchmarks/prior_codes.py{' --sensitivity' if a.sensitivity else ''}` "
                               f"(evaluation seed {a.eval_seed}; diff = paired per-episode difference in steps "
                               "against bayes, 95% t interval diff_lo..diff_hi; ratio_hi = (bayes + diff_hi) / bayes)\n\n"
                               + markdown(df.to_dict("records"), cols))
    return 0


if __name__ == "__main__":
    sys.exit(main())
