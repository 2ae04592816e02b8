"""Sweep mtrl-alpha's bonus scale alpha on the paper's worlds; pick the default.

    python benchmarks/alpha_sweep.py --episodes 300 --seed 0          # writes results/sweep_alpha.{csv,md}

Every row is one ``mtrlx.evaluate.runner.evaluate`` run (all episodes in one batch) with the trained
models of ``--runs`` (seed ``--seed``); ``alpha = 0`` is MTRL-0 as the reference. The choice rule,
stated before looking: the alpha with the highest mean success over the worlds, ties (within 0.005)
broken by the shortest mean length over the worlds.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd
import torch

from mtrlx.agents.mtrl import MTRLAlphaAgent
from mtrlx.evaluate.runner import evaluate, format_cell, parse_options, summarize
from mtrlx.io_utils import atomic_write_text, provenance


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="bw-h,bw-e")
    ap.add_argument("--alphas", default="0.03,0.1,0.3,1.0")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=str, default="0", help="model seed(s), comma-separated; rows are averaged over them")
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--option", "-o", action="append", default=[], help="extra agent option KEY=VALUE")
    ap.add_argument("--out", type=Path, default=Path("results/sweep_alpha"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=int, default=1, help="evaluations run in this many processes (same numbers)")
    args = ap.parse_args(argv)
    # Before anything is written: the sweep's own outputs are tracked files, and writing them
    # first would make every run look like one from a modified tree.
    prov = provenance()
    torch.set_num_threads(args.threads)
    extra = parse_options(args.option)
    worlds = [w for w in args.worlds.split(",") if w]
    alphas = [float(a) for a in args.alphas.split(",") if a]
    seeds = [int(k) for k in str(args.seed).split(",") if k]
    rows = []
    jobs = [(w, a, k) for w in worlds for a in [0.0, *alphas] for k in seeds]

    def spec(a: float) -> tuple[str, dict[str, object]]:
        return ("mtrl0", {}) if a == 0 else ("mtrl-alpha", {"alpha": a, **extra})

    # Every evaluation is seeded on its own, so running them in worker processes changes no number.
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {job: pool.submit(evaluate, job[0], spec(job[1])[0], episodes=args.episodes, seed=job[2],
                                    runs=args.runs, batch_size=args.episodes, options=spec(job[1])[1])
                   for job in jobs}
        done = {job: f.result() for job, f in futures.items()}
    for w in worlds:
        for a in [0.0, *alphas]:
            agent, opts = spec(a)
            df = pd.concat([done[(w, a, k)] for k in seeds], ignore_index=True)
            # one row over all seeds: the interval is over the seeds' means (evaluate.summarize)
            r = summarize(df).iloc[0].to_dict()
            s = {"world": w, "agent": agent, "alpha": a, "episodes": r["episodes"], "seeds": r["seeds"],
                 "success": r["success_rate"], "failure": r["failure_rate"], "timeout": r["timeout_rate"],
                 "reward": r["final_reward"], "length": r["length"], "length_cell": format_cell(r, "length", 2),
                 "return": r["return"]}
            rows.append(s)
            print(f"{w} {agent} alpha={a:g}: success {s['success']:.3f} length {s['length_cell']}", flush=True)
    table = pd.DataFrame(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out.with_suffix(".csv"), table.to_csv(index=False, float_format="%.4g", lineterminator="\n"))
    sweep = table[table.alpha > 0].groupby("alpha").agg(success=("success", "mean"), length=("length", "mean"))
    best_success = sweep["success"].max()
    best = float(sweep[sweep["success"] >= best_success - 0.005]["length"].idxmin())
    agent_opts = {k: v for k, v in {**MTRLAlphaAgent.defaults, **extra}.items() if k != "alpha"}
    cmd = "python benchmarks/alpha_sweep.py " + " ".join(sys.argv[1:] if argv is None else argv)
    md = [
        "# mtrl-alpha: alpha sweep",
        "",
        f"Command: `{cmd.strip()}` (models: `{args.runs}/<world>/*_seed<k>.pt`, k in {seeds}, "
        f"trained with the defaults and not used by the reproduction's seeds 0-4; {args.episodes} episodes per "
        f"row and seed; a row's interval is over the seeds' means, see README 'Statistics'; alpha 0 = mtrl0). "
        f"Agent options besides alpha: {agent_opts}.",
        "",
        "| world | alpha | success | failure | timeout | mean length [95% interval over seeds] | return |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table.to_dict("records"):
        md.append(f"| {r['world']} | {r['alpha']:g} | {r['success']:.3f} | {r['failure']:.3f} | {r['timeout']:.3f} | "
                  f"{r['length_cell']} | {r['return']:.3f} |")
    md += [
        "",
        "Rule (fixed before the sweep): highest mean success over the worlds, ties within 0.005 broken by",
        f"the shortest mean length over the worlds. **Chosen: alpha = {best:g}.**",
        "",
        f"Provenance: {prov}",
        "",
    ]
    atomic_write_text(args.out.with_suffix(".md"), "\n".join(md))
    print(f"chosen alpha = {best:g}; wrote {args.out.with_suffix('.csv')} and {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
