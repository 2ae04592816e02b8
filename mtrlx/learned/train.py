"""``train_policy``: PPO / RecurrentPPO (SB3, sb3-contrib) on ``GridVecEnv``, and safe policy files.

A policy file ``runs/<world>/policy_<algo>_seed<k>.zip`` is a zip of two members: ``recipe.json``
(algorithm, observation layout, network sizes, training options, provenance) and ``policy.pt`` (the
policy's ``state_dict`` saved with ``torch.save``). ``load_policy`` rebuilds the network from the
recipe and reads the weights with ``torch.load(weights_only=True)``. SB3's own ``PPO.load`` is not
used: its ``data`` member stores some values (spaces, schedules) as base64 cloudpickle, which it
unpickles, i.e. runs arbitrary code from the file. The recipe is also written beside the zip as
``policy_<algo>_seed<k>.json`` for people to read.
"""

from __future__ import annotations

import io
import json
import time
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mtrlx.env import resolve_world
from mtrlx.errors import MtrlxError
from mtrlx.identity import world_digest
from mtrlx.io_utils import atomic_path, atomic_write_json, check_stored, provenance
from mtrlx.learned.ckpt import check_recipe_world
from mtrlx.learned.features import BONUSES, FeatureSpec
from mtrlx.worlds.world import World

ALGOS = ("ppo", "recurrent-ppo")
FORMAT_VERSION = 1


