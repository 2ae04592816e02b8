"""The sweep's outputs: the tidy per-seed table, one ablation figure per swept option, ``SWEEP.md``.

``sweep.csv`` has one row per (world, agent row, seed): ``world, row, agent, seed, episodes,
success, failure, timeout, reward, length, return`` and then every agent option as its own column
(the value the agent ran with, read from the episode CSV; empty where an agent lacks the option).

Intervals: the 95% interval of a cell is over the seed means (each seed is its own collect, train
and evaluate), the project's table interval ``mtrlx.evaluate.stats.mean_interval`` (Student's t with n - 1
degrees of freedom, skewness-corrected; see that module); with one seed there is none (NaN).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mtrlx.errors import DataError
from mtrlx.io_utils import atomic_path, atomic_write_text

METRICS = ("success", "failure", "timeout", "reward", "length", "return")
_BASE = ("world", "agent", "seed", "episode", "variant", "variant_name", "steps", "outcome", "final_reward", "return")
#: The reference drawn in every ablation figure.
FLOOR_AGENT = "bayes"


def row_label(path: Path) -> str:
    """``bw-h__mtrl0[samples=3]__seed10.csv`` -> ``mtrl0[samples=3]``."""
    parts = Path(path).name[: -len(".csv")].split("__")
    if len(parts) < 3:
        raise DataError(f"{path}: not an episode file name (<world>__<agent>__seed<k>.csv)")
    return "__".join(parts[1:-1])


def per_seed(files: Sequence[Path]) -> pd.DataFrame:
    """One row per episode file: its world, row label, agent, seed, metrics and option values."""
    rows = []
    for f in files:
        try:
            df = pd.read_csv(f)
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
            raise DataError(f"{f}: unreadable episode CSV ({e})") from None
        if df.empty or "outcome" not in df:
            raise DataError(f"{f}: not an episode CSV")
        oc = df["outcome"]
        r: dict[str, Any] = {
            "world": str(df["world"].iloc[0]), "row": row_label(f), "agent": str(df["agent"].iloc[0]),
            "seed": int(df["seed"].iloc[0]), "episodes": len(df),
            "success": float((oc == "success").mean()), "failure": float((oc == "failure").mean()),
            "timeout": float((oc == "timeout").mean()), "reward": float(df["final_reward"].mean()),
            "length": float(df["steps"].mean()), "return": float(df["return"].mean()),
        }
        for c in df.columns:
            if c not in _BASE:
                r[c] = df[c].iloc[0]
        rows.append(r)
    out = pd.DataFrame(rows)
    fixed = ["world", "row", "agent", "seed", "episodes", *METRICS]
    opts = sorted(c for c in out.columns if c not in fixed)
    return out[fixed + opts].sort_values(["world", "row", "seed"], kind="stable").reset_index(drop=True)


def write_sweep_table(files: Sequence[Path], out: Path) -> pd.DataFrame:
    df = per_seed(files)
    with atomic_path(out) as tmp:
        df.to_csv(tmp, index=False, float_format="%.6g", lineterminator="\n")
    return df


def interval(x: Sequence[float], bounds: tuple[float, float] | None = None) -> tuple[float, float, float]:
    """``(mean, low, high)`` of the 95% interval over ``x`` (seed means): ``stats.mean_interval``,
    cut to ``bounds`` (the values the metric can take)."""
    from mtrlx.evaluate.stats import clip_interval, mean_interval

    m, lo, hi = mean_interval(np.asarray(x, dtype=np.float64))
    c_lo, c_hi = clip_interval(lo, hi, bounds)
    return float(m), float(c_lo), float(c_hi)


def metric_bounds(metric: str, world: str) -> tuple[float, float] | None:
    """A rate lies in [0, 1], a length in [0, the world's max_steps]."""
    from mtrlx.evaluate.runner import world_max_steps

    if metric in ("success", "failure", "timeout") or metric.endswith("_rate"):
        return (0.0, 1.0)
    if metric in ("length", "steps"):
        return (0.0, world_max_steps(world))
    return None


def over_seeds(df: pd.DataFrame, metrics: Sequence[str] = ("success", "length")) -> pd.DataFrame:
    """Per (world, row): seeds, and each metric's mean and 95% interval (``_lo``, ``_hi``) over seeds."""
    rows = []
    for (w, r), g in df.groupby(["world", "row"], sort=True):
        d: dict[str, Any] = {"world": w, "row": r, "agent": g["agent"].iloc[0], "seeds": len(g)}
        for m in metrics:
            d[m], d[f"{m}_lo"], d[f"{m}_hi"] = interval(g[m], metric_bounds(m, str(w)))
        for c in df.columns:
            if c not in ("world", "row", "agent", "seed", "episodes", *METRICS):
                d[c] = g[c].iloc[0]
        rows.append(d)
    return pd.DataFrame(rows)


def _families(rows: Mapping[str, Mapping[str, Any]], option: str) -> dict[str, list[str]]:
    """Row labels sweeping ``option``, grouped by agent and the other options they fix."""
    out: dict[str, list[str]] = {}
    for label, r in rows.items():
        if option not in r.get("swept", ()) or r.get("agent") == FLOOR_AGENT:
            continue
        others = {k: v for k, v in dict(r.get("options", {})).items() if k != option}
        fam = r["agent"] + (" [" + ",".join(f"{k}={v}" for k, v in sorted(others.items())) + "]" if others else "")
        out.setdefault(fam, []).append(label)
    return out


def _x_positions(values: Sequence[Any]) -> tuple[list[float], list[str], bool]:
    """Numeric values at their value (log axis when they span a decade and are > 0), others in order."""
    try:
        nums = [float(v) for v in values]
    except (TypeError, ValueError):
        names = sorted({str(v) for v in values})
        return [float(names.index(str(v))) for v in values], names, False
    log = min(nums) > 0 and max(nums) / min(nums) >= 10
    return nums, [], log


def ablation_figure(table: Path, option: str, rows: Mapping[str, Mapping[str, Any]], out: Path) -> dict[str, Any]:
    """Success and mean length against ``option``'s value, 95% intervals over seeds, per agent and
    world; ``bayes`` (swept the same way where it is, else at its default) as the floor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = over_seeds(pd.read_csv(table))
    worlds = sorted(s["world"].unique())
    fams = _families(rows, option)
    fig, axes = plt.subplots(2, len(worlds), figsize=(4.2 * len(worlds), 6.4), squeeze=False)
    cats: list[str] = []
    for j, w in enumerate(worlds):
        sw = s[s["world"] == w]
        for i, metric in enumerate(("success", "length")):
            ax = axes[i][j]
            for fam, labels in sorted(fams.items()):
                g = sw[sw["row"].isin(labels)].copy()
                if g.empty or option not in g:
                    continue
                xs, names, log = _x_positions(list(g[option]))
                g["_x"] = xs
                g = g.sort_values("_x")
                cats = names or cats
                err = np.vstack([(g[metric] - g[f"{metric}_lo"]).fillna(0), (g[f"{metric}_hi"] - g[metric]).fillna(0)])
                ax.errorbar(g["_x"], g[metric], yerr=np.clip(err, 0, None), marker="o", capsize=3, label=fam)
                if log:
                    ax.set_xscale("log")
            _floor(ax, sw, rows, option, metric)
            if cats:
                ax.set_xticks(range(len(cats)), cats)
            ax.set_title(f"{w}: {metric}")
            ax.set_xlabel(option)
            ax.grid(alpha=0.3)
            if metric == "success":
                ax.set_ylim(-0.02, 1.02)
    axes[0][0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"{option}: mean over seeds, 95% interval over seeds")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return {"families": sorted(fams)}


def _floor(ax: Any, sw: pd.DataFrame, rows: Mapping[str, Mapping[str, Any]], option: str, metric: str) -> None:
    swept = [lab for lab, r in rows.items() if r.get("agent") == FLOOR_AGENT and option in r.get("swept", ())]
    g = sw[sw["row"].isin(swept)]
    if len(g) > 1 and option in g:
        xs, _, _ = _x_positions(list(g[option]))
        g = g.assign(_x=xs).sort_values("_x")
        ax.plot(g["_x"], g[metric], "k--", lw=1, label=f"{FLOOR_AGENT} (floor)")
        return
    plain = sw[sw["row"] == FLOOR_AGENT]
    if not plain.empty:
        ax.axhline(float(plain[metric].iloc[0]), color="k", ls="--", lw=1, label=f"{FLOOR_AGENT} (floor)")


def _cell(r: Mapping[str, Any], metric: str, digits: int) -> str:
    m, lo, hi = r[metric], r[f"{metric}_lo"], r[f"{metric}_hi"]
    if lo != lo:
        return f"{m:.{digits}f}"
    if lo == hi:  # every seed gave the same value: no spread to build an interval from, not certainty
        return f"{m:.{digits}f} (no spread over seeds)"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def write_sweep_report(table: Path, out: Path, *, name: str, swept: Sequence[str],
                       rows: Mapping[str, Mapping[str, Any]], figures: Sequence[str]) -> None:
    """``SWEEP.md``: per swept option, a table of success and length (mean ± 95% half-width over
    seeds) for every row that sweeps it, and its figure."""
    s = over_seeds(pd.read_csv(table))
    L = [f"# Sweep: {name}", "",
         "Rows: each agent with one option changed (the others at the agent's defaults). Cells: mean over "
         "seeds [95% interval over the seed means: `mtrlx.evaluate.stats.mean_interval`, Student t with n − 1 degrees "
         "of freedom, skewness-corrected; success intervals clipped to [0, 1]; \"no spread over seeds\": every seed gave "
         "the same value]. "
         f"`{FLOOR_AGENT}` is the reference. Per-seed numbers: `sweep.csv`.", ""]
    for opt in swept:
        L += [f"## {opt}", ""]
        if f"ablation_{opt}.png" in figures:
            L += [f"![{opt}](figures/ablation_{opt}.png)", ""]
        L += ["| world | agent | " + opt + " | seeds | success | length |", "|---|---|---|---|---|---|"]
        fams = _families(rows, opt)
        # The reference: bayes swept the same way where it is, else bayes at its defaults.
        floor = [lab for lab, r in rows.items() if r.get("agent") == FLOOR_AGENT and opt in r.get("swept", ())]
        floor = floor or [lab for lab in rows if lab == FLOOR_AGENT]
        for w in sorted(s["world"].unique()):
            for fam, labels in sorted(fams.items()) + [(f"{FLOOR_AGENT} (reference)", floor)]:
                g = s[(s["world"] == w) & s["row"].isin(labels)]
                if g.empty:
                    continue
                if opt in g:
                    g = g.assign(_x=_x_positions(list(g[opt]))[0]).sort_values("_x")
                for r in g.to_dict("records"):
                    val = r.get(opt, "")
                    val = "–" if val != val else val  # an agent without the option (the reference)
                    L.append(f"| {w} | {fam} | {val} | {r['seeds']} | {_cell(r, 'success', 3)} "
                             f"| {_cell(r, 'length', 1)} |")
        L.append("")
    atomic_write_text(out, "\n".join(L) + "\n")


__all__ = ["FLOOR_AGENT", "ablation_figure", "interval", "over_seeds", "per_seed", "row_label",
           "write_sweep_report", "write_sweep_table"]
