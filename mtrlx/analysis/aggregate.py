"""The field's aggregate over worlds (Agarwal et al. 2021, "Deep RL at the edge of the statistical
precipice", the ``rliable`` library): the interquartile mean (IQM) of normalised scores with
stratified-bootstrap intervals, the probability of improvement between agents, and performance
profiles.

A score is normalised per world so that ``random`` is 0 and ``bayes`` (the Bayes-optimal floor) is
1: for the final reward ``(r - r_random) / (r_bayes - r_random)``, for the episode length
``(L_random - L) / (L_random - L_bayes)`` (shorter is better), each computed from the per-seed
means (the seed, a trained model, is the run). A world whose random and bayes means coincide
cannot normalise and is left out of that metric.

The statistics are implemented here in numpy, following ``rliable`` exactly (IQM = 25% trimmed
mean of all runs x worlds; the bootstrap resamples runs with replacement *within each world*;
P(X > Y) averages over worlds the Mann-Whitney probability with ties counted one half; percentile
intervals). ``rliable`` 1.2 pins ``arch < 8``, which does not import beside pandas 3, so it is not
a dependency; ``tests/test_aggregate.py`` checks these functions against ``rliable`` wherever it
imports.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

#: score -> (column of the per-seed frame, higher is better)
SCORES = {"score_reward": ("final_reward", True), "score_length": ("length", False)}
REPS = 2000
LEVEL = 0.95

Scores = Mapping[str, Sequence[np.ndarray]]  # agent -> one array of run scores per world


def normalised_scores(seed_means: pd.DataFrame, score: str = "score_length", key: str = "spec",
                      random: str = "random", floor: str = "bayes") -> dict[str, list[np.ndarray]]:
    """``{agent: [scores of its seeds in world 1, world 2, ...]}`` over the worlds where ``random``
    and ``floor`` both ran (the reference agents themselves are included: 0 and 1 on average)."""
    col, higher = SCORES[score]
    out: dict[str, list[np.ndarray]] = {}
    for _, g in seed_means.groupby("world", sort=True):
        ref = g.groupby(key)[col].mean()
        if random not in ref.index or floor not in ref.index:
            continue
        lo, hi = float(ref[random]), float(ref[floor])
        if abs(hi - lo) < 1e-12:
            continue
        for agent, a in g.groupby(key, sort=True):
            x = a[col].to_numpy(np.float64)
            out.setdefault(str(agent), []).append((x - lo) / (hi - lo) if higher else (lo - x) / (lo - hi))
    n_worlds = max((len(v) for v in out.values()), default=0)
    return {a: v for a, v in out.items() if len(v) == n_worlds}  # an agent missing a world is not comparable


def iqm(per_world: Sequence[np.ndarray]) -> float:
    """Interquartile mean of all runs x worlds (``rliable.metrics.aggregate_iqm``: scipy's
    ``trim_mean(..., 0.25)`` over the flattened scores)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.concatenate([np.ravel(x) for x in per_world]), proportiontocut=0.25))


def _resample(per_world: Sequence[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
    return [x[rng.integers(0, len(x), len(x))] for x in per_world]  # runs, stratified by world


def iqm_interval(per_world: Sequence[np.ndarray], *, reps: int = REPS, seed: int = 0,
                 level: float = LEVEL) -> tuple[float, float, float]:
    """``(IQM, low, high)``: percentile interval of the stratified bootstrap."""
    from scipy.stats import trim_mean

    rng = np.random.default_rng(seed)
    # The resamples drawn one by one (the stream rliable's loop draws), their IQMs in one call:
    # trim_mean row by row is the same arithmetic as on each row alone, without 2000 calls' overhead.
    draws = np.stack([np.concatenate([np.ravel(x) for x in _resample(per_world, rng)]) for _ in range(reps)])
    boots = np.asarray(trim_mean(draws, proportiontocut=0.25, axis=1), dtype=np.float64)
    a = (1 - level) / 2
    return iqm(per_world), float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a))


def probability_of_improvement(x: Sequence[np.ndarray], y: Sequence[np.ndarray]) -> float:
    """P(X > Y): per world the probability that a run of X scores above a run of Y (ties count
    one half), averaged over worlds (``rliable.metrics.probability_of_improvement``)."""
    per = []
    for a, b in zip(x, y, strict=True):
        d = np.asarray(a)[:, None] - np.asarray(b)[None, :]
        per.append(float((d > 0).mean() + 0.5 * (d == 0).mean()))
    return float(np.mean(per))


