"""Tables, summary, claims and ``REPORT.md`` from the per-episode CSVs.

``report(episodes_dir, out_dir)`` reads every ``*.csv`` under ``episodes_dir`` (what ``mtrlx
evaluate`` / ``mtrlx reproduce`` write), checked by ``episodes.read_episode_csv``, and writes into
``out_dir``:

- ``table_reward.csv`` / ``table_length.csv``: the paper's two tables (its Tables 1 and 2) with
  rows = agent specs and columns = worlds: mean final reward per episode (+1 success, -1 failure,
  0 timeout) and mean episode length in steps;
- ``summary.csv``: ``evaluate.summarize`` (the same summary ``mtrlx evaluate`` prints): per world
  and agent spec the episodes and seeds, success / failure / timeout rates, mean final reward,
  return and length, each with its 95% interval over seeds, the rates' Clopper-Pearson interval
  over the pooled episodes, and the scores normalised from ``random`` (0) to ``bayes`` (1);
- ``claims.csv`` / ``claims.md``: the paper's and the project's claims decided by paired tests over
  seeds (``claims.decide``);
- ``REPORT.md`` (``report_md.render_markdown``).

Row keys come from the CSVs' option columns (``episodes.agent_specs``), never from file names.
When the CSVs' stamps (``<csv>.stamp.json``, key ``"code"``) name more than one version of the
code, one warning line is printed to stderr and written at the top of ``REPORT.md``. The output
has no randomness and is byte-for-byte reproducible.
"""

from __future__ import annotations

import io
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from mtrlx.analysis.claims import claims_frame, claims_markdown, decide
from mtrlx.analysis.markdown import render_markdown
from mtrlx.errors import DataError
from mtrlx.evaluate.episodes import (
    by_split,
    code_stamps,
    code_warning,
    episode_files,
    read_episode_csv,
    read_episodes,
)
from mtrlx.evaluate.runner import METRICS, seed_means, summarize
from mtrlx.io_utils import atomic_write_text


def tables(summary: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The paper's two tables: rows are agent specs (summary order), columns are worlds."""
    worlds = list(dict.fromkeys(summary["world"]))
    specs = list(dict.fromkeys(summary["agent"]))
    out = []
    for metric in ("final_reward", "length"):
        t = summary.pivot(index="agent", columns="world", values=metric).reindex(index=specs, columns=worlds)
        t.index.name = "agent"
        t.columns.name = None
        out.append(t)
    return out[0], out[1]


def _csv_text(df: pd.DataFrame, *, index: bool) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=index, float_format="%.6f", lineterminator="\n")
    return buf.getvalue()


@dataclass
class ReportResult:
    summary: pd.DataFrame
    table_reward: pd.DataFrame
    table_length: pd.DataFrame
    written: list[Path]
    claims: pd.DataFrame = field(default_factory=pd.DataFrame)
    warnings: list[str] = field(default_factory=list)


