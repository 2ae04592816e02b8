"""Tables, summary statistics and ``REPORT.md`` from the per-episode CSVs.

``report(episodes_dir, out_dir)`` reads every ``*.csv`` under ``episodes_dir`` (the files
``mtrlx evaluate`` / ``mtrlx reproduce`` write: ``<world>__<agent>__seed<k>.csv``) and writes
into ``out_dir``:

- ``table_reward.csv`` / ``table_length.csv``: the paper's two tables (rows are worlds, columns are
  agents): mean final reward per episode (+1 success, -1 failure, 0 timeout; SPEC section 4) and
  mean episode length in steps;
- ``summary.csv``: per world and agent the number of episodes and seeds, success / failure /
  timeout rates, mean final reward, mean return (final reward plus bump penalties) and mean length,
  each with a 95% bootstrap confidence interval, plus the normalised scores defined below;
- ``REPORT.md``: the tables beside the paper's numbers (SPEC section 7), the reference agents,
  the scores, links to every figure under ``out_dir/figures`` and the provenance of every number.

Statistics (documented here because the report quotes them):

- The point estimate of a metric is the mean over seeds of the per-seed means, so every seed (an
  independent collect + train + evaluate run) weighs the same. With the same number of episodes
  per seed, which ``reproduce`` always writes, it equals the pooled mean over all episodes.
- The 95% interval is a percentile bootstrap over seeds: the seed means are resampled with
  replacement ``BOOTSTRAP_RESAMPLES`` times and the 2.5% and 97.5% percentiles of the resampled
  means are reported. The resampling generator is ``numpy.random.default_rng(bootstrap_seed)``,
  fresh for each (world, agent), so the output does not depend on which other groups exist and
  is byte-for-byte reproducible. Seeds, not episodes, are the resampled unit because the
  variability that matters (a badly trained model) lives between seeds.
- With a single seed there is nothing between seeds to resample; the interval then falls back to
  an episode-level bootstrap, labelled ``episodes (1 seed)`` in the ``ci_method`` column and in
  the report: it shows episode noise only, not training variability.
- ``score_reward = (R - R_random) / (R_bayes - R_random)`` on mean final reward, and
  ``score_length = (L_random - L) / (L_random - L_bayes)`` on mean length: 0 is the ``random``
  agent, 1 the ``bayes`` agent (exact posterior over the world's own variants). The reward score is
  the headline: the length score alone would reward an agent that runs straight into the nearest
  (possibly wrong) goal, so read it only for agents whose reward score is close to 1.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .errors import DataError
from .io_utils import atomic_write_text

REQUIRED_COLUMNS = ("world", "agent", "seed", "episode", "variant", "steps", "outcome", "final_reward", "return")
INT_COLUMNS = ("seed", "episode", "variant", "steps")
FLOAT_COLUMNS = ("final_reward", "return")
OUTCOMES = ("success", "failure", "timeout")
#: Columns every evaluate CSV may carry that are not agent options.
NON_OPTION_COLUMNS = frozenset(REQUIRED_COLUMNS) | {"variant_name"}

#: (column in summary.csv, per-episode quantity) in report order.
METRICS = ("success_rate", "failure_rate", "timeout_rate", "final_reward", "return", "length")

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
_CHUNK = 1_000  # resamples drawn at a time, to bound memory for episode-level bootstraps

#: The paper's tables (SPEC section 7): world -> agent -> (mean reward, mean length).
PAPER_RESULTS: dict[str, dict[str, tuple[float, float]]] = {
    "bw-e": {"strl": (0.21, 184.19), "mtrl0": (0.99, 46.20), "mtrl-alpha": (0.99, 46.29)},
    "bw-h": {"strl": (0.23, 183.64), "mtrl0": (0.92, 54.0), "mtrl-alpha": (0.99, 45.8)},
}

AGENT_ORDER = ("random", "strl", "mtrl0", "mtrl-alpha", "mtrl-info", "bayes", "oracle")
WORLD_ORDER = ("bw-e", "bw-h")
AGENT_TITLES = {
    "random": "random", "strl": "STRL", "mtrl0": "MTRL-0", "mtrl-alpha": "MTRL-α",
    "mtrl-info": "MTRL-info", "bayes": "bayes", "oracle": "oracle",
}
FIGURE_SUFFIXES = (".png", ".gif", ".svg", ".jpg", ".jpeg")


# ----------------------------------------------------------------------------- reading


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_episode_csv(path: str | Path) -> pd.DataFrame:
    """Read and check one per-episode CSV; any fault is a one-line ``DataError`` naming the file.

    The result has the typed required columns, the option columns as strings, and ``_line`` (the
    line number in the file, header = 1) for later messages.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DataError(f"{path}: cannot read episode CSV ({e.strerror or e})") from None
    if not raw.strip():
        raise DataError(f"{path}: empty file, not an episode CSV")
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise DataError(f"{path}: line {line}: not UTF-8 text, not an episode CSV") from None
    try:
        # Everything as text first: type checks below then report the offending line and value.
        # Blank lines are kept (as empty rows) so that row i is line i + 2.
        df = pd.read_csv(io.BytesIO(raw), dtype=str, keep_default_na=False, skip_blank_lines=False)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty file, not an episode CSV") from None
    except pd.errors.ParserError as e:
        m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", str(e))
        if m:
            raise DataError(
                f"{path}: line {m.group(2)}: expected {m.group(1)} fields, saw {m.group(3)}"
            ) from None
        raise DataError(f"{path}: malformed CSV ({str(e).strip().splitlines()[-1]})") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(
            f"{path}: not an mtrlx episode CSV (missing column{'s' if len(missing) > 1 else ''} "
            f"{', '.join(missing)})"
        )
    if df.columns.duplicated().any():
        dup = sorted(set(df.columns[df.columns.duplicated()]))
        raise DataError(f"{path}: line 1: duplicate column {', '.join(dup)}")
    # A trailing blank line is not a row; blank lines inside the data are faults reported below.
    while len(df) and (df.iloc[-1].fillna("") == "").all():
        df = df.iloc[:-1]
    if len(df) == 0:
        raise DataError(f"{path}: no episode rows (only a header)")
    df = df.fillna("")  # short rows give NaN; treat them like empty fields
    lines = np.arange(len(df)) + 2

    def fail(i: int, msg: str) -> None:
        raise DataError(f"{path}: line {int(lines[i])}: {msg}")

    out = pd.DataFrame(index=df.index)
    for col in ("world", "agent"):
        s = df[col].str.strip()
        bad = np.flatnonzero((s == "").to_numpy())
        if bad.size:
            fail(int(bad[0]), f"empty {col!r}")
        out[col] = s
    for col in INT_COLUMNS:
        v = pd.to_numeric(df[col].str.strip(), errors="coerce")
        arr = v.to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(arr) | (arr != np.round(arr)) | (arr < 0))
        if bad.size:
            fail(int(bad[0]), f"{col!r} must be a non-negative integer, got {df[col].iloc[int(bad[0])]!r}")
        out[col] = arr.astype(np.int64)
    o = df["outcome"].str.strip()
    bad = np.flatnonzero(~o.isin(OUTCOMES).to_numpy())
    if bad.size:
        fail(int(bad[0]), f"outcome must be one of {', '.join(OUTCOMES)}, got {df['outcome'].iloc[int(bad[0])]!r}")
    out["outcome"] = o
    for col in FLOAT_COLUMNS:
        arr = pd.to_numeric(df[col].str.strip(), errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            fail(int(bad[0]), f"{col!r} must be a finite number, got {df[col].iloc[int(bad[0])]!r}")
        out[col] = arr
    # The final reward must agree with the outcome, or the tables would mix two meanings of "reward".
    sign = np.sign(out["final_reward"].to_numpy())
    expect = out["outcome"].map({"success": 1.0, "failure": -1.0, "timeout": 0.0}).to_numpy()
    bad = np.flatnonzero(sign != expect)
    if bad.size:
        i = int(bad[0])
        fail(i, f"final_reward {df['final_reward'].iloc[i]!r} contradicts outcome {out['outcome'].iloc[i]!r}")
    for col in df.columns:
        if col not in NON_OPTION_COLUMNS:
            out[col] = df[col]
    if "variant_name" in df.columns:
        out["variant_name"] = df["variant_name"]
    out["_line"] = lines
    out["_file"] = str(path)
    return out.reset_index(drop=True)


def episode_files(episodes_dir: str | Path) -> list[Path]:
    """The ``*.csv`` files directly under ``episodes_dir``, sorted by name."""
    d = Path(episodes_dir)
    if not d.is_dir():
        raise DataError(f"{d}: no such episodes folder (make it with `mtrlx evaluate` or `mtrlx reproduce`)")
    files = sorted(p for p in d.glob("*.csv") if p.is_file())
    if not files:
        raise DataError(f"{d}: no episode CSV files (make them with `mtrlx evaluate` or `mtrlx reproduce`)")
    return files


def read_episodes(files: Iterable[str | Path]) -> pd.DataFrame:
    """Concatenate checked episode CSVs; an episode present twice is refused, naming both places."""
    frames = [read_episode_csv(p) for p in files]
    if not frames:
        raise DataError("no episode CSV files given")
    df = pd.concat(frames, ignore_index=True, sort=False)
    key = ["world", "agent", "seed", "episode"]
    dup = df.duplicated(key, keep=False)
    if dup.any():
        rows = df[dup].sort_values(key + ["_file", "_line"])
        a, b = rows.iloc[0], rows.iloc[1]
        raise DataError(
            f"{b['_file']}: line {b['_line']}: episode {b['episode']} of {b['world']}/{b['agent']} seed "
            f"{b['seed']} also appears in {a['_file']} line {a['_line']}"
        )
    return df


# ----------------------------------------------------------------------------- statistics


def _order(values: Iterable[str], preferred: Sequence[str]) -> list[str]:
    vals = set(values)
    return [v for v in preferred if v in vals] + sorted(vals - set(preferred))


def bootstrap_ci(
    units: np.ndarray, *, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED, level: float = 0.95
) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of the mean of ``units`` ``(n, m)`` for each of the m columns.

    Units are resampled with replacement (``rng.integers(0, n, (chunk, n))`` in chunks of
    ``_CHUNK`` resamples from ``default_rng(seed)``); returns ``(low, high)`` arrays of shape ``(m,)``.
    """
    x = np.asarray(units, dtype=np.float64)
    n = x.shape[0]
    if n < 2:
        return x.mean(0), x.mean(0)
    rng = np.random.default_rng(seed)
    means = np.empty((resamples, x.shape[1]))
    for lo in range(0, resamples, _CHUNK):
        hi = min(resamples, lo + _CHUNK)
        idx = rng.integers(0, n, size=(hi - lo, n))
        means[lo:hi] = x[idx].mean(axis=1)
    a = (1.0 - level) / 2.0
    low, high = np.percentile(means, [100 * a, 100 * (1 - a)], axis=0)
    return low, high


def _per_episode(g: pd.DataFrame) -> np.ndarray:
    o = g["outcome"].to_numpy()
    return np.stack(
        [
            (o == "success").astype(float), (o == "failure").astype(float), (o == "timeout").astype(float),
            g["final_reward"].to_numpy(float), g["return"].to_numpy(float), g["steps"].to_numpy(float),
        ],
        axis=1,
    )


def summarize(df: pd.DataFrame, *, bootstrap_seed: int = BOOTSTRAP_SEED) -> pd.DataFrame:
    """One row per (world, agent): counts, metric means with 95% CIs, normalised scores."""
    rows: list[dict[str, Any]] = []
    for world in _order(df["world"].unique(), WORLD_ORDER):
        dw = df[df["world"] == world]
        for agent in _order(dw["agent"].unique(), AGENT_ORDER):
            g = dw[dw["agent"] == agent].sort_values(["seed", "episode"])
            x = _per_episode(g)
            seeds = g["seed"].to_numpy()
            useeds = np.unique(seeds)
            seed_means = np.stack([x[seeds == s].mean(0) for s in useeds])
            point = seed_means.mean(0)
            if len(useeds) >= 2:
                lo, hi = bootstrap_ci(seed_means, seed=bootstrap_seed)
                method = f"seeds ({len(useeds)})"
            elif len(x) >= 2:
                lo, hi = bootstrap_ci(x, seed=bootstrap_seed)
                method = "episodes (1 seed)"
            else:
                lo, hi = point, point
                method = "none (1 episode)"
            row: dict[str, Any] = {
                "world": world, "agent": agent, "episodes": len(g), "seeds": len(useeds),
                "seed_list": " ".join(str(int(s)) for s in useeds), "ci_method": method,
            }
            for j, m in enumerate(METRICS):
                row[m] = point[j]
                row[f"{m}_lo"] = lo[j]
                row[f"{m}_hi"] = hi[j]
            rows.append(row)
    out = pd.DataFrame(rows)
    out["score_reward"] = np.nan
    out["score_length"] = np.nan
    for world in out["world"].unique():
        sel = out["world"] == world
        ref = out[sel].set_index("agent")
        if "random" in ref.index and "bayes" in ref.index:
            r0, r1 = ref.at["random", "final_reward"], ref.at["bayes", "final_reward"]
            l0, l1 = ref.at["random", "length"], ref.at["bayes", "length"]
            if abs(r1 - r0) > 1e-12:
                out.loc[sel, "score_reward"] = (out.loc[sel, "final_reward"] - r0) / (r1 - r0)
            if abs(l0 - l1) > 1e-12:
                out.loc[sel, "score_length"] = (l0 - out.loc[sel, "length"]) / (l0 - l1)
    # Rounding to what the CSV shows, then + 0.0, keeps "-0.000000" (float noise) out of the output.
    num = out.select_dtypes("float").columns
    out[num] = out[num].round(9) + 0.0
    return out


def tables(summary: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The paper's two tables: rows are worlds, columns are agents (mean reward, mean length)."""
    worlds = _order(summary["world"].unique(), WORLD_ORDER)
    agents = _order(summary["agent"].unique(), AGENT_ORDER)
    out = []
    for metric in ("final_reward", "length"):
        t = summary.pivot(index="world", columns="agent", values=metric).reindex(index=worlds, columns=agents)
        t.index.name = "world"
        t.columns.name = None
        out.append(t)
    return out[0], out[1]


def _csv_text(df: pd.DataFrame, *, index: bool) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=index, float_format="%.6f", lineterminator="\n")
    return buf.getvalue()


