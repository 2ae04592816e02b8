"""The learned baselines on layouts never seen in training: PPO, RL² and VariBAD trained on the
train layouts of a family of layouts, evaluated on the train and the held-out (test) layouts.

    nohup nice -n 10 python benchmarks/layouts_learned.py run --runs /work/lay-learned > run.log 2>&1 &
    nice -n 10 python benchmarks/layouts_learned.py run --runs /work/lay-learned --algos rl2 varibad --continue-to 8000000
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
is dropped when the time runs out: ``--algos``). ``--continue-to N`` then continues each finished
run of ``--algos`` from its last checkpoint to N env steps, in a copy (``RUNS/to<N>``: the fixed
budget's run stays as it was), and evaluates it the same way; ``report`` gives those policies their
own rows (``rl2 to 8M``).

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
LAYOUTS: dict[str, Any] = dict(height=28, width=28, layouts=24, test=6, seed=5)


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


def run(runs: Path, steps: int, episodes: int, algos: tuple[str, ...], seeds: tuple[int, ...],
        continue_to: int | None = None) -> None:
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
    if continue_to:
        for seed in seeds:
            for algo in algos:
                longer(w, algo, seed, runs, continue_to, episodes)


def longer(w: Any, algo: str, seed: int, runs: Path, steps: int, episodes: int) -> None:
    """The finished run continued from its last checkpoint to ``steps`` in ``RUNS/to<steps>`` (a copy:
    the fixed-budget run stays as it is): the same training, bit for bit, only longer."""
    import shutil

    from mtrlx.learned.runs import run_paths

    src, dst = run_paths(runs, WORLD, algo, seed), run_paths(runs / f"to{steps}", WORLD, algo, seed)
    if not dst["dir"].exists():
        if not src["done"].is_file():
            raise SystemExit(f"{src['dir']}: not finished; run the fixed budget first")
        tmp = dst["dir"].with_name(dst["dir"].name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src["dir"], tmp, ignore=shutil.ignore_patterns("policies", "done.json", "tb"))
        tmp.rename(dst["dir"])
    t0 = time.time()
    done = train(w, algo, seed, runs / f"to{steps}", steps, episodes)
    evaluate_all(w, algo, seed, runs / f"to{steps}", episodes)
    print(f"{algo} seed {seed} to {steps:,}: {done.get('reason')} ({time.time() - t0:.0f} s with evaluation)", flush=True)


def budget_roots(runs: Path) -> list[tuple[str, Path]]:
    """``("", RUNS)`` and, per continuation, ``(" to 8M", RUNS/to8000000)``: the label suffix of its rows."""
    roots = [("", runs)]
    for d in sorted(runs.glob("to*"), key=lambda d: int(d.name[2:]) if d.name[2:].isdigit() else -1):
        if d.name[2:].isdigit() and (d / "episodes").is_dir():
            roots.append((f" to {int(d.name[2:]) / 1e6:g}M", d))
    return roots


def learned(labels: Any) -> list[str]:
    """The learned agents' labels present, by algorithm then budget."""
    lab = [a for a in dict.fromkeys(labels) if a not in REFERENCE]
    return sorted(lab, key=lambda a: (ALGOS.index(a.split(" ")[0]) if a.split(" ")[0] in ALGOS else 99, len(a), a))


def costs_of(runs: Path) -> dict[tuple[str, int], dict[str, Any]]:
    """Each finished run's ``done.json``: env steps, training wall and CPU seconds (evaluations excluded)."""
    from mtrlx.learned.runs import run_paths

    out = {}
    for suffix, root, algo, seed in ((s, r, a, k) for s, r in budget_roots(runs) for a in ALGOS for k in SEEDS):
        paths = run_paths(root, WORLD, algo, seed)
        if paths["done"].is_file():
            d = json.loads(paths["done"].read_text())
            log = pd.read_csv(paths["log"])
            ev = log[(log["kind"] == "eval") & (log["success"] >= 0.95)]
            d["first_095"] = int(ev["steps"].iloc[0]) if len(ev) else None  # the run's train-split evaluations
            out[(algo + suffix, seed)] = d
    return out


