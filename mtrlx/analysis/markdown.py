"""``REPORT.md``: the paper's two tables beside ours, the claims, the per-world detail, provenance.

Rows are agent specs (``mtrl0``, ``mtrl0 [posterior=likelihood]``: ``episodes.agent_specs``),
columns are worlds; the paper's numbers (its Tables 1 and 2) stand beside the paper's agents run as
written (their default specs) only. Cells come from ``evaluate.format_cell`` and its legend, the
same as ``mtrlx evaluate`` prints.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from mtrlx.analysis.claims import PAPER, Claim, claims_markdown
from mtrlx.evaluate.episodes import option_columns, sha256_file
from mtrlx.evaluate.runner import CELL_LEGEND, format_cell

FIGURE_SUFFIXES = (".png", ".gif", ".svg", ".jpg", ".jpeg")
PAPER_AGENTS = ("strl", "mtrl0", "mtrl-alpha")


def plural(n: int, word: str) -> str:
    """``1 world``, ``2 worlds``."""
    return f"{n} {word}" + ("" if n == 1 else "s")


def _f(x: float, nd: int) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{round(float(x), nd) + 0.0:.{nd}f}"


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str | None = None) -> list[str]:
    al = align or ("l" + "r" * (len(header) - 1))
    sep = ["---:" if a == "r" else ":---" for a in al]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _paper(world: str, spec: str, idx: int) -> str:
    """The paper's number for a paper agent run as written (its spec is its bare name), else "–"."""
    p = PAPER.get(world, {}).get(spec) if spec in PAPER_AGENTS else None
    return "–" if p is None else (f"{p[idx]:.2f}")


def _options_of(df: pd.DataFrame) -> dict[tuple[str, str], str]:
    """Per (world, spec): every option column with its values (all of them, defaults included)."""
    cols = option_columns(df)
    out: dict[tuple[str, str], str] = {}
    for (w, a), g in df.groupby(["world", "spec"], sort=True):
        parts = []
        for c in cols:
            vals = sorted(set(g[c].dropna().astype(str)) - {""})
            if vals:
                parts.append(f"{c}={' | '.join(vals)}")
        out[(str(w), str(a))] = ", ".join(parts)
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
                 "learn which goal goes with which marker (see `mtrlx.data.collect.CollectConfig` and "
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
    provenance: dict[str, Any] | None, claims: Sequence[Claim], warnings: Sequence[str] = (),
    stamps: dict[Path, str | None] | None = None,
) -> str:
    worlds = list(dict.fromkeys(summary["world"]))
    specs = list(dict.fromkeys(summary["agent"]))  # summarize's order: AGENT_ORDER, defaults first
    s = summary.set_index(["world", "agent"])
    L: list[str] = ["# mtrlx results", ""]
    L += [f"**{w}**" for w in warnings] + ([""] if warnings else [])
    n_seeds = sorted(set(summary["seeds"]))
    L.append(
        f"{plural(len(df), 'episode')} from {plural(len(files), 'CSV file')}; {plural(len(worlds), 'world')}, "
        f"{plural(len(specs), 'agent spec')}, {'/'.join(map(str, n_seeds))} seed{'' if n_seeds == [1] else 's'} per "
        "cell. Every number is the mean over seeds of the per-seed mean "
        "(a seed is one independent collect + train + evaluate run)."
    )
    L += ["", CELL_LEGEND]
    one_seed = summary[summary["seeds"] < 2]
    if len(one_seed):
        L += ["", f"**Note:** {len(one_seed)} of {len(summary)} (world, agent) rows have a single seed: there is no "
              "interval over seeds for them; their brackets are over that seed's episodes (Clopper-Pearson for the "
              "rates) and show episode noise only, not the variability between independently trained models."]
    L += ["", "An agent run with its registered defaults is named alone (`mtrl0`); a run with other options is "
          "named with the options that differ (`mtrl0 [posterior=likelihood]`), read from the CSVs' option "
          "columns. The paper's numbers (its Tables 1 and 2) stand beside the paper's agents run as written.", ""]
    L += _setup_lines(provenance)

    for title, metric, nd, pidx, what in (
        ("Table 1: average reward", "final_reward", 2, 0,
         "Mean final reward per episode (+1 success, −1 failure, 0 cut at 200 steps)."),
        ("Table 2: average episode length", "length", 1, 1, "Mean steps per episode (episodes are cut at 200 steps)."),
    ):
        L += [f"## {title}", "", what + " `bayes` (exact posterior over the world's own variants) and `oracle` "
              "(told the variant) are references, not in the paper.", ""]
        header = ["agent"]
        for w in worlds:
            header += [w, "paper"] if w in PAPER else [w]
        rows = []
        for a in specs:
            r = [f"`{a}`"]
            for w in worlds:
                r.append(format_cell(s.loc[(w, a)].to_dict(), metric, nd) if (w, a) in s.index else "–")
                if w in PAPER:
                    r.append(_paper(w, a, pidx))
            rows.append(r)
        L += md_table(header, rows)
        L.append("")

    L += ["## Claims", "", "Also in `claims.csv` and `claims.md` beside this report.", ""]
    L += claims_markdown(claims)

    L += ["## Per world", ""]
    for w in worlds:
        L += [f"### {w}", ""]
        rows = []
        for a in specs:
            if (w, a) not in s.index:
                continue
            d = s.loc[(w, a)].to_dict()
            rows.append([
                f"`{a}`", str(int(d["episodes"])), str(int(d["seeds"])),
                format_cell(d, "success_rate", 3), format_cell(d, "failure_rate", 3), format_cell(d, "timeout_rate", 3),
                format_cell(d, "final_reward", 3), _paper(w, a, 0), format_cell(d, "length", 1), _paper(w, a, 1),
                format_cell(d, "return", 3), _f(d["score_reward"], 3), _f(d["score_length"], 3),
            ])
        L += md_table(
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
    L += ["Seeds and every agent option per (world, agent spec), from the CSVs' own columns:", ""]
    opts = _options_of(df)
    rows = []
    for w in worlds:
        for a in specs:
            if (w, a) in s.index:
                r = s.loc[(w, a)]
                rows.append([w, f"`{a}`", str(r["seed_list"]), str(r["interval"]), opts.get((w, a), "") or "–"])
    L += md_table(["world", "agent", "seeds", "interval over", "options"], rows, align="lllll")
    stamps = stamps or {}
    L += ["", "Episode files (SHA-256, first 12 hex digits; `code`: the fingerprint in the file's stamp, if any):", ""]
    counts = df.groupby("_file").size()
    rows = [[f"`{p.name}`", str(int(counts.get(str(p), 0))), sha256_file(p)[:12], (stamps.get(p) or "–")[:12]]
            for p in files]
    L += md_table(["file", "episodes", "sha256", "code"], rows, align="lrll")
    L.append("")
    return "\n".join(L)