# ----------------------------------------------------------------------------- REPORT.md


def _f(x: float, nd: int) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{round(float(x), nd) + 0.0:.{nd}f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str | None = None) -> list[str]:
    al = align or ("l" + "r" * (len(header) - 1))
    sep = ["---:" if a == "r" else ":---" for a in al]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _with_ci(row: pd.Series, m: str, nd: int) -> str:
    return f"{_f(row[m], nd)} [{_f(row[m + '_lo'], nd)}, {_f(row[m + '_hi'], nd)}]"


def _options_of(df: pd.DataFrame) -> dict[tuple[str, str], dict[str, str]]:
    """Per (world, agent): each option column with its distinct values ("a | b" if several)."""
    opt_cols = [c for c in df.columns if c not in NON_OPTION_COLUMNS and not c.startswith("_")]
    out: dict[tuple[str, str], dict[str, str]] = {}
    for (w, a), g in df.groupby(["world", "agent"], sort=True):
        d: dict[str, str] = {}
        for c in opt_cols:
            vals = sorted(set(g[c].dropna().astype(str)) - {""})
            if vals:
                d[c] = " | ".join(vals)
        out[(str(w), str(a))] = d
    return out


def _setup_lines(provenance: dict[str, Any] | None) -> list[str]:
    """A short "Setup" section from ``provenance.json``: what differs from the paper is stated here."""
    if not provenance or not isinstance(provenance.get("step_configs"), dict):
        return []
    cfg = provenance.get("config") or {}
    sc = provenance["step_configs"]
    L = ["## Setup", ""]
    if cfg:
        L.append(f"- seeds {provenance.get('seeds')} (each an independent collect + train + evaluate); "
                 f"{cfg.get('episodes')} evaluation episodes per seed and agent"
                 + ("; **quick smoke run**, not a result" if cfg.get("quick") else "") + ".")
    collect = [f"{c.get('world', k)} {c.get('episodes')} (persistence {c.get('persistence', 0.0)})"
               for k, c in sorted(sc.items()) if k.startswith("collect")]
    if collect:
        L.append(f"- random-walk episodes collected per seed: {', '.join(collect)}. The paper collects 400 "
                 "uniform random episodes; those rarely show a marker and a goal together, so the VAE cannot "
                 "learn which goal goes with which marker (see `mtrlx.collect.CollectConfig` and "
                 "results/models/README.md).")
    for key in sorted(sc):
        c = sc[key]
        if key.startswith("train-vae") and isinstance(c.get("vae"), dict):
            v = c["vae"]
            L.append(f"- {key}: " + ", ".join(f"{k}={v[k]}" for k in sorted(v)) + ".")
        elif key.startswith("train-rbm") and isinstance(c.get("rbm"), dict):
            r = c["rbm"]
            L.append(f"- {key}: " + ", ".join(f"{k}={r[k]}" for k in sorted(r)) + ".")
    L.append("")
    return L


