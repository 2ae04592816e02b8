"""The per-world pipeline's cost against grid size, from a scale-study stages CSV (issue 20, item 6).

    nice -n 5 python benchmarks/scaling.py run --sizes 28,56,112 --variants 2 --seeds 0 \\
        --agents mtrl0,mtrl-info,mtrl-bayes --runs /tmp/cost/runs --out /tmp/cost/out --csv stages_cost.csv
    cp /tmp/cost/out/stages_cost.csv results/scaling/pipeline_cost_stages.csv   # not stages*.csv: the figures glob those
    python benchmarks/pipeline_cost.py --stages results/scaling/pipeline_cost_stages.csv   # writes pipeline_cost.md

The pipeline is what a user runs for one new world: collect, train-vae, train-rbm, then 100
evaluation episodes each of ``mtrl0``, ``mtrl-info`` and ``mtrl-bayes``; each stage ran in a fresh
process (``scaling.py``), so its CPU seconds and peak resident memory are its own. The table gives,
per size (mean over the seeds and variant counts in the CSV), each stage's CPU seconds, the
pipeline's sum, that sum as a multiple of the smallest size's, and the largest peak memory of any
stage. The quality stage (scoring the model on held-out maps) is not part of the pipeline: a user
does not run it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

PIPELINE = (("collect", ""), ("train-vae", ""), ("train-rbm", ""),
            ("evaluate", "mtrl0"), ("evaluate", "mtrl-info"), ("evaluate", "mtrl-bayes"))


def cost_table(st: pd.DataFrame) -> str:
    st = st[st["status"] == "done"].copy()
    st["agent"] = st["agent"].fillna("").astype(str)
    rows = []
    for size, g in st.groupby("size"):
        r: dict[str, object] = {"size": int(size)}
        total, wall, complete = 0.0, 0.0, True
        for stage, agent in PIPELINE:
            s = g[(g["stage"] == stage) & (g["agent"] == agent)]
            name = agent or stage
            if s.empty:
                r[name], complete = float("nan"), False
                continue
            cpu = float(s["cpu_seconds"].mean())
            r[name] = cpu
            total += cpu
            wall += float(s["seconds"].mean())
        r["total"] = total if complete else float("nan")
        r["wall"] = wall if complete else float("nan")
        r["peak_gb"] = float(g["peak_rss_mb"].max()) / 1024.0
        r["commit"] = ", ".join(sorted({str(c)[:7] for c in g["commit"]}))
        rows.append(r)
    df = pd.DataFrame(rows).sort_values("size")
    base = float(df["total"].iloc[0])
    names = [a or s for s, a in PIPELINE]
    lines = ["| size | cells | " + " | ".join(names) + " | pipeline CPU s | x smallest | wall s | peak memory GB | commit |",
             "|---:|---:|" + "---:|" * len(names) + "---:|---:|---:|---:|---|"]
    for r in df.to_dict("records"):
        size = int(r["size"])  # type: ignore[call-overload]
        cells = " | ".join(f"{r[n]:.1f}" for n in names)
        lines.append(f"| {size} | {size * size:,} | {cells} | {r['total']:.1f} | x{r['total'] / base:.1f} | "
                     f"{r['wall']:.1f} | {r['peak_gb']:.2f} | {r['commit']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", type=Path, required=True, help="a scaling.py stages CSV")
    ap.add_argument("--out", type=Path, default=None, help="default: pipeline_cost.md beside the CSV")
    a = ap.parse_args(argv)
    from mtrlx.io_utils import atomic_write_text

    md = cost_table(pd.read_csv(a.stages))
    atomic_write_text(a.out or a.stages.with_name("pipeline_cost.md"), md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
