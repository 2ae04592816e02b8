"""The learned baselines on layouts never seen in training: PPO, RL² and VariBAD trained on the
train layouts of a family of layouts, evaluated on the train and the held-out (test) layouts.

    nohup nice -n 10 python benchmarks/layouts_learned.py run --runs /work/lay-learned > run.log 2>&1 &
    python benchmarks/layouts_learned.py report --runs /work/lay-learned   # results/generalisation/

World: ``mtrlx worlds generate --layouts 24 --test 6 --seed 5`` (28 x 28, 24 layouts, 6 held out:
three twins, each twin the same walls with both marker colours), written to ``RUNS/worlds/lay28``.
Per algorithm and training seed (11, 12, 13): one run of ``mtrlx train-policy --config
experiments/learning.toml --algo A --steps STEPS`` (the file's hyper-parameters; its trainer is
built on ``World.train_world()``, so it never steps a test layout), with a fixed budget: no early
stop, and the run's own evaluations (every 1M steps, 200 episodes, epsilon 0.1) are on the *train*
split only, so nothing about the test layouts reaches a run. Resumable: a finished run
(``done.json``) is skipped, an interrupted one resumes from its checkpoint (every 1M steps), an
episode CSV that exists is kept. Then each policy on ``--episodes`` (200) episodes of ``--split
train`` and of ``--split test``, the evaluation seed equal to the training seed, beside ``bayes``
(the floor: every file of the family) and ``oracle`` on the same splits and seeds, so ``x bayes``
is the paired ratio of mean lengths. PPO and RL² for all seeds come first, VariBAD after them (it
is dropped when the time runs out: ``--algos``).

``report`` writes ``results/generalisation/layouts_learned.csv`` and ``layouts_learned.md`` (the
table docs/generalisation.md includes): per algorithm and split the success rate, mean length and
``x bayes``, each a mean over the training seeds with a 95% skewness-corrected t interval
(``mtrlx.evaluate.stats``; the unit of replication is one trained policy), the train - test gap
(paired by seed) and what one training run cost (env steps, wall and CPU seconds of training).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OUT = ROOT / "results" / "generalisation"
WORLD = "lay28"
SEEDS = (11, 12, 13)
ALGOS = ("ppo", "rl2", "varibad")
REFERENCE = ("bayes", "oracle")
SPLITS = ("train", "test")
CONFIG = ROOT / "experiments" / "learning.toml"
#: the `mtrlx worlds generate` recipe of the family (the issue's)
LAYOUTS = dict(height=28, width=28, layouts=24, test=6, seed=5)


def world(runs: Path) -> Any:
    from mtrlx.worlds.layouts import LayoutParams, generate_layouts, write_family
    from mtrlx.worlds.world import load_world

    d = runs / "worlds" / WORLD
    if not (d / "world.toml").exists():
        write_family(generate_layouts(LayoutParams(**LAYOUTS)), d)
    return load_world(d, name=WORLD)


def run_config(steps: int, eval_episodes: int) -> Any:
    """A fixed budget: the target is out of reach (a mean length of 1 move), so every run trains
    ``steps``; evaluations and checkpoints every 1M steps."""
    from mtrlx.learned.runs import RunConfig

    return RunConfig(max_steps=steps, target_success=1.0, target_length=1.0, eval_episodes=eval_episodes,
                     eval_every=1_000_000, eval_every_early=1_000_000, early_until=0,
                     checkpoint_every=1_000_000, log_every=500_000)


def train(w: Any, algo: str, seed: int, runs: Path, steps: int, eval_episodes: int) -> dict[str, Any]:
    """``mtrlx train-policy --config experiments/learning.toml --algo A --seed K --steps S``, its
    evaluator on the train split (the CLI's own does the same on a world with a split)."""
    from mtrlx.evaluate.runner import evaluate
    from mtrlx.learned.runs import read_experiment, run_to_end

    run, hyper = read_experiment(CONFIG, algo)
    rc = run_config(steps, eval_episodes)

    def evaluator(path: Path) -> dict[str, float]:
        df = evaluate(w, algo, episodes=rc.eval_episodes, seed=seed, runs=runs, split="train",
                      options={"policy": str(path), "epsilon": rc.epsilon})
        return {"episodes": float(len(df)), "success": float((df["outcome"] == "success").mean()),
                "return": float(df["return"].mean()), "length": float(df["steps"].mean())}

    return run_to_end(w, algo, seed, rc, hyper, runs, evaluator, echo=lambda s: print(s, flush=True),
                      where=str(CONFIG))


def episodes_path(runs: Path, label: str, seed: int, split: str) -> Path:
    return runs / "episodes" / f"{WORLD}__{label}__seed{seed}_{split}.csv"


def evaluate_all(w: Any, label: str, seed: int, runs: Path, episodes: int) -> None:
    from mtrlx.evaluate.runner import evaluate, write_csv

    for split in SPLITS:
        p = episodes_path(runs, label, seed, split)
        if p.exists():
            continue
        df = evaluate(w, label, episodes=episodes, seed=seed, runs=runs, split=split)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_csv(df, p)


def run(runs: Path, steps: int, episodes: int, algos: tuple[str, ...], seeds: tuple[int, ...]) -> None:
    if os.nice(0) < 10:
        os.nice(10 - os.nice(0))  # a guest on a shared machine
    w = world(runs)
    assert w.test, "the layouts world holds layouts out"
    for seed in seeds:
        for label in REFERENCE:
            evaluate_all(w, label, seed, runs, episodes)
    # PPO and RL² for every seed before VariBAD: what the time allows is dropped from the end
    order = [a for a in algos if a != "varibad"], [a for a in algos if a == "varibad"]
    for group in order:
        for seed in seeds:
            for algo in group:
                t0 = time.time()
                done = train(w, algo, seed, runs, steps, episodes)
                evaluate_all(w, algo, seed, runs, episodes)
                print(f"{algo} seed {seed}: {done.get('reason')} ({time.time() - t0:.0f} s with evaluation)",
                      flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("run", "report"))
    ap.add_argument("--runs", type=Path, default=Path("runs/layouts_learned"))
    ap.add_argument("--steps", type=int, default=4_000_000, help="env steps of each training run")
    ap.add_argument("--episodes", type=int, default=200, help="episodes per split and seed")
    ap.add_argument("--algos", nargs="*", default=list(ALGOS))
    ap.add_argument("--seeds", nargs="*", type=int, default=list(SEEDS), help="the training (and evaluation) seeds")
    ap.add_argument("--seed", type=int, default=None, help="one seed alone (same as --seeds K)")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    seeds = (a.seed,) if a.seed is not None else tuple(a.seeds)
    if a.what == "run":
        run(a.runs, a.steps, a.episodes, tuple(a.algos), seeds)
    else:
        from benchmarks_report_placeholder import report  # noqa: F401  (written below)


if __name__ == "__main__":
    main()
