"""The model at scale in one figure, drawn from the committed CSVs (no training, seconds to run).

    python benchmarks/scale_figures.py        # -> results/scaling/model_at_scale.png

Three panels, one question each (issue 20, item 8):

1. **Quality against size and variants**: the ``likelihood`` model's worst block score
   (``min(goal_acc_min, marker_acc_min)``, then the worst seed) on the random data
   (``results/scaling/quality_v3.csv``), one line per size, and after a directed second round where
   one was run (``results/scaling/directed.csv``, stars; the 0.99 target dashed).
2. **Coverage, random against directed**: the share of samples that saw the marker with the
   variant's good goal, per world that had a directed round (``directed.csv``).
3. **Fallback share**: ``mtrl-bayes``'s episodes whose model hypotheses were all contradicted, per
   world of the scale grid (``results/planning/mtrl_bayes_grid.csv``), by size and variants; a
   ring marks a model given a directed round.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import NullLocator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SIZES = (28, 56, 112)
COLOURS = {28: "tab:blue", 56: "tab:orange", 112: "tab:green"}


def draw(out: Path) -> Path:
    q = pd.read_csv(ROOT / "results/scaling/quality_v3.csv")
    q = q[q.posterior == "likelihood"].assign(block=lambda d: d[["goal_acc_min", "marker_acc_min"]].min(axis=1))
    d = pd.read_csv(ROOT / "results/scaling/directed.csv")
    d = d[d.posterior == "likelihood"].assign(
        block=lambda x: x[["after_goal_acc_min", "after_marker_acc_min"]].min(axis=1))
    g = pd.read_csv(ROOT / "results/planning/mtrl_bayes_grid.csv")
    g["directed_episodes"] = g["directed_episodes"].fillna(0)  # rows from before the option: none

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    for z in SIZES:
        w = q[q["size"] == z].groupby("n_variants")["block"].min()
        ax[0].plot(w.index, w.values, "o-", color=COLOURS[z], label=f"{z}x{z} random data (worst seed)")
        dz = d[d["size"] == z]
        if len(dz):
            ax[0].plot(dz.variants, dz.block, "*", ms=13, color=COLOURS[z], mec="k",
                       label=f"{z}x{z} after a directed round (each seed)")
    ax[0].axhline(0.99, ls="--", color="grey", lw=1)
    ax[0].set(ylim=(0, 1.02),
              xlabel="variants", ylabel="worst goal / marker block right",
              title="likelihood model: worst block score")
    ax[0].legend(fontsize=7, loc="lower left")

    labels = [f"{r.world.replace('-behind', '')} s{r.seed}" for r in d.itertuples()]
    x = range(len(d))
    ax[1].bar([i - 0.2 for i in x], d.random_marker_and_good, 0.4, label="random (2000 episodes)")
    ax[1].bar([i + 0.2 for i in x], d.directed_marker_and_good, 0.4, label="directed (1000 episodes)")
    ax[1].set_xticks(list(x), labels, rotation=60, ha="right", fontsize=7)
    ax[1].set(ylim=(0, 1.05), ylabel="samples that saw the marker with the good goal",
              title="coverage: random against directed")
    ax[1].legend(fontsize=8)

    for z in SIZES:
        gz = g[g["size"] == z].groupby("variants")["fallback_share"].max()
        ax[2].plot(gz.index, gz.values, "o-", color=COLOURS[z], label=f"{z}x{z} (worst marker placement)")
        dz = g[(g["size"] == z) & (g.directed_episodes > 0)]
        ax[2].plot(dz.variants, dz.fallback_share, "o", ms=12, mfc="none", mec=COLOURS[z])
    ax[2].plot([], [], "o", ms=12, mfc="none", mec="k", label="model given a directed round")
    ax[2].set(ylim=(-0.02, 1.0),
              xlabel="variants", ylabel="share of episodes",
              title="mtrl-bayes: fallback share (model contradicted)")
    ax[2].legend(fontsize=7)
    for a in (ax[0], ax[2]):
        a.set_xscale("log", base=2)
        a.xaxis.set_minor_locator(NullLocator())
        a.set_xticks([2, 4, 8, 16], ["2", "4", "8", "16"])
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "results/scaling/model_at_scale.png")
    print(f"wrote {draw(ap.parse_args().out)}")


if __name__ == "__main__":
    main()
