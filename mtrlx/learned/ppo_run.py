"""SB3 PPO as a resumable trainer: the same ``update / state / load_state`` protocol as ``rl2.RL2Trainer``.

``update()`` is one SB3 iteration (``n_steps`` steps of ``num_envs`` episodes, then the PPO epochs),
run as ``model.learn(total_timesteps=n_envs * n_steps, reset_num_timesteps=False)``: SB3 keeps its
last observation between ``learn`` calls, and with constant learning-rate and clip schedules (the
only ones ``TrainConfig`` makes) a sequence of one-iteration ``learn`` calls is the same training as
one long call. ``state()`` holds what the next iteration depends on and SB3's own ``save`` would
pickle: the policy and optimizer ``state_dict``s, the global torch / numpy / ``random`` generators
(SB3 samples actions from torch's and shuffles minibatches with ``np.random``), the last observation
and episode starts, the counters, and the ``GridVecEnv``'s episodes, visit counts and variant
generator. Stored as tensors and JSON, read with ``weights_only=True``: nothing is unpickled.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from mtrlx.errors import MtrlxError
from mtrlx.learned.ckpt import write_zip
from mtrlx.learned.train import TrainConfig, _policy_kwargs, make_recipe, quiet
from mtrlx.learned.vecenv import GridVecEnv
from mtrlx.worlds.world import World

_ENV_ARRAYS = ("variant", "pos", "seen", "t", "done", "terminated", "truncated", "final_reward", "episode_return")


class PPOTrainer:
    """Stable-Baselines3 PPO on ``GridVecEnv``, one iteration per ``update()``."""

    algo = "ppo"

    def __init__(self, world: World, cfg: TrainConfig) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback

        cfg.check()
        if cfg.algo != "ppo":
            raise MtrlxError(f"PPOTrainer trains ppo, got {cfg.algo!r}")
        self.world, self.cfg = world.train_world(), cfg  # never a held-out variant
        torch.manual_seed(cfg.seed)
        self.venv = GridVecEnv(self.world, cfg.num_envs, layout=cfg.layout, crop=cfg.crop, bonus=cfg.bonus,
                               beta=cfg.beta, seed=cfg.seed)
        self.model: Any = PPO("MlpPolicy", self.venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                              n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
                              ent_coef=cfg.ent_coef, seed=cfg.seed, device="cpu", verbose=0,
                              policy_kwargs=_policy_kwargs(cfg))
        quiet(self.model)
        self.steps_per_update = cfg.num_envs * cfg.n_steps
        self._stats = np.zeros(4)
        stats = self._stats

        class _Episodes(BaseCallback):  # finished training episodes, from the infos SB3 is handed
            def _on_step(self) -> bool:
                infos, dones = self.locals["infos"], self.locals["dones"]
                for i in np.flatnonzero(dones):
                    ep = infos[i].get("episode")
                    if ep is not None:
                        stats[:] += (1, bool(infos[i].get("is_success")), ep["r"], ep["l"])
                return True

        self._callback = _Episodes()
        self._started = False

    @property
    def steps(self) -> int:
        return int(self.model.num_timesteps)

    def update(self) -> None:
        self.model.learn(total_timesteps=self.steps_per_update, reset_num_timesteps=not self._started,
                         callback=self._callback)
        self._started = True

    def take_stats(self) -> dict[str, float]:
        n, s, r, ln = self._stats
        self._stats[:] = 0
        if n == 0:
            return {"episodes": 0.0, "success": float("nan"), "return": float("nan"), "length": float("nan")}
        return {"episodes": float(n), "success": s / n, "return": r / n, "length": ln / n}

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> tuple[dict[str, Any], dict[str, Any]]:
        if not self._started:
            raise MtrlxError("a PPO run has no state before its first update")
        m, v = self.model, self.venv
        np_state = cast(tuple[Any, ...], np.random.get_state(legacy=True))
        counts = np.array(sorted(v._counts.items()), dtype=np.uint64).reshape(-1, 2)
        env = {k: torch.from_numpy(np.array(getattr(v.env, k))) for k in _ENV_ARRAYS}
        env["pos_counts"] = torch.from_numpy(v._pos_counts.copy())
        env["map_counts"] = torch.from_numpy(counts.view(np.int64).copy())  # uint64 keys kept bit for bit
        tensors = {"policy": m.policy.state_dict(), "opt": m.policy.optimizer.state_dict(),
                   "torch_rng": torch.get_rng_state(), "np_keys": torch.from_numpy(np_state[1].astype(np.int64)),
                   "last_obs": torch.from_numpy(np.array(m._last_obs)),
                   "last_starts": torch.from_numpy(np.array(m._last_episode_starts)), "env": env}
        values = {"np_rest": [np_state[0], int(np_state[2]), int(np_state[3]), float(np_state[4])],
                  "py_random": _jsonable(random.getstate()), "env_rng": v._rng.bit_generator.state,
                  "num_timesteps": int(m.num_timesteps), "n_updates": int(m._n_updates),
                  "episode_num": int(m._episode_num), "stats": [float(x) for x in self._stats]}
        return tensors, values

    def load_state(self, tensors: dict[str, Any], values: dict[str, Any]) -> None:
        m, v = self.model, self.venv
        try:
            m.policy.load_state_dict(tensors["policy"])
            m.policy.optimizer.load_state_dict(tensors["opt"])
            torch.set_rng_state(tensors["torch_rng"])
            name, pos, has_gauss, cached = values["np_rest"]
            np.random.set_state((name, tensors["np_keys"].numpy().astype(np.uint32), pos, has_gauss, cached))
            random.setstate(_tupled(values["py_random"]))
            env = tensors["env"]
            for k in _ENV_ARRAYS:
                getattr(v.env, k)[...] = env[k].numpy()
            # BatchedGridEnv has no state setter; its image buffer is a function of variant and seen.
            v.env._image[...] = v.env._rgb[v.env.variant] * v.env.seen[:, None]
            v._pos_counts[...] = env["pos_counts"].numpy()
            pairs = env["map_counts"].numpy().view(np.uint64).reshape(-1, 2)
            v._counts = {int(a): int(b) for a, b in pairs}
            v._rng.bit_generator.state = values["env_rng"]
            m._last_obs = tensors["last_obs"].numpy().copy()
            m._last_episode_starts = tensors["last_starts"].numpy().copy()
            m.num_timesteps = int(values["num_timesteps"])
            m._n_updates = int(values["n_updates"])
            m._episode_num = int(values["episode_num"])
            self._stats[:] = values["stats"]
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise MtrlxError(f"checkpoint does not fit this ppo run ({type(e).__name__}: {str(e)[:200]})") from None
        self._started = True

    def save_policy(self, path: Path, train_seconds: float) -> dict[str, Any]:
        rec = make_recipe(self.world, self.cfg, self.steps, train_seconds)
        write_zip(path, rec, self.model.policy.state_dict())
        return rec


def _jsonable(x: Any) -> Any:
    return [_jsonable(y) for y in x] if isinstance(x, (tuple, list)) else x


def _tupled(x: Any) -> Any:
    return tuple(_tupled(y) for y in x) if isinstance(x, list) else x