def improvement_interval(x: Sequence[np.ndarray], y: Sequence[np.ndarray], *, reps: int = REPS, seed: int = 0,
                         level: float = LEVEL) -> tuple[float, float, float]:
    rng = np.random.default_rng(seed)
    boots = np.array([probability_of_improvement(_resample(x, rng), _resample(y, rng)) for _ in range(reps)])
    a = (1 - level) / 2
    return probability_of_improvement(x, y), float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a))


def aggregate_table(scores: Mapping[str, Scores], *, reps: int = REPS, seed: int = 0) -> pd.DataFrame:
    """One row per (score, agent): worlds, runs, IQM with its 95% stratified-bootstrap interval."""
    rows = []
    for score, per_agent in scores.items():
        for agent, per_world in per_agent.items():
            m, lo, hi = iqm_interval(per_world, reps=reps, seed=seed)
            rows.append({"score": score, "agent": agent, "worlds": len(per_world),
                         "runs": int(sum(len(x) for x in per_world)), "iqm": m, "iqm_lo": lo, "iqm_hi": hi})
    return pd.DataFrame(rows, columns=["score", "agent", "worlds", "runs", "iqm", "iqm_lo", "iqm_hi"])


def improvement_table(scores: Mapping[str, Scores], pairs: Sequence[tuple[str, str]], *, reps: int = REPS,
                      seed: int = 0) -> pd.DataFrame:
    """P(X > Y) with its interval for each ``(X, Y)`` pair both of which have scores."""
    rows = []
    for score, per_agent in scores.items():
        for x, y in pairs:
            if x in per_agent and y in per_agent:
                p, lo, hi = improvement_interval(per_agent[x], per_agent[y], reps=reps, seed=seed)
                rows.append({"score": score, "x": x, "y": y, "p_improvement": p, "lo": lo, "hi": hi})
    return pd.DataFrame(rows, columns=["score", "x", "y", "p_improvement", "lo", "hi"])


def performance_profile(per_world: Sequence[np.ndarray], taus: np.ndarray) -> np.ndarray:
    """Fraction of runs (each world weighted equally) whose score exceeds each tau."""
    return np.mean([(np.asarray(x)[:, None] > taus[None, :]).mean(0) for x in per_world], axis=0)


def profile_figure(per_agent: Scores, path: Path, *, title: str, reps: int = 500, seed: int = 0) -> None:
    """Performance profiles with 95% stratified-bootstrap bands, one line per agent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mtrlx.io_utils import atomic_path

    taus = np.linspace(-0.25, 1.25, 121)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    rng = np.random.default_rng(seed)
    for agent, per_world in per_agent.items():
        boots = np.array([performance_profile(_resample(per_world, rng), taus) for _ in range(reps)])
        line = ax.plot(taus, performance_profile(per_world, taus), lw=1.5, label=agent)[0]
        ax.fill_between(taus, np.quantile(boots, 0.025, axis=0), np.quantile(boots, 0.975, axis=0),
                        color=line.get_color(), alpha=0.15, lw=0)
    ax.set_xlabel("normalised score τ (random = 0, bayes = 1)")
    ax.set_ylabel("fraction of runs with score > τ")
    ax.set_ylim(0, 1.02)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, metadata={"Software": None})
    plt.close(fig)


def markdown(agg: pd.DataFrame, imp: pd.DataFrame) -> list[str]:
    """The aggregate and improvement tables as Markdown lines."""
    L = ["| score | agent | worlds | runs | IQM [95% stratified bootstrap] |", "| :--- | :--- | ---: | ---: | :--- |"]
    for r in agg.itertuples():
        # a bootstrap of runs that all scored alike has no spread: that is not certainty, say so
        ci = "(no spread over runs)" if r.iqm_hi - r.iqm_lo < 5e-4 else f"[{r.iqm_lo:.3f}, {r.iqm_hi:.3f}]"
        L.append(f"| {r.score} | {r.agent} | {r.worlds} | {r.runs} | {r.iqm:.3f} {ci} |")
    if len(imp):
        L += ["", "| score | P(X > Y) | X | Y | [95%] |", "| :--- | ---: | :--- | :--- | :--- |"]
        for r in imp.itertuples():
            ci = "(no spread)" if r.hi - r.lo < 5e-3 else f"[{r.lo:.2f}, {r.hi:.2f}]"
            L.append(f"| {r.score} | {r.p_improvement:.2f} | {r.x} | {r.y} | {ci} |")
    return L


__all__ = [
    "SCORES", "aggregate_table", "improvement_interval", "improvement_table", "iqm", "iqm_interval", "markdown",
    "normalised_scores", "performance_profile", "probability_of_improvement", "profile_figure",
]