def render_markdown(
    summary: pd.DataFrame, df: pd.DataFrame, files: Sequence[Path], out_dir: Path,
    provenance: dict[str, Any] | None, *, bootstrap_seed: int,
) -> str:
    worlds = _order(summary["world"].unique(), WORLD_ORDER)
    agents = _order(summary["agent"].unique(), AGENT_ORDER)
    s = summary.set_index(["world", "agent"])
    L: list[str] = ["# mtrlx results", ""]
    L.append(
        f"{len(df)} episodes from {len(files)} CSV files; {len(worlds)} worlds, {len(agents)} agents. "
        "Every number below is the mean over seeds of the per-seed mean, with a 95% percentile bootstrap "
        f"interval in brackets ({BOOTSTRAP_RESAMPLES} resamples, bootstrap seed {bootstrap_seed})."
    )
    one_seed = summary[summary["seeds"] < 2]
    if len(one_seed):
        L += ["", f"**Note:** {len(one_seed)} of {len(summary)} (world, agent) groups have a single seed; their "
              "intervals resample episodes (`episodes (1 seed)`), so they show episode noise only, not the "
              "variability between independently trained models."]
    L.append("")
    L += _setup_lines(provenance)

    # The paper's two tables, ours beside the paper's number where it has one.
    for title, metric, nd, pidx in (("Table 1: average reward", "final_reward", 2, 0),
                                    ("Table 2: average episode length", "length", 1, 1)):
        L += [f"## {title}", ""]
        L.append("Mean final reward per episode (+1 success, −1 failure, 0 cut at 200 steps)." if pidx == 0
                 else "Mean steps per episode (episodes are cut at 200 steps).")
        L.append("Paper numbers (its Table 1, average reward, and Table 2, average episode length) in italics after ours; `bayes` (exact posterior over the "
                 "world's own variants) and `oracle` (told the variant) are references, not in the paper.")
        L.append("")
        rows = []
        for w in worlds:
            r = [w]
            for a in agents:
                if (w, a) not in s.index:
                    r.append("–")
                    continue
                cell = _with_ci(s.loc[(w, a)], metric, nd)
                paper = PAPER_RESULTS.get(w, {}).get(a)
                if paper is not None:
                    cell += f" · *paper {paper[pidx]:.2f}*"
                r.append(cell)
            rows.append(r)
        L += _md_table(["world"] + [AGENT_TITLES.get(a, a) for a in agents], rows)
        L.append("")

    L += ["## Per world", ""]
    for w in worlds:
        L += [f"### {w}", ""]
        rows = []
        for a in agents:
            if (w, a) not in s.index:
                continue
            r = s.loc[(w, a)]
            paper = PAPER_RESULTS.get(w, {}).get(a)
            rows.append([
                AGENT_TITLES.get(a, a), str(int(r["episodes"])), str(int(r["seeds"])),
                _with_ci(r, "success_rate", 3), _with_ci(r, "failure_rate", 3), _with_ci(r, "timeout_rate", 3),
                _with_ci(r, "final_reward", 3), f"{paper[0]:.2f}" if paper else "–",
                _with_ci(r, "length", 1), f"{paper[1]:.2f}" if paper else "–",
                _with_ci(r, "return", 3), _f(r["score_reward"], 3), _f(r["score_length"], 3),
            ])
        L += _md_table(
            ["agent", "episodes", "seeds", "success", "failure", "timeout", "reward", "paper reward",
             "length", "paper length", "return", "score (reward)", "score (length)"], rows)
        L.append("")

    L += [
        "## Normalised scores", "",
        "`score (reward)` = (R − R_random) / (R_bayes − R_random) on the mean final reward R; "
        "`score (length)` = (L_random − L) / (L_random − L_bayes) on the mean length L. Both put `random` at 0 "
        "and `bayes` at 1 in each world. The reward score is the headline number; the length score alone "
        "would reward running straight into the nearest (possibly wrong) goal, so read it only where the "
        "reward score is near 1. A score is blank where the world lacks a `random` or `bayes` run.", "",
    ]

    fig_dir = out_dir / "figures"
    figs = sorted(p for p in fig_dir.rglob("*") if p.is_file() and p.suffix.lower() in FIGURE_SUFFIXES) \
        if fig_dir.is_dir() else []
    L += ["## Figures", ""]
    if figs:
        for p in figs:
            rel = p.relative_to(out_dir).as_posix()
            L += [f"### {p.stem}", "", f"![{p.stem}]({rel})", ""]
    else:
        L += ["No figures under `figures/` beside this report (`mtrlx reproduce` draws them).", ""]

    L += ["## Provenance", ""]
    if provenance:
        sw = provenance.get("software", {}) if isinstance(provenance.get("software"), dict) else {}
        L.append(f"Made by `mtrlx reproduce` (commit `{sw.get('git_commit', 'unknown')}`, seeds "
                 f"{provenance.get('seeds', '?')}); the full config, software versions and per-step configs:")
        L += ["", "<details><summary>provenance.json</summary>", "", "```json",
              json.dumps(provenance, indent=2, sort_keys=True, default=str), "```", "", "</details>", ""]
    else:
        L += ["No `provenance.json` beside this report (it was not made by `mtrlx reproduce`); the options "
              "each agent ran with, taken from the CSVs, follow.", ""]
    L += ["Seeds and agent options per (world, agent), from the CSVs' own columns:", ""]
    opts = _options_of(df)
    rows = []
    for w in worlds:
        for a in agents:
            if (w, a) not in s.index:
                continue
            r = s.loc[(w, a)]
            o = opts.get((w, a), {})
            rows.append([w, a, str(r["seed_list"]), r["ci_method"],
                         ", ".join(f"{k}={v}" for k, v in o.items()) or "–"])
    L += _md_table(["world", "agent", "seeds", "interval over", "options"], rows, align="lllll")
    L += ["", "Episode files (SHA-256, first 12 hex digits):", ""]
    counts = df.groupby("_file").size()
    rows = [[f"`{p.name}`", str(int(counts.get(str(p), 0))), _sha256(p)[:12]] for p in files]
    L += _md_table(["file", "episodes", "sha256"], rows, align="lrl")
    L.append("")
    return "\n".join(L)


