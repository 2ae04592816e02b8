"""PPO training throughput: GridVecEnv (one BatchedGridEnv of N episodes) vs SB3 DummyVecEnv copies.

    nice -n 10 python benchmarks/rl_throughput.py --world bw-e --steps 65536

Three rows, measured in the same run: PPO (MlpPolicy 64x64, compact observation, one torch thread)
on ``GridVecEnv`` with 256 episodes; the same PPO on a ``DummyVecEnv`` of 8 ``FeatureGridEnv``
copies (the same observation, one Python env per episode); and the issue's probe, PPO with SB3's
default ``MultiInputPolicy`` on 8 ``GridWorldEnv`` copies (dict observation). Plus the env alone
(random actions, no policy) for the first two. Env steps per second of wall time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from mtrlx.env import GridWorldEnv
from mtrlx.learned.vecenv import FeatureGridEnv, GridVecEnv


def ppo_rate(env: object, steps: int, policy: str = "MlpPolicy", n_steps: int = 32) -> float:
    kw = {"net_arch": {"pi": [64, 64], "vf": [64, 64]}}
    model = PPO(policy, env, n_steps=n_steps, batch_size=2048, n_epochs=4, seed=0, device="cpu", policy_kwargs=kw)
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    return model.num_timesteps / (time.perf_counter() - t)


def env_rate(env: object, steps: int) -> float:
    n = env.num_envs  # type: ignore[attr-defined]
    env.reset()  # type: ignore[attr-defined]
    acts = np.random.default_rng(0).integers(0, 4, (steps // n, n))
    t = time.perf_counter()
    for a in acts:
        env.step(a)  # type: ignore[attr-defined]
    return acts.size / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", default="bw-e")
    ap.add_argument("--steps", type=int, default=65536)
    ap.add_argument("--num-envs", type=int, default=256)
    a = ap.parse_args()
    torch.set_num_threads(1)
    rows = [
        ("GridVecEnv", a.num_envs, "compact MLP",
         env_rate(GridVecEnv(a.world, a.num_envs), a.steps),
         ppo_rate(GridVecEnv(a.world, a.num_envs), a.steps)),
        ("DummyVecEnv(FeatureGridEnv)", 8, "compact MLP",
         env_rate(DummyVecEnv([lambda: FeatureGridEnv(a.world)] * 8), a.steps // 4),
         ppo_rate(DummyVecEnv([lambda: FeatureGridEnv(a.world)] * 8), a.steps // 4, n_steps=256)),
        ("DummyVecEnv(GridWorldEnv)", 8, "MultiInputPolicy",
         float("nan"),
         ppo_rate(DummyVecEnv([lambda: GridWorldEnv(a.world)] * 8), a.steps // 8, "MultiInputPolicy", n_steps=256)),
    ]
    print(f"| env ({a.world}) | episodes | policy | env alone, steps/s | PPO training, steps/s |")
    print("|---|---:|---|---:|---:|")
    for name, n, pol, e, p in rows:
        print(f"| {name} | {n} | {pol} | {'-' if np.isnan(e) else f'{e:,.0f}'} | {p:,.0f} |")


if __name__ == "__main__":
    main()
