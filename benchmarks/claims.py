"""Measure the paper's claims (SPEC 7 / issue 4) and write ``results/claims.md`` and ``.csv``.

    python benchmarks/claims.py --seeds 0 --episodes 500

Each row is ``mtrlx.evaluate.evaluate`` with all episodes in one batch, i.e. exactly
``mtrlx evaluate --agent A --world W --seed k --episodes N --batch-size N`` (the command shown in the
table), with the agents' default options and the trained models of ``--runs``. The verdicts are
computed, not written by hand: a difference of means is "significant" when a two-sided Welch z-test
(normal approximation, fine at these sample sizes) gives p < 0.05; a length bound "holds" on the
point estimate and is "within noise" when it is exceeded but lies inside the 95% CI.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from model_check import check as model_check  # noqa: E402

from mtrlx.evaluate import evaluate, summarize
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
PAPER = {  # SPEC 7: (reward, length)
    ("bw-e", "strl"): (0.21, 184.19), ("bw-e", "mtrl0"): (0.99, 46.20), ("bw-e", "mtrl-alpha"): (0.99, 46.29),
    ("bw-h", "strl"): (0.23, 183.64), ("bw-h", "mtrl0"): (0.92, 54.0), ("bw-h", "mtrl-alpha"): (0.99, 45.8),
}


def welch_p(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p of mean(a) == mean(b) (Welch, normal approximation)."""
    se = math.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    if se == 0:
        return 1.0 if a.mean() == b.mean() else 0.0
    return math.erfc(abs(a.mean() - b.mean()) / se / math.sqrt(2))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="bw-e,bw-h")
    ap.add_argument("--agents", default=",".join(AGENTS))
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--out", type=Path, default=Path("results/claims"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--from-csv", type=Path, default=None, metavar="DIR",
                    help="read the episode CSVs of a reproduction (DIR/<world>__<agent>__seed<k>.csv) instead of "
                         "evaluating again")
    ap.add_argument("--ablations", type=int, default=0, metavar="N",
                    help="also run ABLATIONS with N episodes each (seed = the first of --seeds)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    worlds = [w for w in args.worlds.split(",") if w]
    names = [a for a in args.agents.split(",") if a]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    frames: dict[tuple[int, str, str], pd.DataFrame] = {}
    runs_flag = "" if args.runs == Path("runs") else f" --runs {args.runs}"
    rows = []
    for seed in seeds:
        for w in worlds:
            for a in names:
                t0 = time.perf_counter()
                if args.from_csv is not None:
                    csv = args.from_csv / f"{w}__{a}__seed{seed}.csv"
                    df = pd.read_csv(csv)
                    command = f"mtrlx evaluate --agent {a} --world {w} --seed {seed} --episodes {len(df)}{runs_flag}"
                else:
                    df = evaluate(w, a, episodes=args.episodes, seed=seed, runs=args.runs, batch_size=args.episodes)
                    command = (f"mtrlx evaluate --agent {a} --world {w} --seed {seed} --episodes {args.episodes} "
                               f"--batch-size {args.episodes}{runs_flag}")
                s = summarize(df).iloc[0].to_dict()
                s.update(seed=seed, seconds=round(time.perf_counter() - t0, 1), command=command)
                rows.append(s)
                frames[(seed, w, a)] = df
                print(f"seed {seed} {w} {a}: success {s['success']:.3f} length {s['length']:.2f} ± "
                      f"{s['length_ci95']:.2f} ({s['seconds']} s)", flush=True)
    table = pd.DataFrame(rows)
    cols = ["world", "agent", "seed", "episodes", "success", "failure", "timeout", "reward", "reward_ci95", "length",
            "length_ci95", "return", "seconds", "command"]
    atomic_write_text(args.out.with_suffix(".csv"), table[cols].to_csv(index=False, float_format="%.4g",
                                                                       lineterminator="\n"))
    checks: list[tuple[str, str, str, str]] = []

    def verdicts(pooled: dict[tuple[str, str], pd.DataFrame], label: str) -> None:

        def stat(w: str, a: str) -> tuple[float, float, np.ndarray]:
            d = pooled[(w, a)]
            return float((d["outcome"] == "success").mean()), float(d["steps"].mean()), d["steps"].to_numpy(float)

        def check(claim: str, ok: bool, detail: str) -> None:
            checks.append((claim, label, "holds" if ok else "does not hold", detail))

        def at_most(claim: str, w: str, a: str, bound: float) -> None:
            """A length bound: holds on the point estimate; "within noise" when the 95% CI covers it."""
            _, m, x = stat(w, a)
            ci = 1.96 * x.std(ddof=1) / math.sqrt(len(x))
            verdict = "holds" if m <= bound else "within noise" if m - ci <= bound else "does not hold"
            checks.append((claim, label, verdict, f"{m:.2f} ± {ci:.2f}"))

        have = {k for k in pooled}
        if {("bw-h", "mtrl-alpha"), ("bw-h", "mtrl0")} <= have:
            sa, la, xa = stat("bw-h", "mtrl-alpha")
            s0, l0, x0 = stat("bw-h", "mtrl0")
            check("BW-H: mtrl-alpha success >= 0.98", sa >= 0.98, f"{sa:.3f}")
            at_most("BW-H: mtrl-alpha mean length <= 45.8", "bw-h", "mtrl-alpha", 45.8)
            p = welch_p(xa, x0)
            check("BW-H: mtrl-alpha shorter than mtrl0", la < l0 and p < 0.05, f"{la:.2f} vs {l0:.2f}, p = {p:.2g}")
            check("BW-H: mtrl0 worse than mtrl-alpha in success (paper 0.92 vs 0.99)", s0 < sa, f"{s0:.3f} vs {sa:.3f}")
        for a in ("mtrl0", "mtrl-alpha"):
            if ("bw-e", a) in have:
                s_, l_, _ = stat("bw-e", a)
                check(f"BW-E: {a} success >= 0.98", s_ >= 0.98, f"{s_:.3f}")
                at_most(f"BW-E: {a} mean length <= 46.2", "bw-e", a, 46.2)
        for w in worlds:
            if (w, "strl") in have:
                ss, ls, _ = stat(w, "strl")
                others = [(a, *stat(w, a)[:2]) for a in ("mtrl0", "mtrl-alpha") if (w, a) in have]
                ok = all(ss < s_ - 0.1 and ls > l_ for _, s_, l_ in others)
                check(f"{w}: strl clearly below mtrl0 and mtrl-alpha", ok,
                      f"strl {ss:.3f} / {ls:.1f} steps vs " + ", ".join(f"{a} {s_:.3f} / {l_:.1f}" for a, s_, l_ in others))
            if (w, "bayes") in have:
                sb, lb, xb = stat(w, "bayes")
                check(f"{w}: bayes success 1.00", sb == 1.0, f"{sb:.3f}")
                faster = []
                for a in names:
                    if a in ("bayes", "oracle") or (w, a) not in have:
                        continue
                    _, la_, xa_ = stat(w, a)
                    p = welch_p(xa_, xb)
                    if la_ < lb and p < 0.05:
                        faster.append(f"{a} {la_:.2f} (p = {p:.2g})")
                check(f"{w}: no agent that does not know the variant significantly shorter than bayes", not faster,
                      "none" if not faster else ", ".join(faster))
                if (w, "mtrl-info") in have:
                    si, li, xi = stat(w, "mtrl-info")
                    check(f"{w}: mtrl-info within 2% of bayes' mean length at success 1.00",
                          si == 1.0 and li <= 1.02 * lb, f"{li:.2f} vs {lb:.2f} (+{100 * (li / lb - 1):.1f}%), success {si:.3f}")

    for seed in seeds:
        verdicts({(w, a): d for (k, w, a), d in frames.items() if k == seed}, f"seed {seed}")
    if len(seeds) > 1:
        grouped: dict[tuple[str, str], list[pd.DataFrame]] = {}
        for (_, w, a), d in frames.items():
            grouped.setdefault((w, a), []).append(d)
        verdicts({k: pd.concat(v, ignore_index=True) for k, v in grouped.items()}, "pooled")
    abl = []
    for w, a, opts in ABLATIONS if args.ablations else ():
        t0 = time.perf_counter()
        df = evaluate(w, a, episodes=args.ablations, seed=seeds[0], runs=args.runs, batch_size=args.ablations,
                      options=opts)
        s = summarize(df).iloc[0].to_dict()
        flags = " ".join(f"-o {k}={str(v).lower()}" for k, v in opts.items())
        s.update(options=", ".join(f"{k}={v}" for k, v in opts.items()), seconds=round(time.perf_counter() - t0, 1),
                 command=f"mtrlx evaluate --agent {a} --world {w} --seed {seeds[0]} --episodes {args.ablations} "
                         f"--batch-size {args.ablations}{runs_flag} {flags}")
        abl.append(s)
        print(f"ablation {w} {a} {opts}: success {s['success']:.3f} length {s['length']:.2f}", flush=True)
    model_rows = []
    for w in worlds:
        for seed in seeds:
            try:
                model_rows.append(model_check(w, args.runs, seed))
            except Exception as e:  # a missing model is reported, not fatal, here
                print(f"model check {w} seed {seed}: {e}")
    cmd = "python benchmarks/claims.py " + " ".join(sys.argv[1:] if argv is None else argv)
    md = [
        "# The paper's claims, measured",
        "",
        f"Produced by `{cmd.strip()}`; models `{args.runs}/<world>/{{vae,rbm}}_seed<k>.pt` (their .json files "
        "and the datasets' meta give the recipe), "
        f"agents at their default options, "
        + (f"rows read from the episode CSVs in `{args.from_csv}` (a `mtrlx reproduce` run). "
           if args.from_csv is not None else f"{args.episodes} episodes per row (one batch). ")
        + "Each row's number is also what its command prints. Paper = SPEC section 7.",
        "",
        "| world | agent | seed | success | failure | timeout | mean reward | mean length (95% CI) | paper reward / length | command |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table.sort_values(["world", "seed"], kind="stable").to_dict("records"):
        pr = PAPER.get((r["world"], r["agent"]))
        paper = f"{pr[0]:.2f} / {pr[1]:.2f}" if pr else "-"
        md.append(f"| {r['world']} | {r['agent']} | {r['seed']} | {r['success']:.3f} | {r['failure']:.3f} | "
                  f"{r['timeout']:.3f} | {r['reward']:.3f} | {r['length']:.2f} ± {r['length_ci95']:.2f} | {paper} | "
                  f"`{r['command']}` |")
    md += ["", "The model agents can only be as right as the maps their posterior decodes: the model check at the end",
           "says, per (world, seed), whether each hidden state decodes to a variant with the right marker and goal",
           "colours. A seed whose BW-H model swaps or drops a goal block fails the BW-H claims for every model agent,",
           "whatever its exploration; the `posterior=exact` ablations show the same agents with a perfect model."]
    md += ["", "## Verdicts (per seed, then pooled)", "", "| claim | seeds | verdict | measured |", "|---|---|---|---|"]
    md += [f"| {c} | {g} | **{v}** | {d} |" for c, g, v, d in checks]
    if abl:
        md += ["", "## Ablations (one design choice changed; the default row is in the table above)", "",
               "| world | agent | changed | success | failure | timeout | mean length (95% CI) | command |",
               "|---|---|---|---|---|---|---|---|"]
        md += [f"| {r['world']} | {r['agent']} | {r['options']} | {r['success']:.3f} | {r['failure']:.3f} | "
               f"{r['timeout']:.3f} | {r['length']:.2f} ± {r['length_ci95']:.2f} | `{r['command']}` |" for r in abl]
    if model_rows:
        md += ["", "## Model check (benchmarks/model_check.py): do the decoded hidden-state maps match the variants?",
               "", "| world | seed | every variant decoded | wrong cells | wrong marker cells | wrong goal cells | ok |",
               "|---|---|---|---|---|---|---|"]
        md += [f"| {m['world']} | {m['seed']} | {m['variants_covered']} | {m['wrong_cells']} | "
               f"{m['wrong_marker_cells']} | {m['wrong_goal_cells']} | {m['ok']} |" for m in model_rows]
    md += ["", f"Provenance: {provenance()}", ""]
    atomic_write_text(args.out.with_suffix(".md"), "\n".join(md))
    print("\n".join(f"{v:>14}: {c} [{g}] ({d})" for c, g, v, d in checks))
    print(f"wrote {args.out.with_suffix('.md')} and {args.out.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
