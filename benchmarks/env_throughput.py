"""Environment throughput: mtrlx's single and batched envs beside MiniGrid, random actions.

    python benchmarks/env_throughput.py [--world bw-h] [--batch 256] [--seconds 2] [--repeats 3]

Counts only real environment steps (a finished episode is reset at once in the single envs; the
batch is re-reset when all its episodes have finished, and frozen episodes are not counted). Each
figure is the best of ``--repeats`` timed runs, which filters out other processes' load. Targets
(benchmarks/README.md): single env >= MiniGrid's single env; batched (B = 256) >= 50 x MiniGrid.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mtrlx.env import BatchedGridEnv, GridWorldEnv
from mtrlx.registry import get_world


def _best(fn: Callable[[float], float], seconds: float, repeats: int) -> float:
    fn(min(0.2, seconds))  # warm-up (imports, caches)
    return max(fn(seconds) for _ in range(repeats))


def _gym_rate(env: Any, acts: list[int], seconds: float) -> float:
    """Steps/s of a gymnasium-style env under a fixed action list, reset at every episode end."""
    n, t0 = 0, time.perf_counter()
    while True:
        for a in acts[:4096]:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        n += 4096
        acts = acts[4096:] + acts[:4096]
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def single_rate(world: str, seconds: float) -> float:
    env = GridWorldEnv(world)
    env.reset(seed=0)
    acts = np.random.default_rng(0).integers(4, size=1 << 16).tolist()
    return _gym_rate(env, acts, seconds)


def batched_rate(world: str, batch: int, seconds: float, *, copy_obs: bool = True) -> float:
    env = BatchedGridEnv(world, batch, copy_obs=copy_obs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.integers(4, size=(256, batch))
    n, k, resets, t0 = 0, 0, 0, time.perf_counter()
    while True:
        for _ in range(64):
            n += int(batch - env.done.sum())  # real steps only: frozen episodes do not count
            env.step(acts[k % 256])
            k += 1
            if env.done.all():
                resets += 1
                env.reset(seed=resets * batch)
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def minigrid_rate(seconds: float) -> float | None:
    try:
        from minigrid.envs import EmptyEnv
    except ImportError:
        return None
    env = EmptyEnv(size=28, agent_view_size=5)
    env.reset(seed=0)
    # The three navigation actions (left, right, forward): the others are no-ops in EmptyEnv.
    acts = np.random.default_rng(0).integers(3, size=1 << 16).tolist()
    return _gym_rate(env, acts, seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="bw-h")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="Also print the figures as one JSON line.")
    args = ap.parse_args()
    get_world(args.world)  # fail early, with the registry's message, on an unknown world

    s, r = args.seconds, args.repeats
    rows: list[tuple[str, float | None]] = [
        ("minigrid EmptyEnv(size=28, agent_view_size=5), single", _best(lambda x: minigrid_rate(x) or 0.0, s, r)
         if minigrid_rate(0.01) is not None else None),
        (f"mtrlx GridWorldEnv({args.world}), single", _best(lambda x: single_rate(args.world, x), s, r)),
        (f"mtrlx BatchedGridEnv({args.world}, B={args.batch})",
         _best(lambda x: batched_rate(args.world, args.batch, x), s, r)),
        (f"mtrlx BatchedGridEnv({args.world}, B={args.batch}, copy_obs=False)",
         _best(lambda x: batched_rate(args.world, args.batch, x, copy_obs=False), s, r)),
    ]
    mg = rows[0][1]
    width = max(len(name) for name, _ in rows)
    print(f"{'environment':<{width}}  {'env-steps/s':>12}  {'x minigrid':>10}")
    for name, rate in rows:
        if rate is None:
            print(f"{name:<{width}}  {'(not installed)':>12}")
            continue
        ratio = f"{rate / mg:10.1f}" if mg else f"{'-':>10}"
        print(f"{name:<{width}}  {rate:12,.0f}  {ratio}")
    if mg:
        single, copied, views = rows[1][1] or 0.0, rows[2][1] or 0.0, rows[3][1] or 0.0
        print(f"target single >= minigrid: {'met' if single >= mg else 'NOT met'}; "
              f"target batched >= 50 x minigrid: copy_obs=False (what collect and evaluate use) "
              f"{'met' if views >= 50 * mg else 'NOT met'} ({views / mg:.1f}x), "
              f"with copied observations {'met' if copied >= 50 * mg else 'NOT met'} ({copied / mg:.1f}x)")
    if args.json:
        print(json.dumps({name: rate for name, rate in rows}))


if __name__ == "__main__":
    main()
