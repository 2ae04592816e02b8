"""Run an agent for many episodes, write the per-episode CSV and summarise it.

Reproducibility: episode ``i`` of a run with seed ``s`` uses the env seed ``episode_seed(s, i)``
(so its variant is fixed by ``(s, i)`` alone), and the agent's randomness for the batch starting at
episode ``j`` comes from ``agent_rng(s, j)``. The same (seed, episodes, batch size, options) therefore
give a byte-identical CSV; a different batch size regroups the agent's random draws (variants stay).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .env import BatchedGridEnv, resolve_world
from .errors import MtrlxError
from .io_utils import atomic_path
from .world import World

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
    from .registry import agents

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
) -> pd.DataFrame:
    """Run ``episodes`` episodes of ``agent_name`` on ``world``; one row per episode.

    Columns: ``BASE_COLUMNS`` then one per agent option (``agent.options()``). ``progress`` is called
    with the number of episodes that have just finished. ``agent``: one already built by
    ``make_agent`` with the same name, runs, seed and options (the CLI builds it first, so that its
    faults come before any progress bar); ``options`` are then not used again.
    """
    w = resolve_world(world)
    if episodes < 1:
        raise MtrlxError(f"episodes must be >= 1, got {episodes}")
    if batch_size < 1:
        raise MtrlxError(f"batch size must be >= 1, got {batch_size}")
    if agent is None:
        agent = make_agent(w, agent_name, runs=runs, seed=seed, options=options)
    parts: list[dict[str, np.ndarray]] = []
    for first in range(0, episodes, batch_size):
        n = min(batch_size, episodes - first)
        env = BatchedGridEnv(w, n, copy_obs=False)  # agents only read obs during act()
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
                "steps": env.t.copy(),
                "outcome": outcome,
                "final_reward": env.final_reward.copy(),
                "return": np.round(env.episode_return, 9),  # float sums of -0.2: round off the noise
            }
        )
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    df = pd.DataFrame({"world": w.name, "agent": agent_name, "seed": int(seed), **cols})
    for k, v in agent.options().items():
        if k in df.columns:
            raise MtrlxError(f"agent {agent_name}: option name {k!r} clashes with a CSV column")
        df[k] = v
    return df


def episodes_path(results_dir: Path, world: str, agent: str, seed: int) -> Path:
    """``<results_dir>/episodes/<world>__<agent>__seed<k>.csv``."""
    return Path(results_dir) / "episodes" / f"{world}__{agent}__seed{seed}.csv"


def write_csv(df: pd.DataFrame, path: Path) -> None:
    """Write atomically with fixed formatting, so the same run gives the same bytes."""
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")


def read_csv(path: Path) -> pd.DataFrame:
    from .errors import DataError

    try:
        df = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise DataError(f"{path}: unreadable episode CSV ({e})") from None
    missing = [c for c in BASE_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"{path}: not an episode CSV (missing column {missing[0]!r})")
    return df


def _ci95(x: pd.Series) -> float:
    n = len(x)
    return float(1.96 * x.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")


def summarize(df: pd.DataFrame, by: tuple[str, ...] = ("world", "agent")) -> pd.DataFrame:
    """One row per group: episodes, outcome rates, mean final reward and mean length (95% CIs), return."""
    rows = []
    for key, g in df.groupby(list(by), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        oc = g["outcome"]
        rows.append(
            {
                **dict(zip(by, key, strict=True)),
                "episodes": len(g),
                "success": float((oc == "success").mean()),
                "failure": float((oc == "failure").mean()),
                "timeout": float((oc == "timeout").mean()),
                "reward": float(g["final_reward"].mean()),
                "reward_ci95": _ci95(g["final_reward"]),
                "length": float(g["steps"].mean()),
                "length_ci95": _ci95(g["steps"]),
                "return": float(g["return"].mean()),
            }
        )
    return pd.DataFrame(rows)


def summary_table(summary: pd.DataFrame) -> Any:
    """A rich table of ``summarize``'s output."""
    from rich.table import Table

    t = Table("world", "agent", "n", "success", "fail", "timeout", "reward ± 95%", "length ± 95%", "return")
    for d in summary.to_dict("records"):
        t.add_row(
            str(d["world"]), str(d["agent"]), str(d["episodes"]),
            f"{d['success']:.3f}", f"{d['failure']:.3f}", f"{d['timeout']:.3f}",
            f"{d['reward']:.3f}±{d['reward_ci95']:.3f}", f"{d['length']:.1f}±{d['length_ci95']:.1f}",
            f"{d['return']:.2f}",
        )
    return t
