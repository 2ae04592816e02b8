"""Sample efficiency of the learned baselines, run to the end, against the model agents.

    # the queue: every run of experiments/learning.toml, one at a time, resumable (issue 23)
    nohup nice -n 15 python benchmarks/learning_curves.py run --runs runs/learning > runs/learning/queue.log 2>&1 &
    # the tables, curves and figure from whatever has been run so far
    python benchmarks/learning_curves.py report --runs runs/learning

``run``: in passes (``--passes``, default 1M, 3M, then to the end), for each seed, then world, then
algorithm, ``mtrlx train-policy --config experiments/learning.toml --algo A --world W --seed K --runs R
--pause-at B``: every run gets a curve before any takes the machine for 10M steps. Each is a child
process with one thread (``OMP_NUM_THREADS=1``; the CLI sets one torch thread). A
finished run says so and is skipped; an interrupted one resumes from its checkpoint bit for bit, so
starting the queue again after an interruption continues where it stopped.

``report``: from each run's ``log.csv`` (its evaluations: 200 episodes at epsilon 0.1, evaluation
seed = the training seed, every 500k steps) writes to ``--out`` (``results/learning``):

* ``curves_<world>.csv``: rows ``world, algo, seed, steps, success, length`` (+ return, training
  seconds and CPU seconds up to that point, and ``finished``: whether the run has ended);
* ``summary.csv``: mean and 95% interval over seeds per (world, algo, steps), clipped to [0, 1]
  and [0, max_steps] (``mtrlx.evaluate.stats``); a run that stopped at the target keeps its final
  evaluation at later steps, one still going counts only up to its last evaluation (``seeds``);
* ``table_<world>.md`` and ``table.csv``: per algorithm and seed the env steps to the first
  evaluation at success >= 0.9 and >= 0.95 ("not within N steps" where not reached; N the steps the
  run got to), final success and mean length, beside ``bayes`` (the length floor) and the model
  agents' cost: the env steps of their random collection (no reward) and their training seconds
  (collect + VAE + RBM, ``results/timings.csv`` of the committed reproduction);
* ``model_points_<world>.csv`` and ``learning_curves.png`` (success and length against env steps);
* ``varibad.md``: one paragraph, from those tables, on where VariBAD stands against RL², PPO, the
  model agents and ``bayes`` in env steps and path length (docs/varibad.md quotes it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mtrlx.data.collect import CollectConfig, collect
from mtrlx.evaluate.runner import read_csv, world_max_steps
from mtrlx.evaluate.stats import clip_interval, mean_interval
from mtrlx.io_utils import atomic_path, atomic_write_text
from mtrlx.learned.runs import run_paths

MODEL_AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info", "mtrl-bayes")
REFERENCES = ("bayes", "oracle", "strl")  # no collected data: drawn as lines
THRESHOLDS = (0.9, 0.95)
ALGO_COLOURS = {"ppo": "C0", "rl2": "C1", "varibad": "C2", "recurrent-ppo": "C3"}
ROOT = Path(__file__).resolve().parent.parent


def queue(worlds: list[str], algos: list[str], seeds: list[int], runs: Path, config: Path,
          passes: list[int]) -> None:
    """Every run, seed-major, in passes: pass ``b`` trains each unfinished run up to ``b`` env steps
    and pauses it (a checkpoint), so every run has a curve before any takes the machine for 10M."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    for budget in passes:
        for seed in seeds:
            for world in worlds:
                for algo in algos:
                    cmd = [sys.executable, "-m", "mtrlx.cli", "train-policy", "--config", str(config), "--algo",
                           algo, "--world", world, "--seed", str(seed), "--runs", str(runs)]
                    if budget:
                        cmd += ["--pause-at", str(budget)]
                    print("$ " + " ".join(cmd[2:]), flush=True)
                    r = subprocess.run(cmd, env=env)  # one training process at a time
                    if r.returncode != 0:
                        print(f"exit {r.returncode}: {world} {algo} seed {seed} (going on with the next)", flush=True)


