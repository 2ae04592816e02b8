"""``bayes`` with its default planner (``planner=auto``) on every world of the scale grid.

    nice -n 10 python benchmarks/bayes_grid.py                       # 28 / 56 / 112 x 2-16 x 3 markers
    nice -n 10 python benchmarks/bayes_grid.py --sizes 28 --episodes 20

For every (size, variants, marker) a world of the ``marker-goals`` family is generated (seed
``--seed``) and ``bayes`` runs ``--episodes`` episodes with ``planner=auto``: exact where the
reachable (position, belief) states fit in memory, the approximate search elsewhere. Per world:
the planner each episode used (the CSV column ``planner_used``), mean steps, success, the planner's
build seconds and the CPU milliseconds per decision and episode. Writes
``results/planning/bayes_grid.csv`` and ``bayes_grid.md``. The exact-against-approximate
comparison on the same episodes is ``planning_scale.py``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from planning_scale import grid_args, grid_worlds  # noqa: E402  (the grid as the planning benchmark builds it)

OUT = ROOT / "results" / "planning"


def run(world: Any, episodes: int) -> dict[str, Any]:
    from mtrlx.agents.bayes import BayesAgent
    from mtrlx.evaluate.runner import evaluate

    t0 = time.perf_counter()
    agent = BayesAgent(world, planner="auto")
    build = time.perf_counter() - t0
    c1 = time.process_time()
    df = evaluate(world, "bayes", episodes=episodes, seed=0, batch_size=min(100, episodes), agent=agent)
    cpu = time.process_time() - c1
    used = sorted(set(df["planner_used"].astype(str)))
    return {
        "planner_used": "+".join(used), "build_s": round(build, 2),
        "steps": round(float(df["steps"].mean()), 3), "success": round(float((df["outcome"] == "success").mean()), 3),
        "cpu_ms_per_decision": round(1000 * cpu / float(df["steps"].sum()), 3),
    }


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| size | variants | marker | planner used | mean steps | success | build s | CPU ms/decision |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['size']} | {r['variants']} | {r['marker']} | {r['planner_used']} | {r['steps']:.2f} | "
                     f"{r['success']:.2f} | {r['build_s']} | {r['cpu_ms_per_decision']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    grid_args(ap)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)

    import pandas as pd

    from mtrlx.io_utils import atomic_path, atomic_write_text

    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for size, v, marker, w in grid_worlds(Path(tmp), a.sizes, a.variants, a.markers.split(","), a.seed):
            r = {"size": size, "variants": v, "marker": marker, **run(w, a.episodes)}
            rows.append(r)
            print(r, flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(a.out / "bayes_grid.csv") as p:
        pd.DataFrame(rows).to_csv(p, index=False, lineterminator="\n")
    md = table(rows)
    atomic_write_text(
        a.out / "bayes_grid.md",
        f"# `bayes` with `planner=auto` on the scale grid ({a.episodes} episodes per world, family seed {a.seed})\n\n"
        + md + "\nplanner used: the per-episode CSV column `planner_used` (exact where the reachable states fit "
        "in memory, approx elsewhere); CPU ms per decision and episode, batches of up to 100 decided together.\n")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
