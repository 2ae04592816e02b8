"""Does the data's own signal of thin coverage find the wrong models? (issue 20, the directed round's default)

    nice -n 10 python benchmarks/thin_data.py --runs /tmp/scale20/runs --runs /tmp/scale112/runs --runs /tmp/regq \\
        --quality results/scaling/quality_v3.csv --quality results/models/quality.csv --out results/scaling/thin_data.csv

For every dataset ``RUNS/<world>/dataset_seed<k>.npz``, its random collection only (a directed round
appended later is cut off): the states the data need (``state_count.count_states``) and, per
state, the cells where it differs from another state that no sample fitting it alone saw
(``state_count.unconfirmed_cells``: what ``mtrlx train-rbm`` reports, and where it suggests a
directed round). Beside it, the verdict of the ``likelihood`` model trained on that dataset with
the default commands (from the quality CSVs: map, goal and marker blocks and informed samples
>= 0.99, ``states_found`` = V), so the table says whether the signal flags the models that are
wrong, and how many right ones it flags too. The world's variant files are read only for that
verdict, never for the signal. Writes the CSV, ``.md`` (the table) and ``_summary.md`` (the counts the README
includes); ``--md`` writes both from the CSV only.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mtrlx.data.collect import Dataset, load_dataset  # noqa: E402
from mtrlx.io_utils import atomic_path, atomic_write_text, git_commit  # noqa: E402
from mtrlx.models.state_count import count_states  # noqa: E402
from mtrlx.models.state_maps import informative_mask  # noqa: E402

TARGETS = ("map_acc_min", "goal_acc_min", "marker_acc_min", "informed_right")


def random_round(ds: Dataset) -> Dataset:
    """The first (random) collection of ``ds``: a directed round appended later is cut off, so the
    signal is the one ``train-rbm`` gave before that round (one sample per episode, rounds in order)."""
    rounds = ds.meta.get("rounds") or []
    if len(rounds) < 2:
        return ds
    sizes = [int(r["config"]["episodes"]) for r in rounds]
    if sum(sizes) != len(ds):
        raise SystemExit(f"{ds.meta.get('world')}: rounds of {sizes} episodes but {len(ds)} samples")
    n = sizes[0]
    return Dataset(ds.images[:n], ds.masks[:n], ds.variants[:n], ds.lengths[:n], ds.outcomes[:n], ds.meta)


def measure(path: Path) -> dict[str, object]:
    t = time.process_time()
    ds = random_round(load_dataset(path))
    found = count_states(ds, informative_mask(ds.images, ds.masks))
    un = found.unconfirmed
    return {"world": path.parent.name, "seed": int(path.stem.rsplit("seed", 1)[1]), "samples": len(ds),
            "states_found": found.n_states, "states_unconfirmed": sum(1 for n in un if n),
            "unconfirmed_cells": int(sum(un)), "flagged": bool(sum(un)), "cpu_s": round(time.process_time() - t, 1)}


def verdicts(paths: list[Path]) -> pd.DataFrame:
    q = pd.concat([pd.read_csv(p) for p in paths])
    q = q[q["posterior"] == "likelihood"]
    ok = (q[list(TARGETS)] >= 0.99).all(axis=1) & (q["states_found"] == q["n_variants"])
    return q.assign(model_right=ok)[["world", "seed", "n_variants", "model_right"]].drop_duplicates(["world", "seed"])


def summary(df: pd.DataFrame, md: str = "results/scaling/thin_data.md") -> str:
    """The counts the README quotes, computed here (included there between markers)."""
    known = df.dropna(subset=["model_right"])
    right = known["model_right"].astype(bool)
    flagged = known["flagged"].astype(bool)
    from mtrlx.registry import worlds

    reg = df[df["world"].astype(str).isin(set(worlds.names()))]
    unscored = len(df) - len(known)
    return (f"Over {len(df)} random datasets" + (f" ({len(reg)} of registered worlds)" if len(reg) else "")
            + ", with the `likelihood` model trained on each scored by the quality CSVs"
            + (f" ({unscored} without a verdict there)" if unscored else "")
            + f": the signal flags **{int((~right & flagged).sum())} of the {int((~right).sum())} wrong models** and "
            f"{int((right & flagged).sum())} of the {int(right.sum())} right ones"
            + (f"; on the registered worlds it flags {int(reg['flagged'].sum())} of {len(reg)} datasets" if len(reg) else "")
            + f" (`{md}` has every row).\n")


def table(df: pd.DataFrame, md: str = "results/scaling/thin_data.md") -> str:
    lines = ["**Thin data against wrong models** (`python benchmarks/thin_data.py`)", "", summary(df, md),
             "| world | seed | V | states found | states with unconfirmed cells | unconfirmed cells | model right |",
             "|---|---:|---:|---:|---:|---:|---|"]
    for r in df.sort_values(["world", "seed"]).itertuples():
        mr = "" if pd.isna(r.model_right) else ("yes" if r.model_right else "**no**")
        lines.append(f"| {r.world} | {r.seed} | {'' if pd.isna(r.n_variants) else int(r.n_variants)} | {r.states_found} "
                     f"| {r.states_unconfirmed} | {r.unconfirmed_cells} | {mr} |")
    return "\n".join(lines) + "\n"


def _write(df: pd.DataFrame, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        df.to_csv(tmp, index=False, lineterminator="\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, action="append", default=[])
    ap.add_argument("--quality", type=Path, action="append", default=[])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "scaling" / "thin_data.csv")
    ap.add_argument("--md", action="store_true", help="only write OUT with .md from the CSV")
    a = ap.parse_args(argv)
    if not a.md:
        done = pd.read_csv(a.out) if a.out.exists() else pd.DataFrame(columns=["world", "seed"])
        have = set(zip(done["world"], done["seed"].astype(int), strict=True))
        rows = done.to_dict("records")
        for runs in a.runs:
            for p in sorted(runs.glob("*/dataset_seed*.npz")):
                key = (p.parent.name, int(p.stem.rsplit("seed", 1)[1]))
                if key in have or p.parent.name == "worlds":
                    continue
                rows.append({**measure(p), "commit": git_commit()})
                print(rows[-1], flush=True)
                _write(pd.DataFrame(rows), a.out)  # after every dataset: an interrupted run resumes
        df = pd.DataFrame(rows)
        if a.quality:  # the verdicts merged afresh, so a quality CSV given later fills them in
            df = df.drop(columns=[c for c in ("n_variants", "model_right") if c in df]).merge(
                verdicts(a.quality), on=["world", "seed"], how="left")
        _write(df, a.out)
    df = pd.read_csv(a.out)
    if "model_right" not in df:
        df = df.assign(n_variants=float("nan"), model_right=float("nan"))
    name = a.out.with_suffix(".md")
    shown = str(name.relative_to(ROOT)) if name.is_relative_to(ROOT) else str(name)
    md = table(df, shown)
    atomic_write_text(name, md)
    atomic_write_text(a.out.with_name(a.out.stem + "_summary.md"), summary(df, shown))
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