def _interval(x: np.ndarray, bounds: tuple[float, float]) -> tuple[float, float, float]:
    from mtrlx.evaluate.stats import clip_interval, mean_interval

    x = x[np.isfinite(x)]
    if not len(x):
        return (np.nan, np.nan, np.nan)
    if len(x) == 1:  # one trained policy: a mean, no interval
        return (float(x[0]), np.nan, np.nan)
    mean, lo, hi = mean_interval(x)
    lo, hi = clip_interval(float(lo), float(hi), bounds)
    return float(mean), float(lo), float(hi)


def per_seed(df: pd.DataFrame) -> pd.DataFrame:
    """Per agent, split and seed: success rate, mean length and the paired ratio to ``bayes``'s
    mean length on the same split and seed (the same episodes: evaluation seed = training seed)."""
    df = df.assign(ok=(df["outcome"] == "success").astype(float))
    per = df.groupby(["agent", "split", "seed"]).agg(success=("ok", "mean"), length=("steps", "mean"),
                                                      episodes=("ok", "size")).reset_index()
    ref = per[per["agent"] == "bayes"].set_index(["split", "seed"])["length"]
    keys = list(zip(per["split"], per["seed"], strict=True))
    per["x_bayes"] = [r / ref[k] if k in ref.index else np.nan for r, k in zip(per["length"], keys, strict=True)]
    return per


def table(df: pd.DataFrame, costs: dict[tuple[str, int], dict[str, Any]], max_steps: float = np.inf) -> pd.DataFrame:
    """Per agent and split: means over seeds with 95% intervals; on the test row the gap to the
    train row, paired by seed (``held_out_drop`` = train - test success, ``x_bayes_gap`` = test - train: both
    positive where the held-out layouts are worse), and the training cost (mean over seeds)."""
    per = per_seed(df)
    rows = []
    order = {a: i for i, a in enumerate(list(REFERENCE) + learned(per["agent"]))}
    for (agent, split), g in sorted(per.groupby(["agent", "split"]),
                                    key=lambda kv: (order[kv[0][0]], SPLITS.index(kv[0][1]))):
        row: dict[str, Any] = {"world": WORLD, "agent": agent, "split": split, "seeds": len(g),
                               "episodes": int(g["episodes"].sum())}
        for m, bounds in (("success", (0.0, 1.0)), ("length", (0.0, max_steps)), ("x_bayes", (0.0, np.inf))):
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = _interval(g[m].to_numpy(float), bounds)
        other = per[(per["agent"] == agent) & (per["split"] == "train")].set_index("seed")
        for m, sign in (("success", 1.0), ("x_bayes", -1.0)):
            gap = np.nan, np.nan, np.nan
            if split == "test":
                both = g.merge(other[[m]].add_suffix("_train"), left_on="seed", right_index=True)
                gap = _interval(sign * (both[f"{m}_train"] - both[m]).to_numpy(float),
                                (-1.0, 1.0) if m == "success" else (-np.inf, np.inf))
            # the success gap is named apart from the rates: it is a difference, in [-1, 1]
            name = "held_out_drop" if m == "success" else f"{m}_gap"
            row[name], row[f"{name}_lo"], row[f"{name}_hi"] = gap
        done = [costs[(agent, s)] for s in g["seed"] if (agent, s) in costs]
        row["train_env_steps"] = float(np.mean([d["steps"] for d in done])) if done else np.nan
        row["train_wall_s"] = float(np.mean([d["train_seconds"] for d in done])) if done else np.nan
        row["train_cpu_s"] = float(np.mean([d["cpu_seconds"] for d in done])) if done else np.nan
        verdict = ""
        if split == "test" and agent not in REFERENCE:
            ok = row["success"] >= 0.95 and row["x_bayes"] <= 1.10
            verdict = "generalises" if ok else (
                f"does not generalise (test success {row['success']:.2f}, x{row['x_bayes']:.2f} bayes)")
        row["verdict"] = verdict
        rows.append(row)
    return pd.DataFrame(rows).round(4)


