"""Run an agent for many episodes, write the per-episode CSV and summarise it (the one summary).

Reproducibility: episode ``i`` of a run with seed ``s`` uses the env seed ``episode_seed(s, i)``
(so its variant is fixed by ``(s, i)`` alone), and the agent's randomness for the batch starting at
episode ``j`` comes from ``agent_rng(s, j)``. The same (seed, episodes, batch size, options) therefore
give a byte-identical CSV; a different batch size regroups the agent's random draws (variants stay).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mtrlx.agents.base import batch_records
from mtrlx.env import BatchedGridEnv, resolve_world
from mtrlx.errors import MtrlxError
from mtrlx.io_utils import atomic_path
from mtrlx.worlds.world import World

DEFAULT_EPISODES = 500
DEFAULT_BATCH_SIZE = 100
BASE_COLUMNS = (
    "world", "agent", "seed", "episode", "variant", "variant_name", "steps", "outcome", "final_reward", "return",
)
#: Fixed float formatting of the CSV (values here are short decimals; 6 significant digits is exact).
FLOAT_FORMAT = "%.6g"
_AGENT_STREAM = 0x5EED_A6E7  # separates the agent's random stream from the env's


def episode_seed(seed: int, episode: int) -> int:
    """The env seed of episode ``episode`` of a run with ``seed`` (a 32-bit hash of both)."""
    return int(np.random.SeedSequence([int(seed), int(episode)]).generate_state(1)[0])


def agent_rng(seed: int, first_episode: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([_AGENT_STREAM, int(seed), int(first_episode)]))


def parse_options(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """``["alpha=0.3", "settled_replan=false"]`` -> ``{"alpha": 0.3, "settled_replan": False}``.

    Values become bool, int or float where they read as one, else stay strings; the agent's own
    option checks then say whether a value is acceptable.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise MtrlxError(f"--option expects KEY=VALUE, got {item!r}")
        out[key.strip()] = _parse_value(value.strip())
    return out


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def make_agent(world: World, agent_name: str, *, runs: Path, seed: int, options: Mapping[str, Any] | None) -> Any:
    """Look the agent up in the registry and construct it (its own option checks apply)."""
    from mtrlx.registry import agents

    factory = agents.get(agent_name)
    return factory(world, runs=Path(runs), seed=seed, **dict(options or {}))