def learned_rows(runs: Path, world: str, algos: list[str], seeds: list[int]) -> list[dict]:
    rows: list[dict] = []
    for algo in algos:
        for seed in seeds:
            p = run_paths(runs, world, algo, seed)
            if not p["log"].is_file():
                continue
            log = pd.read_csv(p["log"])
            ev = log[log["kind"] == "eval"]
            for _, r in ev.iterrows():
                rows.append({"world": world, "algo": algo, "seed": seed, "steps": int(r["steps"]),
                             "success": float(r["success"]), "length": float(r["length"]),
                             "return": float(r["return"]), "train_seconds": float(r["train_seconds"]),
                             "cpu_seconds": float(r["cpu_seconds"]), "finished": p["done"].is_file()})
    return rows


def model_points(world: str, episodes_dir: Path, timings: Path) -> list[dict]:
    ds = collect(world, CollectConfig.episodes, 0, persistence=CollectConfig.persistence)
    steps = int(ds.lengths.sum())
    secs = float("nan")
    if timings.is_file():  # the committed reproduction's wall seconds: collect + train-vae + train-rbm
        t = pd.read_csv(timings)
        t = t[(t["world"] == world) & t["step"].isin(["collect", "train-vae", "train-rbm"])]
        col = "original_seconds" if "original_seconds" in t.columns else "seconds"  # a skipped (fresh) step: 0 s now
        if len(t):
            secs = float(t.groupby("seed")[col].sum().mean())
    out = []
    for agent in (*MODEL_AGENTS, *REFERENCES):
        files = sorted(episodes_dir.glob(f"{world}__{agent}__seed*.csv"))
        if not files:  # worlds outside the reproduction: their reference rows beside the curves
            files = sorted((ROOT / "results" / "learning" / "episodes").glob(f"{world}__{agent}__seed*.csv"))
        if not files:
            continue
        per_seed = [read_csv(f) for f in files]
        succ = np.array([(d["outcome"] == "success").mean() for d in per_seed])
        length = np.array([d["steps"].mean() for d in per_seed])
        ms, ls, hs = mean_interval(succ)
        ml, ll, hl = mean_interval(length)
        ls, hs = clip_interval(ls, hs, (0.0, 1.0))  # intervals shown stay in the possible range
        ll, hl = clip_interval(ll, hl, (0.0, world_max_steps(world)))
        model = agent in MODEL_AGENTS
        out.append({"world": world, "agent": agent, "collect_steps": steps if model else 0,
                    "train_seconds": round(secs, 1) if model else 0.0,
                    "seeds": len(files), "success": float(ms), "success_low": float(ls), "success_high": float(hs),
                    "length": float(ml), "length_low": float(ll), "length_high": float(hl)})
    return out


def carried(curves: pd.DataFrame) -> pd.DataFrame:
    """Each seed's evaluations on the grid of its (world, algo)'s step counts; a run that stopped at
    the target keeps its final evaluation at the later steps (its policy no longer changes), a run
    still going has no value past its last evaluation."""
    out = []
    for (world, algo), g in curves.groupby(["world", "algo"]):
        grid = np.sort(g["steps"].unique())
        for seed, gs in g.groupby("seed"):
            gs = gs.sort_values("steps").set_index("steps")
            last = gs.iloc[-1]
            extra = [t for t in grid if t > gs.index.max()] if bool(last["finished"]) else []
            rows = gs.reset_index().to_dict("records")
            rows += [{**last.to_dict(), "steps": int(t)} for t in extra]
            out += [{**r, "world": world, "algo": algo, "seed": seed} for r in rows]
    return pd.DataFrame(out)