@dataclass
class TrainConfig:
    """PPO settings for many short-horizon episodes; ``n_steps * num_envs`` samples per update."""

    algo: str = "ppo"
    steps: int = 1_000_000
    seed: int = 0
    bonus: str = "count"
    beta: float = 0.1
    num_envs: int = 256
    n_steps: int = 32
    batch_size: int = 2048
    n_epochs: int = 4
    learning_rate: float = 1e-3
    gamma: float = 0.99
    ent_coef: float = 0.01
    hidden: int = 64
    layout: str = "compact"
    crop: int = 9

    def check(self) -> None:
        if self.algo not in ALGOS:
            raise MtrlxError(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.bonus not in BONUSES:
            raise MtrlxError(f"bonus must be one of {', '.join(BONUSES)}, got {self.bonus!r}")
        if self.steps < 1 or self.num_envs < 1 or self.n_steps < 1 or self.hidden < 1:
            raise MtrlxError("steps, num_envs, n_steps and hidden must be >= 1")


def policy_path(runs: Path, world: str, algo: str, seed: int) -> Path:
    return Path(runs) / world / f"policy_{algo}_seed{seed}.zip"


def quiet(model: Any) -> None:
    """An SB3 model with a logger that writes nothing: left to itself, ``learn`` with ``verbose=0``
    configures one that makes an empty ``SB3-<date>`` folder in the temp directory per run."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))


def _policy_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    kw: dict[str, Any] = {"net_arch": {"pi": [cfg.hidden, cfg.hidden], "vf": [cfg.hidden, cfg.hidden]}}
    if cfg.algo == "recurrent-ppo":
        kw = {"net_arch": {"pi": [cfg.hidden], "vf": [cfg.hidden]}, "lstm_hidden_size": cfg.hidden}
    return kw


def _policy_class(algo: str) -> Any:
    if algo == "ppo":
        from stable_baselines3.common.policies import ActorCriticPolicy

        return ActorCriticPolicy
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

    return RecurrentActorCriticPolicy


def train_policy(
    world: World | str,
    cfg: TrainConfig,
    out: Path,
    *,
    checkpoints: list[int] | None = None,
    on_checkpoint: Callable[[int, Path], None] | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Train, write the policy file ``out`` (and its recipe); return the recipe. ``progress(n)``
    is told the ``n`` env steps of each rollout (PPO trains whole rollouts, ``n_steps x num_envs``).

    At each step count in ``checkpoints`` (reached at the end of an update) the current policy is
    written to ``out`` with ``_steps<N>`` before the suffix and ``on_checkpoint(N, path)`` is called.
    """
    import torch

    # stable-baselines3 (the `rl` extra) only where a policy is trained: the config, the policy
    # files and the flags' checks import without it
    from mtrlx.learned.vecenv import GridVecEnv

    cfg.check()
    w = resolve_world(world).train_world()  # a policy never trains on a held-out variant
    # One thread: the batches are small, and on a shared machine more threads only contend.
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    env = GridVecEnv(w, cfg.num_envs, layout=cfg.layout, crop=cfg.crop, bonus=cfg.bonus, beta=cfg.beta,
                     seed=cfg.seed)
    common: dict[str, Any] = dict(
        n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate,
        gamma=cfg.gamma, ent_coef=cfg.ent_coef, seed=cfg.seed, device="cpu", verbose=0,
        policy_kwargs=_policy_kwargs(cfg),
    )
    if cfg.algo == "ppo":
        from stable_baselines3 import PPO

        model: Any = PPO("MlpPolicy", env, **common)
    else:
        from sb3_contrib import RecurrentPPO

        model = RecurrentPPO("MlpLstmPolicy", env, **common)
    quiet(model)
    from stable_baselines3.common.callbacks import BaseCallback

    pending = sorted(set(checkpoints or []))
    t0 = time.perf_counter()

    def recipe(steps: int) -> dict[str, Any]:
        return make_recipe(w, cfg, steps, time.perf_counter() - t0)

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:  # a rollout's env steps, before its update
            if progress is not None:
                progress(cfg.n_steps * cfg.num_envs)

        def _on_rollout_start(self) -> None:  # after each update
            while pending and self.num_timesteps >= pending[0]:
                n = pending.pop(0)
                p = out.with_name(f"{out.stem}_steps{n}{out.suffix}")
                save_policy(model.policy, recipe(self.num_timesteps), p)
                if on_checkpoint is not None:
                    on_checkpoint(self.num_timesteps, p)

    model.learn(total_timesteps=cfg.steps, callback=Checkpoints())
    rec = recipe(model.num_timesteps)
    save_policy(model.policy, rec, out)
    atomic_write_json(out.with_suffix(".json"), rec)
    return rec


def make_recipe(world: World, cfg: TrainConfig, steps: int, train_seconds: float) -> dict[str, Any]:
    """What ``load_policy`` rebuilds the network from; the world digest refuses a changed world."""
    return {"format": FORMAT_VERSION, "world": world.name, "world_digest": world_digest(world),
            "shape": list(world.shape), "config": asdict(cfg), "policy_kwargs": _policy_kwargs(cfg),
            "trained_steps": int(steps), "train_seconds": round(float(train_seconds), 3),
            "provenance": provenance()}


def save_policy(policy: Any, recipe: dict[str, Any], path: Path) -> None:
    import torch

    buf = io.BytesIO()
    torch.save(policy.state_dict(), buf)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("recipe.json", json.dumps(recipe, indent=2, sort_keys=True))
        z.writestr("policy.pt", buf.getvalue())


def load_policy(path: Path, world: World) -> tuple[Any, dict[str, Any]]:
    """The policy network (eval mode) and its recipe; only tensors are read from the file."""
    import torch

    check_stored(path, "policy file")
    try:
        with zipfile.ZipFile(path) as z:
            recipe = json.loads(z.read("recipe.json"))
            blob = z.read("policy.pt")
        cfg = TrainConfig(**recipe["config"])
        state = torch.load(io.BytesIO(blob), weights_only=True, map_location="cpu")
    except (OSError, KeyError, TypeError, ValueError, zipfile.BadZipFile, RuntimeError) as e:
        raise MtrlxError(f"{path}: not a policy file ({type(e).__name__}: {e})") from None
    check_recipe_world(path, recipe, world, cfg.algo)  # files from before the digest: shape only
    spec = FeatureSpec(world.shape[0], world.shape[1], cfg.layout, cfg.crop)
    obs_space = gym.spaces.Box(0.0, 1.0, shape=(spec.size,), dtype=np.float32)
    policy = _policy_class(cfg.algo)(obs_space, gym.spaces.Discrete(4), lambda _: 0.0, **recipe["policy_kwargs"])
    try:
        policy.load_state_dict(state)
    except RuntimeError as e:
        raise MtrlxError(f"{path}: weights do not fit the recipe ({e})") from None
    policy.set_training_mode(False)
    return policy, recipe
