"""The approximate belief planner against the exact one on hand-made worlds (issue 36, item 2).

    nice -n 10 python benchmarks/handmade_planning.py                       # the four kinds, 3000 episodes
    nice -n 10 python benchmarks/handmade_planning.py --worlds rooms --episodes 300 --budgets 8,32

Worlds: ``tests/worlds/<name>`` (``benchmarks/handmade_worlds.py``), one of each kind the generator
does not make: ``code8`` (codes), ``corridor``, ``rooms``, ``goals12`` (many goals). Per world,
``bayes --option planner=exact`` and ``bayes --option planner=approx --option budget=B`` play the same
``--episodes`` episodes (evaluation seed ``--seed``); columns: mean steps, the ratio approx / exact,
the paired per-episode difference with its 95% t interval (``ratio_hi`` the ratio at its upper end),
success, and what the search did: decisions it searched (not certified at the start), trials per
searched decision, the share of those whose gap at the root closed within ``GAP`` (the rest stopped
on ``PATIENCE`` or the budget), CPU seconds. The exact planner of ``goals12`` needs about 3 GiB
(``--memory-mb``, ``MTRLX_BELIEF_MEMORY_MB``). Writes ``results/planning/handmade_planning.csv`` and
``.md``; rows already there for other (world, budget) pairs are kept.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "results" / "planning"
WORLDS = ROOT / "tests" / "worlds"
KINDS = {"code8": "codes", "corridor": "corridor", "rooms": "rooms", "goals12": "many goals"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="code8,corridor,rooms,goals12")
    ap.add_argument("--episodes", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budgets", default="32", help="the search's budgets to run (most trials per decision)")
    ap.add_argument("--memory-mb", type=int, default=6000, help="MTRLX_BELIEF_MEMORY_MB for the exact planner")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    os.environ["MTRLX_BELIEF_MEMORY_MB"] = str(a.memory_mb)

    import pandas as pd

    from mtrlx.agents.bayes import BayesAgent
    from mtrlx.evaluate.runner import evaluate
    from mtrlx.evaluate.stats import t_interval
    from mtrlx.io_utils import atomic_path
    from mtrlx.registry import get_world

    csv = a.out / "handmade_planning.csv"
    rows: list[dict[str, Any]] = pd.read_csv(csv).to_dict("records") if csv.exists() else []
    budgets = [int(b) for b in a.budgets.split(",")]
    for name in a.worlds.split(","):
        w = get_world(WORLDS / name)
        c0 = time.process_time()
        exact = BayesAgent(w, planner="exact")
        ex = evaluate(w, "bayes", episodes=a.episodes, seed=a.seed, batch_size=min(500, a.episodes), agent=exact)
        ex_cpu = time.process_time() - c0
        base = float(ex["steps"].mean())
        for budget in budgets:
            c1 = time.process_time()
            ag = BayesAgent(w, planner="approx", budget=budget)
            df = evaluate(w, "bayes", episodes=a.episodes, seed=a.seed, batch_size=min(500, a.episodes), agent=ag)
            cpu = time.process_time() - c1
            d = df["steps"].to_numpy(float) - ex["steps"].to_numpy(float)
            m, lo, hi = t_interval(d)
            p = ag.planner
            row = {
                "world": name, "kind": KINDS.get(name, ""), "variants": w.n_variants, "episodes": a.episodes,
                "budget": budget, "exact": exact.planner.describe(), "exact_steps": round(base, 3),
                "approx_steps": round(float(df["steps"].mean()), 3), "ratio": round(float(df["steps"].mean()) / base, 4),
                "diff": round(float(m), 3), "diff_lo": round(float(lo), 3), "diff_hi": round(float(hi), 3),
                "ratio_hi": round((base + float(hi)) / base, 4),
                "exact_success": round(float((ex["outcome"] == "success").mean()), 4),
                "approx_success": round(float((df["outcome"] == "success").mean()), 4),
                "searched_decisions": p.searched, "trials_per_search": round(p.trials_run / max(p.searched, 1), 2),
                "gap_closed_share": round(p.closed / max(p.searched, 1), 3),
                "exact_cpu_s": round(ex_cpu, 1), "approx_cpu_s": round(cpu, 1),
            }
            print(row, flush=True)
            rows = [r for r in rows if not (r["world"] == name and int(r["budget"]) == budget)] + [row]
            a.out.mkdir(parents=True, exist_ok=True)
            out = pd.DataFrame(rows)
            with atomic_path(csv) as f:
                out.to_csv(f, index=False)
            cols = ["world", "kind", "variants", "episodes", "budget", "exact_steps", "approx_steps", "ratio",
                    "diff", "diff_lo", "diff_hi", "ratio_hi", "approx_success", "trials_per_search",
                    "gap_closed_share", "approx_cpu_s"]
            md = ("`python benchmarks/handmade_planning.py` (evaluation seed "
                  f"{a.seed}; diff: approx - exact steps per paired episode, 95% t interval diff_lo..diff_hi; "
                  "ratio_hi = (exact + diff_hi) / exact)\n\n| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
                  + "".join("| " + " | ".join(str(r[c]) for c in cols) + " |\n" for r in out.to_dict("records")))
            with atomic_path(a.out / "handmade_planning.md") as f:
                Path(f).write_text(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