def summarize(curves: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (world, algo, steps), g in carried(curves).groupby(["world", "algo", "steps"]):
        ms, ls, hs = mean_interval(g["success"].to_numpy())
        ml, ll, hl = mean_interval(g["length"].to_numpy())
        ls, hs = clip_interval(ls, hs, (0.0, 1.0))
        ll, hl = clip_interval(ll, hl, (0.0, world_max_steps(world)))
        vals = {"success": ms, "success_low": ls, "success_high": hs, "length": ml, "length_low": ll,
                "length_high": hl}
        rows.append({"world": world, "algo": algo, "steps": steps, "seeds": len(g),
                     **{k: float(v) for k, v in vals.items()}})
    return pd.DataFrame(rows).round(4)


def _reach(g: pd.DataFrame, level: float) -> str:
    hit = g[g["success"] >= level]
    if len(hit):
        return f"{int(hit['steps'].iloc[0]):,}"
    return f"not within {int(g['steps'].max()):,} steps"


def table(curves: pd.DataFrame, points: pd.DataFrame, world: str, max_steps: int,
          length_target: float = 0.0) -> tuple[str, list[dict]]:
    """Per seed and algorithm; with ``length_target`` also the steps to success >= 0.95 *and* mean
    length <= it (the run file's ``target_length``)."""
    rows: list[dict] = []
    both = f"steps_to_0.95_len<={length_target:g}"
    c = curves[curves["world"] == world]
    p = points[points["world"] == world]
    bayes = p[p["agent"] == "bayes"]["length"]
    floor = float(bayes.iloc[0]) if len(bayes) else 0.0  # the length floor, mean over its seeds
    for algo, ga in c.groupby("algo"):
        reached: dict[float, list[int]] = {t: [] for t in THRESHOLDS}
        for seed, g in ga.groupby("seed"):
            g = g.sort_values("steps")
            last = g.iloc[-1]
            state = ("finished" if bool(last["finished"])
                     else f"stopped at {int(last['steps']):,} of {max_steps:,}: resumes from its checkpoint")
            for t in THRESHOLDS:
                hit = g[g["success"] >= t]
                if len(hit):
                    reached[t].append(int(hit["steps"].iloc[0]))
            extra = {}
            if length_target:
                ok = g[(g["success"] >= 0.95) & (g["length"] <= length_target)]
                extra[both] = (f"{int(ok['steps'].iloc[0]):,}" if len(ok)
                               else f"not within {int(g['steps'].max()):,} steps")
                if len(ok):
                    reached.setdefault(-1.0, []).append(int(ok["steps"].iloc[0]))
            rows.append({"world": world, "who": f"{algo} + count bonus, seed {seed}", "env_steps": int(last["steps"]),
                         "steps_to_0.9": _reach(g, 0.9), "steps_to_0.95": _reach(g, 0.95), **extra,
                         "final_success": round(float(last["success"]), 3),
                         "final_length": round(float(last["length"]), 1),
                         "length_x_bayes": round(float(last["length"]) / floor, 3) if floor else "",
                         "train_wall_s": round(float(last["train_seconds"])),
                         "train_cpu_s": round(float(last["cpu_seconds"])), "state": state})
        n = ga["seed"].nunique()
        rows.append({"world": world, "who": f"**{algo}: {n} seed{'s' * (n > 1)}**", "env_steps": "",
                     **{f"steps_to_{t}": (f"mean {np.mean(reached[t]):,.0f} ({len(reached[t])} of {n} reached)"
                                          if reached[t] else f"none of {n} reached") for t in THRESHOLDS},
                     **({both: (f"mean {np.mean(reached[-1.0]):,.0f} ({len(reached[-1.0])} of {n} reached)"
                                if reached.get(-1.0) else f"none of {n} reached")} if length_target else {}),
                     "final_success": "", "final_length": "", "length_x_bayes": "", "train_wall_s": "",
                     "train_cpu_s": "", "state": ""})
    for _, r in p.iterrows():
        if r["agent"] in MODEL_AGENTS or r["agent"] == "bayes":
            model = r["agent"] in MODEL_AGENTS
            rows.append({"world": world, "who": f"{r['agent']} ({int(r['seeds'])} seeds)",
                         "env_steps": int(r["collect_steps"]),
                         "steps_to_0.9": "random collection, no reward" if model else "exact model, no data",
                         "steps_to_0.95": "", **({both: ""} if length_target else {}),
                         "final_success": round(float(r["success"]), 3),
                         "final_length": round(float(r["length"]), 1),
                         "length_x_bayes": round(float(r["length"]) / floor, 3) if floor else "",
                         "train_wall_s": (round(float(r["train_seconds"])) if np.isfinite(float(r["train_seconds"]))
                                          else "") if model else 0,
                         "train_cpu_s": "", "state": "collect + VAE + RBM (timings.csv)" if model else "reference"})
    cols = list(rows[0]) if rows else []
    md = [f"| {' | '.join(cols)} |", "|" + "---|" * len(cols)]
    md += [f"| {' | '.join(str(r[k]) for k in cols)} |" for r in rows]
    return "\n".join(md) + "\n", rows


def figure(summary: pd.DataFrame, points: pd.DataFrame, path: Path, curves: pd.DataFrame | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = list(dict.fromkeys(summary["world"]))
    fig, axes = plt.subplots(2, len(worlds), figsize=(5.5 * len(worlds), 7), squeeze=False)
    for j, world in enumerate(worlds):
        s = summary[summary["world"] == world].sort_values("steps")
        p = points[points["world"] == world]
        top_len = float(world_max_steps(world))
        for i, (m, label) in enumerate((("success", "success rate"), ("length", "mean episode length"))):
            ax = axes[i, j]
            top = 1.0 if m == "success" else top_len
            for k, (algo, g) in enumerate(s.groupby("algo")):
                n = int(g["seeds"].max())
                colour = ALGO_COLOURS.get(algo, f"C{k + 4}")  # one colour per algorithm in every panel
                ax.plot(g["steps"], g[m], marker=".", color=colour,
                        label=f"{algo} + count bonus: mean of {n} seed{'s' * (n > 1)}")
                if curves is not None:  # each seed, thin
                    for _, gs in curves[(curves["world"] == world) & (curves["algo"] == algo)].groupby("seed"):
                        ax.plot(gs["steps"], gs[m], color=colour, lw=0.7, alpha=0.45)
                # intervals over 3 seeds are wide: drawn clipped to the possible range
                ax.fill_between(g["steps"], g[f"{m}_low"].fillna(g[m]).clip(0, top),
                                g[f"{m}_high"].fillna(g[m]).clip(0, top), color=colour, alpha=0.15)
            for _, r in p.iterrows():
                if r["agent"] in MODEL_AGENTS:
                    lo, hi = max(r[f"{m}_low"], 0.0), min(r[f"{m}_high"], top)
                    colour = {"mtrl0": "tab:green", "mtrl-alpha": "tab:red", "mtrl-info": "tab:purple",
                              "mtrl-bayes": "tab:olive"}[r["agent"]]
                    ax.errorbar([r["collect_steps"]], [r[m]], yerr=[[r[m] - lo], [hi - r[m]]], fmt="s",
                                color=colour, mec="k", capsize=3, label=f"{r['agent']} (collection steps, no reward)")
                else:
                    style = {"bayes": ("--", "k"), "oracle": (":", "grey"), "strl": ("-.", "tab:brown")}[r["agent"]]
                    ax.axhline(r[m], ls=style[0], color=style[1], label=f"{r['agent']} (reference, no training)")
            ax.set_xscale("log")
            ax.set_ylim(0, top * 1.02)
            ax.set_xlabel("env steps used")
            ax.set_ylabel(label)
            ax.set_title(f"{world}: {label}")
        axes[0, j].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def report(a: argparse.Namespace) -> None:
    a.out.mkdir(parents=True, exist_ok=True)
    run_cfg = _run_config(a.config)
    max_steps, length_target = run_cfg.max_steps, run_cfg.target_length
    all_rows = []
    for world in a.worlds:
        pts = pd.DataFrame(model_points(world, a.episodes_dir, a.timings))
        atomic_write_text(a.out / f"model_points_{world}.csv", pts.round(4).to_csv(index=False))
        curves = pd.DataFrame(learned_rows(a.runs, world, a.algos, a.seeds))
        committed = a.out / f"curves_{world}.csv"
        if committed.is_file():  # runs made elsewhere (their logs are not here) keep their committed rows
            old = pd.read_csv(committed)
            have = set(curves["algo"]) if not curves.empty else set()
            kept = old[~old["algo"].isin(have)]
            if len(kept):
                print(f"{world}: kept the committed rows of {', '.join(sorted(set(kept['algo'])))} "
                      f"(no run logs for them under {a.runs})")
                curves = pd.concat([kept, curves], ignore_index=True) if not curves.empty else kept
        if curves.empty:
            print(f"{world}: no run logs under {a.runs}")
            continue
        atomic_write_text(a.out / f"curves_{world}.csv", curves.to_csv(index=False))
        md, rows = table(curves, pts, world, max_steps, length_target)
        atomic_write_text(a.out / f"table_{world}.md", md)
        all_rows += rows
        print(f"\n{world}\n{md}")
    atomic_write_text(a.out / "table.csv", pd.DataFrame(all_rows).to_csv(index=False))
    para = varibad_paragraph(all_rows, a.worlds)
    if para:
        atomic_write_text(a.out / "varibad.md", para + "\n")
        print(f"\n{para}")
        doc = ROOT / "docs" / "varibad.md"
        if doc.is_file():  # the docs page quotes it between its markers
            text = doc.read_text()
            begin, end = text.index("<!-- varibad_results: begin"), text.index("<!-- varibad_results: end")
            head = text[begin:text.index("-->", begin) + 3]
            atomic_write_text(doc, text[:begin] + head + "\n" + para + "\n" + text[end:])
    curves = pd.concat([pd.read_csv(p) for p in sorted(a.out.glob("curves_*.csv"))])
    pts = pd.concat([pd.read_csv(p) for p in sorted(a.out.glob("model_points_*.csv"))])
    summary = summarize(curves)
    atomic_write_text(a.out / "summary.csv", summary.to_csv(index=False))
    figure(summary, pts, a.out / "learning_curves.png", curves)


def varibad_paragraph(rows: list[dict], worlds: list[str]) -> str:
    """Where VariBAD stands against the other agents, in env steps and path length, from the tables'
    rows (the per-seed rows of each learned algorithm and the model agents' and bayes's rows)."""

    def steps(r: dict) -> float:
        v = str(r["steps_to_0.95"]).replace(",", "")
        return float(v) if v.isdigit() else float("nan")

    parts = []
    for world in worlds:
        w = [r for r in rows if r["world"] == world]
        per: dict[str, list[dict]] = {}
        for r in w:
            who = str(r["who"])
            if ", seed " in who:
                per.setdefault(who.split(" ")[0], []).append(r)
        if "varibad" not in per:
            continue
        desc = []
        for algo in ("varibad", "rl2", "ppo"):
            if algo not in per:
                continue
            g = per[algo]
            st = [steps(r) for r in g]
            reached = [x for x in st if x == x]
            lens = [float(r["final_length"]) for r in g]
            xb = [float(r["length_x_bayes"]) for r in g if r["length_x_bayes"] != ""]
            desc.append(f"{algo} reached 0.95 success in {len(reached)} of {len(g)} seed{'s' * (len(g) > 1)}"
                        + (f" (mean {np.mean(reached):,.0f} env steps)" if reached else "")
                        + f", mean length {np.mean(lens):.1f} at each run's last evaluation"
                        + (f" (x{np.mean(xb):.2f} bayes)" if xb else ""))
        model = [r for r in w if str(r["who"]).split(" ")[0] in MODEL_AGENTS]
        floor = [r for r in w if str(r["who"]).startswith("bayes")]
        if model:
            best = min(model, key=lambda r: float(r["final_length"]))
            desc.append(f"the model agents use {int(best['env_steps']):,} env steps of reward-free random "
                        f"collection; the best, {str(best['who']).split(' ')[0]}, walks {float(best['final_length']):.1f}"
                        f" (x{float(best['length_x_bayes']):.2f} bayes) at success {float(best['final_success']):.3f}")
        if floor:
            desc.append(f"bayes, the floor, walks {float(floor[0]['final_length']):.1f}")
        parts.append(f"**{world}**: " + "; ".join(desc) + ".")
    return "\n\n".join(parts)


def _run_config(config: Path) -> Any:
    from mtrlx.learned.runs import read_experiment

    return read_experiment(config, "rl2")[0]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["run", "report"])
    ap.add_argument("--worlds", nargs="+", default=["bw-e", "bw-h"])
    ap.add_argument("--algos", nargs="+", default=["ppo", "rl2", "varibad"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--config", type=Path, default=ROOT / "experiments" / "learning.toml")
    ap.add_argument("--runs", type=Path, default=Path("runs/learning"))
    ap.add_argument("--out", type=Path, default=Path("results/learning"))
    ap.add_argument("--episodes-dir", type=Path, default=Path("results/episodes"))
    ap.add_argument("--timings", type=Path, default=Path("results/timings.csv"))
    ap.add_argument("--passes", nargs="+", type=int, default=[1_000_000, 3_000_000, 0],
                    help="run: pause every run at these step counts in turn (0: to the end)")
    a = ap.parse_args()
    if a.mode == "run":
        a.runs.mkdir(parents=True, exist_ok=True)
        print(json.dumps({"queue": [a.worlds, a.algos, a.seeds], "runs": str(a.runs)}), flush=True)
        queue(a.worlds, a.algos, a.seeds, a.runs, a.config, a.passes)
    else:
        report(a)


if __name__ == "__main__":
    main()
