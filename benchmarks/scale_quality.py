"""The model's quality on the scale grid against issue 20's targets, default commands throughout.

    nice -n 10 python benchmarks/scale_quality.py --sizes 28,56 --variants 2,4,8,16 --seeds 0,1,2 \
        --runs /tmp/scale20/runs --out results/scaling/quality_v3.csv [--refit-rbm]

For every (size, variants, seed): the ``marker-goals`` world that ``benchmarks/scaling.py`` builds
(family seed = model seed, ``--marker``), its model collected and trained with the default commands
where missing (``models.quality.quality_rows``; ``--refit-rbm`` refits the RBM and tuned decoder on
the existing VAE first, for a model change that leaves data and VAE alone), then scored under the
``alg1`` and ``likelihood`` posteriors on 1000 held-out random maps, beside the random data's
coverage (``collect.coverage_summary``). Writes the CSV (one row per world, seed and posterior;
resumable: rows there are kept) and ``.md`` with each row's verdict against the targets:
map, goal, marker and informed >= 0.99, start share within 0.05 of 1 / V, ``states_found`` = V
(the uninformed share is shown but not judged where the held-out set has fewer than 20 such maps).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from scaling import world_dir  # noqa: E402

from mtrlx.data.collect import coverage_summary, dataset_path, load_dataset  # noqa: E402
from mtrlx.io_utils import atomic_write_text, git_commit  # noqa: E402
from mtrlx.models.checkpoint import rbm_path  # noqa: E402
from mtrlx.models.quality import quality_rows  # noqa: E402
from mtrlx.models.train import train_rbm_for  # noqa: E402
from mtrlx.worlds.generate import FamilyParams, generate_world  # noqa: E402
from mtrlx.worlds.world import load_world  # noqa: E402

POSTERIORS = ("alg1", "likelihood")


def verdict(r: pd.Series) -> str:
    V = int(r.n_variants)
    miss = [f"{k.split('_')[0]} {r[k]:.3f}" for k in ("map_acc_min", "goal_acc_min", "marker_acc_min",
                                                     "informed_right") if not r[k] >= 0.99]
    if not pd.isna(r.start_share_min) and not abs(r.start_share_min - 1 / V) <= 0.05:  # NaN: the start shows the marker
        miss.append(f"start {r.start_share_min:.3f}")
    if r.uninformed_n >= 20 and not abs(r.uninformed_share_min - 1 / V) <= 0.05:
        miss.append(f"uninformed {r.uninformed_share_min:.3f}")
    if "variants_scored" in r and not pd.isna(r.variants_scored) and int(r.variants_scored) < V:
        miss.append(f"scored {int(r.variants_scored)} of {V} variants")  # no held-out map showed the rest
    if int(r.states_found) != V:
        miss.append(f"states {int(r.states_found)}")
    return "yes" if not miss else "no: " + ", ".join(miss)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="28,56")
    ap.add_argument("--variants", default="2,4,8,16")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--marker", default="behind")
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--out", type=Path, default=Path("results/scaling/quality_v3.csv"))
    ap.add_argument("--refit-rbm", action="store_true")
    ap.add_argument("--md", action="store_true", help="only write OUT with .md from the CSV at OUT")
    a = ap.parse_args()
    if a.md:
        return write_md(a.out)
    rows = pd.read_csv(a.out).to_dict("records") if a.out.exists() else []
    done = {(r["world"], int(r["seed"])) for r in rows}
    for seed in map(int, a.seeds.split(",")):
        for size in map(int, a.sizes.split(",")):
            for V in map(int, a.variants.split(",")):
                wd = world_dir(a.runs, size, V, seed, a.marker)
                if not wd.exists():
                    generate_world(FamilyParams(height=size, width=size, variants=V, marker=a.marker, seed=seed), wd)
                w = load_world(wd)
                if (w.name, seed) in done:
                    continue
                t0 = time.perf_counter()
                if a.refit_rbm and rbm_path(a.runs, w.name, seed).exists():
                    train_rbm_for(a.runs, w, seed)
                qs = quality_rows(a.runs, w, [seed], posteriors=POSTERIORS)
                cov = coverage_summary(load_dataset(dataset_path(a.runs, w.name, seed), w), w)
                for q in qs:
                    rows.append({**q, "size": size, "marker": a.marker, "cov_marker_and_good": round(cov["marker_and_good"], 4),
                                 "cov_goal_min": round(cov["goal_min"], 4), "seconds": round(time.perf_counter() - t0, 1),
                                 "commit": git_commit()})
                atomic_write_text(a.out, pd.DataFrame(rows).to_csv(index=False))
                write_md(a.out)
                print(w.name, seed, [(q["posterior"], round(q["goal_acc_min"], 3), round(q["marker_acc_min"], 3),
                                      round(q["start_share_min"], 3)) for q in qs], flush=True)
    write_md(a.out)


def write_md(path: Path) -> None:
    """``path`` with ``.md``: the table and the count of rows meeting every target. Also takes a
    ``mtrlx model-quality`` CSV (``--md``): no size or coverage columns, the ``exact`` rows left out."""
    d = pd.read_csv(path)
    d = d[d.posterior.isin(POSTERIORS)].copy()
    if "size" not in d:
        d["size"], d["cov_marker_and_good"] = 0, float("nan")
    lines = ["| world | V | seed | posterior | states found | map | goal | marker | informed right | start min (1/V) "
             "| uninformed min (n) | marker+good cov. | targets |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in d.sort_values(["size", "n_variants", "world", "seed", "posterior"]).iterrows():
        lines.append(f"| {r.world} | {r.n_variants} | {r.seed} | {r.posterior} | {r.states_found} | {r.map_acc_min:.3f} "
                     f"| {r.goal_acc_min:.3f} | {r.marker_acc_min:.3f} | {r.informed_right:.3f} "
                     f"| {r.start_share_min:.3f} ({1 / r.n_variants:.3f}) | {r.uninformed_share_min:.3f} ({r.uninformed_n}) "
                     f"| {r.cov_marker_and_good:.3f} | {verdict(r)} |")
    ok = d.apply(verdict, axis=1).eq("yes")
    summary = [f"{ok[d.posterior == p].sum()} of {(d.posterior == p).sum()} {p} rows meet every target." for p in POSTERIORS]
    atomic_write_text(path.with_suffix(".md"), "\n".join(lines) + "\n\n" + " ".join(summary) + "\n")


if __name__ == "__main__":
    main()