def evaluate(
    world: World | str,
    agent_name: str,
    *,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    runs: Path = Path("runs"),
    batch_size: int = DEFAULT_BATCH_SIZE,
    options: Mapping[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
    agent: Any = None,
    split: str = "all",
) -> pd.DataFrame:
    """Run ``episodes`` episodes of ``agent_name`` on ``world``; one row per episode.

    Columns: ``BASE_COLUMNS``, one per agent option (``agent.options()``), then the agent's record
    columns (``agent.records()`` after each batch: what each episode ran with, e.g. ``planner_used``;
    ``mtrlx.agents.base.RECORDS``; the reader keeps them out of the agent's spec). ``progress`` is called
    with the number of episodes that have just finished. ``agent``: one already built by
    ``make_agent`` with the same name, runs, seed and options (the CLI builds it first, so that its
    faults come before any progress bar); ``options`` are then not used again. ``split`` (``all``,
    ``train``, ``test``): the variants the episodes draw from (``World.split_weights``); on a world
    with a split a column ``split`` after ``variant_name`` says which each episode's variant is in
    (absent without a split, so those CSVs are what they were).
    """
    w = resolve_world(world)
    w.split_weights(split)  # an unknown split, or test on a world without one: refused before any work
    if episodes < 1:
        raise MtrlxError(f"episodes must be >= 1, got {episodes}")
    if batch_size < 1:
        raise MtrlxError(f"batch size must be >= 1, got {batch_size}")
    if agent is None:
        agent = make_agent(w, agent_name, runs=runs, seed=seed, options=options)
    note = getattr(agent, "horizon_warning", None)
    if callable(note) and (line := note()):
        print(line, file=sys.stderr)  # one line: the goals lie beyond the agent's sweeps (option iters)
    parts: list[dict[str, np.ndarray]] = []
    records: list[dict[str, np.ndarray]] = []  # per batch: the agent's record columns
    for first in range(0, episodes, batch_size):
        n = min(batch_size, episodes - first)
        env = BatchedGridEnv(w, n, copy_obs=False, split=split)  # agents only read obs during act()
        obs, info = env.reset(seed=[episode_seed(seed, first + i) for i in range(n)])
        agent.reset(n, agent_rng(seed, first))
        while not env.done.all():
            active = ~env.done
            actions = np.asarray(agent.act(obs, info, active), dtype=np.int64)
            obs, _, term, trunc, info = env.step(actions)
            if progress is not None and (finished := int((term | trunc).sum())):
                progress(finished)
        outcome = np.where(env.final_reward > 0, "success", np.where(env.final_reward < 0, "failure", "timeout"))
        parts.append(
            {
                "episode": np.arange(first, first + n),
                "variant": env.variant.copy(),
                "variant_name": np.array([w.variant_names[v] for v in env.variant]),
                **({"split": w.split_of(env.variant)} if w.has_split else {}),
                "steps": env.t.copy(),
                "outcome": outcome,
                "final_reward": env.final_reward.copy(),
                "return": np.round(env.episode_return, 9),  # float sums of -0.2: round off the noise
            }
        )
        records.append(batch_records(agent, agent_name, n))  # before the next reset reuses its arrays
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    df = pd.DataFrame({"world": w.name, "agent": agent_name, "seed": int(seed), **cols})
    for k, v in agent.options().items():
        if k in df.columns:
            raise MtrlxError(f"agent {agent_name}: option name {k!r} clashes with a CSV column")
        df[k] = v
    # Records last: the columns before them are exactly what they were before records existed.
    if any(set(r) != set(records[0]) for r in records):
        raise MtrlxError(f"agent {agent_name}: its record columns differ between batches")
    for k in records[0]:
        if k in df.columns:
            raise MtrlxError(f"agent {agent_name}: record name {k!r} clashes with a CSV column")
        df[k] = np.concatenate([r[k] for r in records])
    return df


def episodes_path(results_dir: Path, world: str, agent: str, seed: int, split: str = "all") -> Path:
    """``<results_dir>/episodes/<world>__<agent>__seed<k>.csv`` (``..._<split>.csv`` for ``--split
    train|test``)."""
    tail = "" if split == "all" else f"_{split}"
    return Path(results_dir) / "episodes" / f"{world}__{agent}__seed{seed}{tail}.csv"


def write_csv(df: pd.DataFrame, path: Path) -> None:
    """Write atomically with fixed formatting, so the same run gives the same bytes."""
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")


def read_csv(path: Path) -> pd.DataFrame:
    import io

    from mtrlx.errors import DataError
    from mtrlx.io_utils import csv_columns, read_bounded
    from mtrlx.limits import ENV_CSV_BYTES, max_csv_bytes

    # Bounded: refused by its size alone over the cap, and a foreign file by its header alone.
    raw = read_bounded(path, max_csv_bytes(), ENV_CSV_BYTES, what="episode CSV", error=DataError)
    head = csv_columns(raw)
    if head and not any(c in head for c in BASE_COLUMNS):
        raise DataError(f"{path}: not an episode CSV (missing column {BASE_COLUMNS[0]!r})")
    try:
        df = pd.read_csv(io.BytesIO(raw))
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise DataError(f"{path}: unreadable episode CSV ({e})") from None
    missing = [c for c in BASE_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"{path}: not an episode CSV (missing column {missing[0]!r})")
    return df


#: Per-episode quantities summarised, in report order.
METRICS = ("success_rate", "failure_rate", "timeout_rate", "final_reward", "return", "length")
RATES = ("success_rate", "failure_rate", "timeout_rate")
#: Row order of every table (agents not listed follow, sorted).
AGENT_ORDER = ("random", "strl", "mtrl0", "mtrl-alpha", "mtrl-info", "mtrl-bayes", "bayes", "oracle")
WORLD_ORDER = ("bw-e", "bw-h")
_BOUNDS = {"success_rate": (0.0, 1.0), "failure_rate": (0.0, 1.0), "timeout_rate": (0.0, 1.0),
           "final_reward": (-1.0, 1.0)}


def world_max_steps(world: str) -> float:
    """The step limit of a world by name (an episode's length lies in [0, max_steps]); infinity
    when the name no longer finds a world (a CSV of a world since removed)."""
    from mtrlx.registry import get_world

    world = world.split(" [", 1)[0]  # "<world> [test]" (by_split) is that world's episodes
    try:
        return float(get_world(world).max_steps)
    except Exception:  # any fault of the lookup leaves the upper bound open, never a wrong one
        return float("inf")


def _order(values: Any, preferred: tuple[str, ...]) -> list[str]:
    vals = set(values)
    return [v for v in preferred if v in vals] + sorted(vals - set(preferred))


def _metric_frame(df: pd.DataFrame) -> pd.DataFrame:
    o = df["outcome"].astype(str)
    return pd.DataFrame({
        "success_rate": (o == "success").astype(float), "failure_rate": (o == "failure").astype(float),
        "timeout_rate": (o == "timeout").astype(float), "final_reward": df["final_reward"].astype(float),
        "return": df["return"].astype(float), "length": df["steps"].astype(float),
    }, index=df.index)


def _specs(df: pd.DataFrame) -> pd.DataFrame:
    from mtrlx.evaluate.episodes import by_split, with_specs

    return by_split(df if "spec" in df.columns else with_specs(df))


def seed_means(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (world, agent spec, seed): episodes and the per-seed mean of every metric.

    ``spec`` is the row key (``episodes.agent_specs``); ``agent`` stays the registered name.
    """
    d = _specs(df)  # a frame with "spec" already is used as it is
    m = _metric_frame(d)
    m[["world", "spec", "agent", "spec_options", "seed"]] = d[["world", "spec", "agent", "spec_options", "seed"]]
    g = m.groupby(["world", "spec", "agent", "spec_options", "seed"], sort=True)
    out = g[list(METRICS)].mean()
    out.insert(0, "episodes", g.size())
    return out.reset_index()


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    """The one summary of episode data (``mtrlx evaluate`` prints it, ``mtrlx report`` writes it).

    One row per (world, agent spec); ``agent`` is the spec label (``mtrl0 [posterior=likelihood]``),
    ``agent_name`` the registered agent. The unit of replication is the seed (the trained model):
    each metric is the mean over seeds of the per-seed means, and ``<metric>_lo`` / ``_hi`` is the
    95% skewness-corrected t interval over those seed means (``stats.mean_interval``). With one seed
    there is no interval over seeds: the columns then hold the episode-level interval (Clopper-Pearson
    for the rates, the same t interval over episodes otherwise) and ``interval`` says so. For the three
    rates ``<rate>_cp_lo`` / ``_cp_hi`` is the Clopper-Pearson interval over the pooled episodes
    (within-model uncertainty only), the honest interval when every seed gave the same rate. Scores
    put ``random`` at 0 and ``bayes`` (their default specs) at 1 in each world.
    """
    from mtrlx.evaluate.stats import clip_interval, clopper_pearson, mean_interval, t_interval

    d = _specs(df)
    sm = seed_means(d)
    counts = _metric_frame(d)[list(RATES)].groupby([d["world"], d["spec"]]).sum()
    rows: list[dict[str, Any]] = []
    for world in _order(sm["world"].unique(), WORLD_ORDER):
        w = sm[sm["world"] == world]
        names = _order(w["agent"].unique(), AGENT_ORDER)
        specs = sorted(w["spec"].unique(), key=lambda s: (names.index(w.loc[w["spec"] == s, "agent"].iloc[0]),
                                                          s != w.loc[w["spec"] == s, "agent"].iloc[0], s))
        for spec in specs:
            g = w[w["spec"] == spec]
            n_ep = int(g["episodes"].sum())
            x = g[list(METRICS)].to_numpy(float)
            point = x.mean(0)
            k = counts.loc[(world, spec)].to_numpy(float)
            cp_lo, cp_hi = clopper_pearson(k, n_ep)
            if len(g) >= 2:
                _, lo, hi = mean_interval(x, axis=0)
                how = f"t over {len(g)} seed means (skew-corrected)"
            else:
                ep = _metric_frame(d[(d["world"] == world) & (d["spec"] == spec)]).to_numpy(float)
                if len(ep) >= 2:
                    # Episodes of one model are {-1, 0, 1} rewards and the like: the skewness
                    # correction, made for seed means, overshoots there (3 failures in 50 gave
                    # reward [0.31, 0.98] beside success [0.84, 0.99]); the plain t is used.
                    _, lo, hi = t_interval(ep, axis=0)
                    lo[:3], hi[:3] = cp_lo, cp_hi
                    how = "episodes (1 seed): within-model only"
                else:
                    lo = hi = np.full(len(METRICS), np.nan)
                    how = "none (1 episode)"
            row: dict[str, Any] = {
                "world": world, "agent": spec, "agent_name": g["agent"].iloc[0], "options": g["spec_options"].iloc[0],
                "episodes": n_ep, "seeds": len(g), "seed_list": " ".join(str(int(s)) for s in g["seed"]),
                "interval": how,
            }
            for j, m in enumerate(METRICS):
                b = _BOUNDS.get(m, (0.0, world_max_steps(world)) if m == "length" else None)
                c_lo, c_hi = clip_interval(lo[j], hi[j], b)
                row[m], row[f"{m}_lo"], row[f"{m}_hi"] = point[j], float(c_lo), float(c_hi)
            for j, m in enumerate(RATES):
                row[f"{m}_cp_lo"], row[f"{m}_cp_hi"] = float(cp_lo[j]), float(cp_hi[j])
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


def _num(x: float, nd: int, how: str = "round") -> str:
    if x is None or not np.isfinite(x):
        return "–"
    f = {"round": round, "floor": lambda v, k: math.floor(v * 10**k) / 10**k,
         "ceil": lambda v, k: math.ceil(v * 10**k) / 10**k}[how]
    return f"{f(float(x), nd) + 0.0:.{nd}f}"


def format_cell(row: Mapping[str, Any], metric: str, nd: int) -> str:
    """A summary value with its interval, as both tables print it.

    ``0.97 [0.95, 0.99]`` normally. Where the interval is a single point (every seed, or every
    episode, gave the same value) there is no spread to build it from: rates and reward then show
    the Clopper-Pearson bound over the pooled episodes, marked with a dagger, e.g.
    ``1.00 (≥0.998†)`` (for reward at +1, 2 x the success bound - 1: as if every unseen
    non-success were a failure); other metrics show ``(all equal†)``.
    """
    v, lo, hi = row[metric], row[f"{metric}_lo"], row[f"{metric}_hi"]
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{_num(v, nd)} (n=1)"
    if hi - lo > 1e-9:
        return f"{_num(v, nd)} [{_num(lo, nd)}, {_num(hi, nd)}]"
    rate = metric if metric in RATES else None
    nd3 = max(nd, 3)
    if metric == "final_reward":
        if row["success_rate"] >= 1.0:
            return f"{_num(v, nd)} (≥{_num(2 * row['success_rate_cp_lo'] - 1, nd3, 'floor')}†)"
        if row["failure_rate"] >= 1.0:
            return f"{_num(v, nd)} (≤{_num(1 - 2 * row['failure_rate_cp_lo'], nd3, 'ceil')}†)"
    if rate is not None and v >= 1.0:
        return f"{_num(v, nd)} (≥{_num(row[f'{rate}_cp_lo'], nd3, 'floor')}†)"
    if rate is not None and v <= 0.0:
        return f"{_num(v, nd)} (≤{_num(row[f'{rate}_cp_hi'], nd3, 'ceil')}†)"
    return f"{_num(v, nd)} (all equal†)"


CELL_LEGEND = (
    "[lo, hi]: 95% interval of the mean over seeds (Student t with n-1 df, skewness-corrected; "
    "the seed is the trained model); with one seed, over that seed's episodes (within-model only). "
    "†: every seed (with one seed: every episode) gave the same value, so there is no spread to build an "
    "interval from; shown instead is the 95% "
    "Clopper-Pearson bound over all pooled episodes (for reward: 2 x the success bound - 1), which "
    "covers only the uncertainty within the trained models, not between trainings."
)


#: One line under every table; the full legend is one flag away (``mtrlx evaluate --explain``).
CELL_HINT = "[lo, hi]: 95% interval over seeds (with one seed: within-model only); †: no spread, see --explain"


def summary_table(summary: pd.DataFrame, *, explain: bool = False) -> Any:
    """A rich table of ``summarize``'s output (the cells of ``format_cell``), with the one-line
    hint as caption, or the whole legend with ``explain``."""
    from rich.table import Table

    t = Table(caption=CELL_LEGEND if explain else CELL_HINT)
    for name in ("world", "agent", "episodes", "seeds", "success", "failure", "reward", "length", "return"):
        t.add_column(name, overflow="fold")  # fold, never cut: a cut interval reads as another number
    for d in summary.to_dict("records"):
        t.add_row(
            str(d["world"]), str(d["agent"]), str(d["episodes"]), str(d["seeds"]),
            format_cell(d, "success_rate", 3), format_cell(d, "failure_rate", 3),
            format_cell(d, "final_reward", 3), format_cell(d, "length", 1), format_cell(d, "return", 2),
        )
    return t