# ----------------------------------------------------------------------------- entry point


@dataclass
class ReportResult:
    summary: pd.DataFrame
    table_reward: pd.DataFrame
    table_length: pd.DataFrame
    written: list[Path]


def report(
    episodes_dir: str | Path = Path("results/episodes"), out_dir: str | Path = Path("results"), *,
    files: Sequence[str | Path] | None = None, provenance_path: str | Path | None = None,
    bootstrap_seed: int = BOOTSTRAP_SEED,
) -> ReportResult:
    """Read the episode CSVs and write the tables, ``summary.csv`` and ``REPORT.md`` into ``out_dir``.

    ``files`` restricts the input to the given CSVs (``reproduce`` passes exactly the ones its
    config made, so stale files of an older config in the same folder are not mixed in); by
    default every ``*.csv`` in ``episodes_dir``. ``provenance_path`` defaults to
    ``out_dir/provenance.json`` when that exists. Output is byte-for-byte reproducible.
    """
    out = Path(out_dir)
    paths = [Path(p) for p in files] if files is not None else episode_files(episodes_dir)
    df = read_episodes(paths)
    summary = summarize(df, bootstrap_seed=bootstrap_seed)
    t_reward, t_length = tables(summary)
    prov: dict[str, Any] | None = None
    pp = Path(provenance_path) if provenance_path is not None else out / "provenance.json"
    if pp.exists():
        try:
            prov = json.loads(pp.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as e:
            raise DataError(f"{pp}: not valid JSON ({e})") from None
    elif provenance_path is not None:
        raise DataError(f"{pp}: provenance file not found")
    written = []
    for name, text in (
        ("table_reward.csv", _csv_text(t_reward, index=True)),
        ("table_length.csv", _csv_text(t_length, index=True)),
        ("summary.csv", _csv_text(summary, index=False)),
        ("REPORT.md", render_markdown(summary, df, paths, out, prov, bootstrap_seed=bootstrap_seed)),
    ):
        atomic_write_text(out / name, text)
        written.append(out / name)
    return ReportResult(summary, t_reward, t_length, written)


__all__ = [
    "AGENT_ORDER", "BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "METRICS", "OUTCOMES", "PAPER_RESULTS",
    "REQUIRED_COLUMNS", "ReportResult", "bootstrap_ci", "episode_files", "read_episode_csv", "read_episodes",
    "report", "summarize", "tables",
]
