"""Training throughput of the learned baselines, and of the SB3 env adapters.

    nice -n 10 python benchmarks/rl_throughput.py --world bw-e --steps 65536
    nice -n 10 python benchmarks/rl_throughput.py --world bw-e --steps 65536 --adapters   # + the adapter table

First table, measured in the same run, one torch thread each, the experiment file's settings
(``experiments/learning.toml``: 256 episodes, 32 steps per update, 4 epochs): ``ppo`` (SB3 PPO,
MlpPolicy 64 x 64, on ``GridVecEnv``), ``rl2`` (the project's GRU loop, ``mtrlx.learned.rl2``, GRU
64), ``varibad`` (``mtrlx.learned.varibad``: GRU 64 belief encoder, its ELBO steps included, MLP
policy) and ``recurrent-ppo`` (sb3-contrib RecurrentPPO, LSTM 64, on ``GridVecEnv``, the reference);
env steps of training per second of wall time (setup and the first update included), and rl2's
ratio to recurrent-ppo.

With ``--adapters``, three more rows: PPO (MlpPolicy 64x64, compact observation, one torch thread)
on ``GridVecEnv`` with 256 episodes; the same PPO on a ``DummyVecEnv`` of 8 ``FeatureGridEnv``
copies (the same observation, one Python env per episode); and the issue's probe, PPO with SB3's
default ``MultiInputPolicy`` on 8 ``GridWorldEnv`` copies (dict observation). Plus the env alone
(random actions, no policy) for the first two. Env steps per second of wall time.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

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


def _rates(train: Callable[[], int]) -> tuple[float, float]:
    """(env steps per wall second, per CPU second of this process): on a loaded machine the second
    says what one free core would give."""
    t, c = time.perf_counter(), time.process_time()
    n = train()
    return n / (time.perf_counter() - t), n / (time.process_time() - c)


def sb3_train(world: str, steps: int, num_envs: int, recurrent: bool) -> int:
    env = GridVecEnv(world, num_envs, bonus="count")
    if recurrent:
        from sb3_contrib import RecurrentPPO

        kw: dict = {"net_arch": {"pi": [64], "vf": [64]}, "lstm_hidden_size": 64}
        model: object = RecurrentPPO("MlpLstmPolicy", env, n_steps=32, batch_size=2048, n_epochs=4, seed=0,
                                     device="cpu", policy_kwargs=kw)
    else:
        kw = {"net_arch": {"pi": [64, 64], "vf": [64, 64]}}
        model = PPO("MlpPolicy", env, n_steps=32, batch_size=2048, n_epochs=4, seed=0, device="cpu", policy_kwargs=kw)
    model.learn(total_timesteps=steps)  # type: ignore[attr-defined]
    return int(model.num_timesteps)  # type: ignore[attr-defined]


def rl2_train(world: str, steps: int) -> int:
    from mtrlx.learned.rl2 import RL2Config, RL2Trainer
    from mtrlx.learned.runs import _typed, read_experiment
    from mtrlx.registry import get_world

    _, hyper = read_experiment(Path(__file__).resolve().parent.parent / "experiments" / "learning.toml", "rl2")
    tr = RL2Trainer(get_world(world), _typed(RL2Config, hyper, "rl2"))
    while tr.steps < steps:
        tr.update()
    return tr.steps


def varibad_train(world: str, steps: int) -> int:
    from mtrlx.learned.runs import _typed, read_experiment
    from mtrlx.learned.varibad import VariBADConfig, VariBADTrainer
    from mtrlx.registry import get_world

    _, hyper = read_experiment(Path(__file__).resolve().parent.parent / "experiments" / "learning.toml", "varibad")
    tr = VariBADTrainer(get_world(world), _typed(VariBADConfig, hyper, "varibad"))
    while tr.steps < steps:
        tr.update()
    return tr.steps


def algo_table(world: str, steps: int, num_envs: int, threads: int = 1) -> None:
    ppo = _rates(lambda: sb3_train(world, steps, num_envs, False))
    rl2 = _rates(lambda: rl2_train(world, steps))
    vb = _rates(lambda: varibad_train(world, steps))
    rec = _rates(lambda: sb3_train(world, steps, num_envs, True))
    print(f"| algo ({world}, {steps:,} steps, {threads} torch thread{'s' if threads > 1 else ''}) | policy "
          "| env steps/s (wall) | env steps per CPU s |")
    print("|---|---|---:|---:|")
    for name, pol, (w, c) in (("ppo (SB3 PPO on GridVecEnv, count bonus)", "MLP 64x64", ppo),
                              ("rl2 (mtrlx.learned.rl2, count bonus)", "GRU 64", rl2),
                              ("varibad (mtrlx.learned.varibad, count bonus)", "GRU 64 encoder + MLP 64", vb),
                              ("recurrent-ppo (sb3-contrib RecurrentPPO, count bonus)", "LSTM 64", rec)):
        print(f"| {name} | {pol} | {w:,.0f} | {c:,.0f} |")
    print(f"\nrl2 / recurrent-ppo: {rl2[0] / rec[0]:.1f}x (wall), {rl2[1] / rec[1]:.1f}x (CPU); "
          f"rl2 / ppo: {rl2[0] / ppo[0]:.2f}x (wall); varibad / rl2: {vb[0] / rl2[0]:.2f}x (wall), "
          f"{vb[1] / rl2[1]:.2f}x (CPU)\n", flush=True)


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
    ap.add_argument("--adapters", action="store_true", help="Also the GridVecEnv vs DummyVecEnv table.")
    ap.add_argument("--threads", type=int, default=1,
                    help="Torch threads for every algorithm (2: the issue's '2 cores'; the runs used 1).")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    algo_table(a.world, a.steps, a.num_envs, a.threads)
    if not a.adapters:
        return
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