def report(
    episodes_dir: str | Path = Path("results/episodes"), out_dir: str | Path = Path("results"), *,
    files: Sequence[str | Path] | None = None, provenance_path: str | Path | None = None,
    bootstrap_seed: int | None = None, quiet: bool = False,
) -> ReportResult:
    """Read the episode CSVs and write the tables, summary, claims and ``REPORT.md`` into ``out_dir``.

    ``files`` restricts the input to the given CSVs (``reproduce`` passes exactly the ones its
    config made, so stale files of an older config in the same folder are not mixed in); by
    default every ``*.csv`` in ``episodes_dir``. ``provenance_path`` defaults to
    ``out_dir/provenance.json`` when that exists. ``bootstrap_seed`` seeds the one random statistic,
    the aggregate's stratified bootstrap (default 0; fixed, so the output is byte-reproducible). ``quiet`` keeps the code-version warning off stderr
    (it is still in ``REPORT.md`` and the result).
    """
    out = Path(out_dir)
    paths = [Path(p) for p in files] if files is not None else episode_files(episodes_dir)
    df = by_split(read_episodes(paths))  # with the spec columns; a held-out split as a world of its own
    summary = summarize(df)
    t_reward, t_length = tables(summary)
    claims = decide(seed_means(df), summary)
    stamps = code_stamps(paths)
    warnings = [w for w in (code_warning(stamps),) if w]
    if not quiet:
        for w in warnings:
            print(w, file=sys.stderr)
    prov: dict[str, Any] | None = None
    pp = Path(provenance_path) if provenance_path is not None else out / "provenance.json"
    if pp.exists():
        try:
            prov = json.loads(pp.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as e:
            raise DataError(f"{pp}: not valid JSON ({e})") from None
    elif provenance_path is not None:
        raise DataError(f"{pp}: provenance file not found")
    cf = claims_frame(claims)
    agg_csv, agg_md = _aggregate(seed_means(df), out, seed=bootstrap_seed or 0)
    written = []
    for name, text in (
        ("table_reward.csv", _csv_text(t_reward, index=True)),
        ("table_length.csv", _csv_text(t_length, index=True)),
        ("summary.csv", _csv_text(summary, index=False)),
        ("claims.csv", _csv_text(cf, index=False)),
        ("claims.md", "\n".join(["# Claims, decided over seeds", "", *warnings, *([""] if warnings else []),
                                 *claims_markdown(claims)])),
        ("aggregate.csv", agg_csv),
        ("REPORT.md", render_markdown(summary, df, paths, out, prov, claims, warnings, stamps) + agg_md),
    ):
        atomic_write_text(out / name, text)
        written.append(out / name)
    return ReportResult(summary, t_reward, t_length, written, cf, warnings)


#: Pairs whose probability of improvement the report gives: each of the project's agents against
#: the paper's MTRL-0, and the paper's MTRL-alpha against MTRL-0 (the paper's own comparison).
IMPROVEMENT_PAIRS = (("mtrl-alpha", "mtrl0"), ("mtrl-info", "mtrl0"), ("mtrl-bayes", "mtrl0"),
                     ("mtrl-bayes", "mtrl-info"), ("mtrl0", "strl"))


def _aggregate(sm: pd.DataFrame, out: Path, seed: int = 0) -> tuple[str, str]:
    """The IQM of normalised scores over worlds and seeds (``aggregate``), its CSV text, the
    REPORT.md section, and the performance-profile figure (``figures/performance_profile.png``)."""
    from mtrlx.analysis import aggregate as ag

    scores = {s: ag.normalised_scores(sm, s) for s in ag.SCORES}
    scores = {s: v for s, v in scores.items() if v}
    if not scores:
        return "score,agent,worlds,runs,iqm,iqm_lo,iqm_hi\n", ""
    agg = ag.aggregate_table(scores, seed=seed)
    imp = ag.improvement_table(scores, IMPROVEMENT_PAIRS, seed=seed)
    text = _csv_text(pd.concat([agg, imp.rename(columns={"x": "agent", "p_improvement": "iqm", "lo": "iqm_lo",
                                                         "hi": "iqm_hi"}).assign(score=lambda d: "P(>" + d["y"] + ") " + d["score"])
                                ], ignore_index=True).drop(columns=["y"]), index=False)
    fig = out / "figures" / "performance_profile.png"
    main = "score_length" if "score_length" in scores else next(iter(scores))
    n_worlds = max(len(v) for v in scores[main].values())
    ag.profile_figure(scores[main], fig, title=f"Performance profile ({main}, {n_worlds} world{'' if n_worlds == 1 else 's'}, runs = seeds)", seed=seed)
    md = ["", "## Aggregate over worlds", "",
          "The field's aggregate (Agarwal et al. 2021, as in `rliable`): each seed's mean normalised per world "
          "(random = 0, bayes = 1; `score_length` from the episode length, shorter better; `score_reward` from the "
          "final reward), the interquartile mean over all seeds x worlds with its 95% stratified-bootstrap "
          "interval (seeds resampled within each world), and the probability that a seed of X scores above a seed "
          f"of Y. Profile: `figures/{fig.name}`.", "", *ag.markdown(agg, imp), ""]
    return text, "\n".join(md)


__all__ = [
    "METRICS", "ReportResult", "episode_files", "read_episode_csv", "read_episodes", "report", "summarize", "tables",
]