def _cell(r: pd.Series, m: str, nd: int) -> str:
    if pd.isna(r[m]):
        return "–"
    x, lo, hi = (round(float(r[k]), nd) + 0.0 for k in (m, f"{m}_lo", f"{m}_hi"))  # + 0.0: no "-0.000"
    return f"{x:.{nd}f}" if pd.isna(lo) else f"{x:.{nd}f} [{lo:.{nd}f}, {hi:.{nd}f}]"


def markdown(t: pd.DataFrame, df: pd.DataFrame, costs: dict[tuple[str, int], dict[str, Any]], steps: str) -> str:
    per = per_seed(df)
    out = [f"World `{WORLD}` (`mtrlx worlds generate --layouts 24 --test 6 --seed 5`, 28 x 28: 18 train layouts, "
           f"6 held out); each learned row is {t['seeds'].max()} policies (training seeds {', '.join(map(str, SEEDS))}), "
           f"{steps} env steps each on the train layouts, evaluated on {int(t['episodes'].max() / t['seeds'].max())} "
           "episodes per split and seed (epsilon 0.1, evaluation seed = training seed); intervals: 95% over the "
           "seeds' means. Gap: train - test success, test - train x bayes (paired by seed). Cost: mean per run, "
           "training alone." + (" Rows `A to N`: the same runs continued from their last checkpoint to N env steps "
                                "(`run --continue-to`)." if any(" to " in a for a in t["agent"]) else ""), "",
           "| agent | split | success | mean length | x bayes | success gap | x bayes gap | env steps | train wall s "
           "| train CPU s | verdict |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in t.iterrows():
        cost = ("| – | – | – " if pd.isna(r["train_env_steps"]) else
                f"| {r['train_env_steps']:,.0f} | {r['train_wall_s']:.0f} | {r['train_cpu_s']:.0f} ")
        out.append(f"| {r['agent']} | {r['split']} | {_cell(r, 'success', 3)} | {_cell(r, 'length', 1)} "
                   f"| {_cell(r, 'x_bayes', 3)} | {_cell(r, 'held_out_drop', 3)} | {_cell(r, 'x_bayes_gap', 3)} "
                   f"{cost}| {r['verdict']} |")
    out += ["", "Per policy (\"train success >= 0.95 at\": the first of the run's own evaluations, 200 episodes "
            "of the train layouts every 1M env steps, to reach it):", "", "| agent | seed | train success | test success | train x bayes | test x bayes "
            "| train success >= 0.95 at | env steps | train wall s |", "|---|---|---|---|---|---|---|---|---|"]
    p = per[~per["agent"].isin(REFERENCE)].set_index(["agent", "seed", "split"])
    for agent in learned(per["agent"]):
        for seed in sorted(set(per.loc[per["agent"] == agent, "seed"])):
            def v(split: str, m: str, agent: str = agent, seed: int = seed) -> str:
                k = (agent, seed, split)
                return f"{p.loc[k, m]:.3f}" if k in p.index else "–"
            d = costs.get((agent, seed))
            first = "–" if not d else (f"{d['first_095']:,}" if d.get("first_095") else "not reached")
            cost = f"{first} | {d['steps']:,} | {d['train_seconds']:.0f}" if d else "– | – | –"
            out.append(f"| {agent} | {seed} | {v('train', 'success')} | {v('test', 'success')} | "
                       f"{v('train', 'x_bayes')} | {v('test', 'x_bayes')} | {cost} |")
    out += ["", *by_layout(df), "", *readout(t, per)]
    return "\n".join(out) + "\n"


def by_layout(df: pd.DataFrame) -> list[str]:
    """Success per held-out layout and policy: where a policy that fails on the test split fails."""
    te = df[(df["split"] == "test") & ~df["agent"].isin(REFERENCE)]
    if te.empty:
        return []
    g = te.assign(ok=(te["outcome"] == "success").astype(float)).groupby(["variant_name", "agent", "seed"])
    s = g["ok"].mean().unstack(["agent", "seed"])
    n = g["ok"].size().groupby("variant_name").min()
    cols = [c for a in learned(te["agent"]) for c in sorted(s.columns) if c[0] == a]
    out = ["Success on each held-out layout, per policy (agent seed; at least "
           f"{int(n.min())} episodes per layout and policy):", "",
           "| layout | " + " | ".join(f"{a} {k}" for a, k in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for v, row in s.iterrows():
        out.append(f"| {v} | " + " | ".join(f"{row[c]:.2f}" for c in cols) + " |")
    return out


def readout(t: pd.DataFrame, per: pd.DataFrame) -> list[str]:
    """One generated line per learned algorithm: what its rows say, so the docs quote no number by hand."""
    r = t.set_index(["agent", "split"])
    lines = []
    for agent in [a for a in learned(per["agent"]) if (a, "test") in r.index and (a, "train") in r.index]:
        tr, te = r.loc[(agent, "train")], r.loc[(agent, "test")]
        p = per[(per["agent"] == agent) & (per["split"] == "test")]
        lines.append(
            f"- **{agent}** ({int(te['seeds'])} policies): success {tr['success']:.3f} on the train layouts, "
            f"{te['success']:.3f} on the held-out ones (gap {_cell(te, 'held_out_drop', 3)}); length "
            f"{tr['x_bayes']:.3f} x `bayes` on train, {te['x_bayes']:.3f} x on test (gap {_cell(te, 'x_bayes_gap', 3)}); "
            f"{int((p['success'] >= 0.95).sum())} of {len(p)} policies keep success >= 0.95 on the held-out layouts, "
            f"{int((p['x_bayes'] <= 1.10).sum())} of {len(p)} walk within 1.10 x `bayes` there"
            + ("." if pd.isna(te["train_env_steps"]) else
               f"; one run {te['train_env_steps']:,.0f} env steps, {te['train_wall_s']:.0f} s of training."))
    return lines


def report(runs: Path, out: Path) -> None:
    from mtrlx.errors import MtrlxError
    from mtrlx.io_utils import atomic_write_text

    parts = []
    for suffix, root in budget_roots(runs):
        for f in sorted((root / "episodes").glob(f"{WORLD}__*.csv")):
            e = pd.read_csv(f)
            parts.append(e.assign(agent=e["agent"] + suffix) if suffix else e)
    if not parts:
        raise MtrlxError(f"{runs / 'episodes'}: no episode CSVs; run: python benchmarks/layouts_learned.py run --runs {runs}")
    df = pd.concat(parts, ignore_index=True)
    costs = costs_of(runs)
    t = table(df, costs, float(world(runs).max_steps))
    budgets = sorted({int(d["steps"]) for k, d in costs.items() if " to " not in k[0]})
    steps = " / ".join(f"{b:,}" for b in budgets) or "?"
    md = markdown(t, df, costs, steps)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "layouts_learned.csv", t.to_csv(index=False))
    atomic_write_text(out / "layouts_learned.md", md)
    print(md)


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
    ap.add_argument("--continue-to", type=int, default=None,
                    help="then continue each finished run of --algos to this many env steps (RUNS/to<N>, a copy)")
    a = ap.parse_args()
    seeds = (a.seed,) if a.seed is not None else tuple(a.seeds)
    if a.what == "run":
        run(a.runs, a.steps, a.episodes, tuple(a.algos), seeds, a.continue_to)
    else:
        report(a.runs, a.out)


if __name__ == "__main__":
    main()
