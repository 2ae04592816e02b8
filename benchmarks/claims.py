"""Decide the paper's claims (its Tables 1, 2) and the project's, and write ``results/claims.md`` / ``.csv``.

    python benchmarks/claims.py --from-csv results/episodes     # from a reproduction's CSVs
    python benchmarks/claims.py --seeds 0,1,2,3,4 --episodes 500  # evaluate again (all episodes in one batch)

The claims are ``mtrlx.analysis.claims.decide``, the same that ``mtrlx report`` writes: comparisons of two
agents are paired tests over seeds (per-seed differences of means, paired t and exact sign-flip p),
never over pooled episodes; see README "Statistics". ``--ablations N`` adds one row per design
choice changed (``ABLATIONS``) on the first seed, and a model check per (world, seed).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from model_check import check as model_check  # noqa: E402

from mtrlx.analysis.claims import claims_frame, claims_markdown, decide
from mtrlx.evaluate.episodes import episode_files, read_episodes, with_specs
from mtrlx.evaluate.runner import evaluate, format_cell, seed_means, summarize
from mtrlx.io_utils import atomic_write_text, provenance

#: (world, agent, options): what each design choice is worth, measured beside the claims.
ABLATIONS: tuple[tuple[str, str, dict[str, object]], ...] = (
    ("bw-h", "mtrl-alpha", {"bonus_cells": "all"}),
    ("bw-h", "mtrl-alpha", {"bonus_mode": "add"}),
    ("bw-h", "mtrl0", {"persist": 1}),
    ("bw-h", "mtrl-alpha", {"persist": 1}),
    ("bw-h", "mtrl-info", {"settled_replan": False}),
    ("bw-h", "mtrl-info", {"persist": 1}),
    ("bw-h", "mtrl0", {"posterior": "exact"}),
    ("bw-h", "mtrl-info", {"posterior": "exact"}),
    ("bw-e", "mtrl-info", {"posterior": "exact"}),
)
AGENTS = ("random", "strl", "mtrl0", "mtrl-alpha", "mtrl-info", "bayes", "oracle")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="bw-e,bw-h")
    ap.add_argument("--agents", default=",".join(AGENTS))
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--out", type=Path, default=Path("results/claims"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--from-csv", type=Path, default=None, metavar="DIR",
                    help="decide the claims from every episode CSV in DIR (a `mtrlx reproduce` run) instead of "
                         "evaluating again")
    ap.add_argument("--ablations", type=int, default=0, metavar="N",
                    help="also run ABLATIONS with N episodes each (seed = the first of --seeds)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    worlds = [w for w in args.worlds.split(",") if w]
    names = [a for a in args.agents.split(",") if a]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    runs_flag = "" if args.runs == Path("runs") else f" --runs {args.runs}"
    if args.from_csv is not None:
        df = read_episodes(episode_files(args.from_csv))
        source = f"the episode CSVs in `{args.from_csv}` (a `mtrlx reproduce` run)"
    else:
        frames = []
        for seed in seeds:
            for w in worlds:
                for a in names:
                    t0 = time.perf_counter()
                    frames.append(evaluate(w, a, episodes=args.episodes, seed=seed, runs=args.runs,
                                           batch_size=args.episodes))
                    print(f"seed {seed} {w} {a}: {time.perf_counter() - t0:.1f} s", flush=True)
        df = with_specs(pd.concat(frames, ignore_index=True))
        source = (f"`mtrlx evaluate --agent A --world W --seed K --episodes {args.episodes} --batch-size "
                  f"{args.episodes}{runs_flag}` for every agent, world and seed {seeds}")
    summary = summarize(df)
    claims = decide(seed_means(df), summary)
    atomic_write_text(args.out.with_suffix(".csv"), claims_frame(claims).to_csv(index=False, lineterminator="\n"))
    abl = []
    for w, a, opts in ABLATIONS if args.ablations else ():
        t0 = time.perf_counter()
        adf = evaluate(w, a, episodes=args.ablations, seed=seeds[0], runs=args.runs, batch_size=args.ablations,
                       options=opts)
        s = summarize(adf).iloc[0].to_dict()
        flags = " ".join(f"-o {k}={str(v).lower()}" for k, v in opts.items())
        s.update(options=", ".join(f"{k}={v}" for k, v in opts.items()), seconds=round(time.perf_counter() - t0, 1),
                 command=f"mtrlx evaluate --agent {a} --world {w} --seed {seeds[0]} --episodes {args.ablations} "
                         f"--batch-size {args.ablations}{runs_flag} {flags}")
        abl.append(s)
        print(f"ablation {w} {a} {opts}: success {s['success_rate']:.3f} length {s['length']:.2f}", flush=True)
    model_rows = []
    for w in worlds:
        for seed in seeds:
            try:
                model_rows.append(model_check(w, args.runs, seed))
            except Exception as e:  # a missing model is reported, not fatal, here
                print(f"model check {w} seed {seed}: {e}")
    cmd = "python benchmarks/claims.py " + " ".join(sys.argv[1:] if argv is None else argv)
    md = ["# The paper's claims, decided over seeds", "",
          f"Produced by `{cmd.strip()}` from {source}; agents at their default options unless the row says "
          "otherwise. `mtrlx report` writes the same claims (`claims.md` beside `REPORT.md`).", "",
          *claims_markdown(claims)]
    if abl:
        md += ["", "## Ablations (one design choice changed; the default row is in the table above)", "",
               "| world | agent | changed | success | failure | timeout | mean length [95%, episodes of 1 seed] | command |",
               "|---|---|---|---|---|---|---|---|"]
        md += [f"| {r['world']} | {r['agent']} | {r['options']} | {r['success_rate']:.3f} | {r['failure_rate']:.3f} | "
               f"{r['timeout_rate']:.3f} | {format_cell(r, 'length', 2)} | `{r['command']}` |" for r in abl]
    if model_rows:
        md += ["", "## Model check (benchmarks/model_check.py): do the decoded hidden-state maps match the variants?",
               "", "| world | seed | every variant decoded | wrong cells | wrong marker cells | wrong goal cells | ok |",
               "|---|---|---|---|---|---|---|"]
        md += [f"| {m['world']} | {m['seed']} | {m['variants_covered']} | {m['wrong_cells']} | "
               f"{m['wrong_marker_cells']} | {m['wrong_goal_cells']} | {m['ok']} |" for m in model_rows]
    md += ["", f"Provenance: {provenance()}", ""]
    atomic_write_text(args.out.with_suffix(".md"), "\n".join(md))
    print("\n".join(f"{c.verdict:>10}: {c.claim} ({c.why})" for c in claims))
    print(f"wrote {args.out.with_suffix('.md')} and {args.out.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
