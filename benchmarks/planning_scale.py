"""Planning-scale benchmark (issue 21): exact vs approximate belief planning against variants and size.

    nice -n 10 python benchmarks/planning_scale.py                      # default grid, ~15 min on 2 cores
    nice -n 10 python benchmarks/planning_scale.py --sizes 28,56,112 --variants 2,4,8,16 \
        --markers on-the-way,behind --episodes 100                      # the full grid (hours)

For every (size, variants, marker) a world of the ``marker-goals`` family is generated (seed
``--seed``), then ``bayes`` is evaluated with ``planner=exact`` (the dense or the reachable-state
solver; a world past the memory limit is refused, and the row says how many states it found) and
with ``planner=approx`` (RTDP-Bel, ``--trials`` per decision, default the planner's default), on the
same episode seeds. Per run: mean steps and success over the episodes, the planner's build seconds,
the exact planner's state count and expected steps (the floor), and decisions per second (episode
steps / evaluation seconds, all episodes of a batch decided together) with the CPU milliseconds per
decision and episode (process time, less sensitive to a shared machine than the wall clock). The
approx / exact ratio of mean steps comes with a 95% bootstrap interval over the paired episodes. Writes ``results/planning/planning_scale.csv``,
``planning_scale.md`` (the table, with approx / exact step ratios) and ``planning_scale.png``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OUT = ROOT / "results" / "planning"


def ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def grid_args(ap: Any, *, sizes: str = "28,56,112", markers: str = "on-the-way,behind,side", episodes: int = 50) -> None:
    """The scale grid's options (``--sizes --variants --markers --episodes --seed``), as the grid
    benchmarks take them."""
    ap.add_argument("--sizes", type=ints, default=ints(sizes))
    ap.add_argument("--variants", type=ints, default=[2, 4, 8, 16])
    ap.add_argument("--markers", default=markers)
    ap.add_argument("--episodes", type=int, default=episodes)
    ap.add_argument("--seed", type=int, default=3, help="the world family's seed")


def grid_worlds(tmp: Path, sizes: list[int], variants: list[int], markers: list[str], seed: int) -> Iterator[tuple[int, int, str, Any]]:
    """``(size, variants, marker, world)`` for every cell of the grid: a ``marker-goals`` world
    generated (family seed ``seed``) into ``tmp`` and loaded (the same files again where ``tmp`` holds them)."""
    from mtrlx.worlds.generate import FamilyParams, generate_world
    from mtrlx.worlds.world import load_world

    for size in sizes:
        for v in variants:
            for marker in markers:
                folder = Path(tmp) / f"s{size}v{v}{marker}"
                generate_world(FamilyParams(height=size, width=size, variants=v, marker=marker, seed=seed), folder, force=True)
                yield size, v, marker, load_world(folder)


def run_one(world: Any, planner: str, episodes: int, trials: int) -> tuple[dict[str, Any], Any]:
    """One planner on ``world``: the row and the per-episode steps (for the paired ratio)."""
    from mtrlx.agents.bayes import BayesAgent
    from mtrlx.errors import MtrlxError
    from mtrlx.evaluate.runner import evaluate

    t0 = time.perf_counter()
    try:
        agent = BayesAgent(world, planner=planner, budget=trials)
    except MtrlxError as e:
        return {"planner": planner, "refused": str(e), "build_s": round(time.perf_counter() - t0, 2)}, None
    build = time.perf_counter() - t0
    t1, c1 = time.perf_counter(), time.process_time()
    df = evaluate(world, "bayes", episodes=episodes, seed=0, batch_size=min(100, episodes), agent=agent)
    secs, cpu = time.perf_counter() - t1, time.process_time() - c1
    p = agent.planner
    return {
        "planner": planner, "refused": "", "build_s": round(build, 2), "eval_s": round(secs, 2),
        "steps": round(float(df["steps"].mean()), 3), "success": round(float((df["outcome"] == "success").mean()), 3),
        "decisions_per_s": round(float(df["steps"].sum()) / secs, 1),
        "ms_per_decision": round(1000 * secs / float(df["steps"].sum()), 3),
        "cpu_ms_per_decision": round(1000 * cpu / float(df["steps"].sum()), 3),
        "states": int(getattr(p, "states", 0) or 0) or (len(p.subsets) * world.shape[0] * world.shape[1]
                                                        if planner == "exact" else 0),
        "expected_steps": round(agent.expected_steps(), 3) if planner == "exact" else float("nan"),
        "solver": p.describe(),
    }, df["steps"].to_numpy(float)


def paired_ratio(exact: Any, approx: Any, seed: int = 0) -> tuple[float, float]:
    """95% bootstrap interval of mean(approx) / mean(exact) over episodes resampled in pairs (the
    same episode seeds: variant and start noise shared)."""
    import numpy as np

    idx = np.random.default_rng(seed).integers(0, len(exact), (2000, len(exact)))
    r = approx[idx].sum(axis=1) / exact[idx].sum(axis=1)
    return float(np.quantile(r, 0.025)), float(np.quantile(r, 0.975))


def table(rows: list[dict[str, Any]]) -> str:
    head = ("| size | variants | marker | exact steps | approx steps | approx / exact [95%] | exact floor | exact states "
            "| exact build s | approx decisions/s | approx ms/decision (wall) | approx CPU ms/decision "
            "| success exact / approx |")
    lines = [head, "|" + "---|" * 13]
    keyed: dict[tuple[int, int, str], dict[str, dict[str, Any]]] = {}
    for r in rows:
        keyed.setdefault((r["size"], r["variants"], r["marker"]), {})[r["planner"]] = r
    for (size, v, m), d in sorted(keyed.items()):
        e, a = d.get("exact", {}), d.get("approx", {})
        ratio = f"{a['steps'] / e['steps']:.3f}" if e.get("steps") and a.get("steps") else "–"
        if ratio != "–" and a.get("ratio_lo") == a.get("ratio_lo") and a.get("ratio_lo") is not None:
            ratio += f" [{a['ratio_lo']:.3f}, {a['ratio_hi']:.3f}]"
        es = f"{e['steps']:.2f}" if e.get("steps") else f"refused ({e.get('refused', '')[:60]}…)"
        lines.append(
            f"| {size} | {v} | {m} | {es} | {a.get('steps', float('nan')):.2f} | {ratio} | "
            f"{e.get('expected_steps', float('nan')):.2f} | {e.get('states', '–')} | {e.get('build_s', '–')} | "
            f"{a.get('decisions_per_s', '–')} | {a.get('ms_per_decision', '–')} | {a.get('cpu_ms_per_decision', '–')} | "
            f"{e.get('success', '–')} / {a.get('success', '–')} |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    groups = sorted({(r["size"], r["marker"]) for r in rows})
    for size, marker in groups:
        for planner, style in (("exact", "-o"), ("approx", "--s")):
            pts = sorted((r["variants"], r) for r in rows if (r["size"], r["marker"], r["planner"]) == (size, marker, planner)
                         and r.get("steps"))
            if not pts:
                continue
            xs = [v for v, _ in pts]
            ax[0].plot(xs, [r["steps"] for _, r in pts], style, label=f"{size}x{size} {marker} {planner}")
            ax[1].plot(xs, [r["decisions_per_s"] for _, r in pts], style, label=f"{size}x{size} {marker} {planner}")
    ax[0].set(xlabel="variants", ylabel="mean steps (bayes)", title="exact vs approximate belief planning")
    ax[1].set(xlabel="variants", ylabel="decisions / s (batch of 100)", yscale="log", title="decision throughput")
    for a in ax:
        a.set_xscale("log", base=2)
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")  # the atomic temp name has no .png suffix
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    grid_args(ap, sizes="28,56", markers="behind", episodes=200)
    ap.add_argument("--trials", type=int, default=None, help="the search's budget (most trials per decision); default: DEFAULT_BUDGET")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--replot", action="store_true", help="only redraw table and figure from the CSV in --out")
    a = ap.parse_args(argv)

    import pandas as pd

    from mtrlx.io_utils import atomic_path
    from mtrlx.planning.belief import DEFAULT_BUDGET

    a.trials = DEFAULT_BUDGET if a.trials is None else a.trials
    rows: list[dict[str, Any]] = []
    if a.replot:
        rows = [{k: v for k, v in r.items() if not (isinstance(v, float) and v != v) or k == "expected_steps"}
                for r in pd.read_csv(a.out / "planning_scale.csv", keep_default_na=False, na_values=[""]).to_dict("records")]
        a.sizes, a.variants = [], []  # nothing to run
    with tempfile.TemporaryDirectory() as tmp:
        for size, v, marker, w in grid_worlds(Path(tmp), a.sizes, a.variants, a.markers.split(","), a.seed):
            steps: dict[str, Any] = {}
            for planner in ("exact", "approx"):
                row, steps[planner] = run_one(w, planner, a.episodes, a.trials)
                r = {"size": size, "variants": v, "marker": marker, **row}
                if planner == "approx" and steps["exact"] is not None and steps["approx"] is not None:
                    r["ratio_lo"], r["ratio_hi"] = (round(x, 4) for x in paired_ratio(steps["exact"], steps["approx"]))
                rows.append(r)
                print({k: r[k] for k in r if k != "solver"}, flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.replot:
        with atomic_path(a.out / "planning_scale.csv") as p:
            pd.DataFrame(rows).to_csv(p, index=False, lineterminator="\n")
    md = table(rows)
    with atomic_path(a.out / "planning_scale.md") as p:
        Path(p).write_text(
            f"# Planning scale: exact vs approximate `bayes` ({a.episodes} episodes per cell, trials={a.trials}, "
            f"family seed {a.seed})\n\n" + md + "\nexact states: reachable (position, belief) states (reachable solver) or "
            "subsets x cells (dense solver); exact floor: the planner's expected steps from the start, no step limit. "
            "[95%]: bootstrap interval of the ratio over the paired episodes (both planners ran the same episode seeds). "
            "ms/decision: per decision and episode (batches of 100 decided together); the wall clock counts the "
            "other work on a shared machine, the CPU column does not.\n", encoding="utf-8")
    with atomic_path(a.out / "planning_scale.png") as p:
        figure(rows, Path(p))
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
