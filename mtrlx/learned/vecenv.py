"""A Stable-Baselines3 ``VecEnv`` over ``BatchedGridEnv``: many episodes of one world in one numpy step.

SB3's contract, as its own ``DummyVecEnv`` keeps it: finished episodes restart at once (auto-reset)
and the observation returned for them is the new episode's first; the last observation of the
finished one is ``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]`` says a
time-out, and ``infos[i]["episode"] = {"r", "l", "t"}`` (return, length, seconds since the start)
plus ``infos[i]["is_success"]`` (the blue goal) are what SB3 logs. Observations are the flat
vectors of ``features`` (a Box, so SB3's ``MlpPolicy``).

Seeds: ``seed(s)`` then ``reset()`` starts episode ``i`` as ``GridWorldEnv.reset(seed=s + i)``;
restarted episodes draw their variant from one generator seeded by ``s``, so the same seed and the
same actions give the same rollout.

``bonus="count"`` adds ``beta / sqrt(N(position))`` to every reward, ``N`` the visits of that cell
over all training so far (position counts, a standard count-based exploration bonus);
``bonus="count-map"`` counts (position, seen map) pairs instead (a 64-bit hash of the seen mask).
The episode info always reports the world's own reward, without the bonus.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from mtrlx.env import BatchedGridEnv, resolve_world
from mtrlx.errors import MtrlxError
from mtrlx.learned.features import BONUSES, FeatureSpec, featurize, featurize_categories
from mtrlx.worlds.world import World


class GridVecEnv(VecEnv):
    """``num_envs`` auto-resetting episodes of ``world`` (see the module docstring)."""

    def __init__(
        self,
        world: World | str,
        num_envs: int = 256,
        *,
        layout: str = "compact",
        crop: int = 9,
        bonus: str = "none",
        beta: float = 0.1,
        seed: int = 0,
        max_steps: int | None = None,
    ) -> None:
        if bonus not in BONUSES:
            raise MtrlxError(f"bonus must be one of {', '.join(BONUSES)}, got {bonus!r}")
        self.world = resolve_world(world).train_world()  # training only: never a held-out variant
        self.env = BatchedGridEnv(self.world, num_envs, max_steps=max_steps, copy_obs=False)
        H, W = self.world.shape
        self.spec = FeatureSpec(H, W, layout, crop)
        space = gym.spaces.Box(0.0, 1.0, shape=(self.spec.size,), dtype=np.float32)
        super().__init__(num_envs, space, gym.spaces.Discrete(4))
        self.bonus, self.beta = bonus, float(beta)
        self._counts: dict[int, int] = {}
        self._pos_counts = np.zeros(H * W, dtype=np.int64)
        self._hash_w = np.random.default_rng(12345).integers(1, 2**63, size=H * W, dtype=np.uint64) | np.uint64(1)
        self._seed = int(seed)
        self._rng = np.random.default_rng(self._seed)
        self._actions = np.zeros(num_envs, dtype=np.int64)
        self._t0 = time.perf_counter()

    # -------------------------------------------------------------- VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[None | int]:  # type: ignore[override]
        if seed is not None:
            self._seed = int(seed)
        return [self._seed + i for i in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        self.env.reset(seed=self._seed)
        self._rng = np.random.default_rng(self._seed)
        self._t0 = time.perf_counter()
        return self._features(slice(None))

    def _features(self, idx: slice | np.ndarray) -> np.ndarray:
        # The seen map's categories straight from the env's cells and mask: equal to decoding the
        # observation's colours (features.seen_categories, what the agents do; a test holds them
        # equal) but cheaper.
        env = self.env
        cats = np.where(env.seen[idx], env.true_cells()[idx].astype(np.int64) + 1, 0)
        return featurize_categories(cats, env.pos[idx], self.spec)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.int64).reshape(-1)

    def step_wait(self) -> VecEnvStepReturn:
        env = self.env
        _, reward, term, trunc, _ = env.step(self._actions)
        feats = self._features(slice(None))
        rewards = reward.astype(np.float32)
        if self.bonus != "none":
            rewards += self._bonus().astype(np.float32)
        dones = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        idx = np.flatnonzero(dones)
        if idx.size:
            now = round(time.perf_counter() - self._t0, 6)
            for i in idx.tolist():
                infos[i] = {
                    "terminal_observation": feats[i].copy(),
                    "TimeLimit.truncated": bool(trunc[i] and not term[i]),
                    "is_success": bool(env.final_reward[i] > 0),
                    "episode": {"r": float(env.episode_return[i]), "l": int(env.t[i]), "t": now},
                }
            w = self.world.weights
            env.reset_episodes(idx, self._rng.choice(len(w), size=idx.size, p=w))
            # Only the restarted rows change: recompute them rather than the whole batch.
            feats[idx] = self._features(idx)
        return feats, rewards, dones.copy(), infos

    def _bonus(self) -> np.ndarray:
        env = self.env
        flat = env.pos[:, 0] * env.width + env.pos[:, 1]
        if self.bonus == "count":
            np.add.at(self._pos_counts, flat, 1)
            n = self._pos_counts[flat]
        else:
            h = (env.seen.reshape(self.num_envs, -1).astype(np.uint64) * self._hash_w).sum(axis=1, dtype=np.uint64)
            keys = (h ^ (flat.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15))).tolist()
            c = self._counts
            n = np.empty(len(keys), dtype=np.int64)
            for j, k in enumerate(keys):
                n[j] = c[k] = c.get(k, 0) + 1
        return self.beta / np.sqrt(n)

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(self._indices(indices))
        raise AttributeError(f"GridVecEnv has no per-episode attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"GridVecEnv has no per-episode attribute {attr_name!r}")

    def env_method(self, method_name: str, *args: Any, indices: VecEnvIndices = None, **kwargs: Any) -> list[Any]:
        raise AttributeError(f"GridVecEnv has no per-episode method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)


class FeatureGridEnv(gym.Env):
    """One episode with the flat observation of ``features``: for SB3's ``check_env`` and the
    ``DummyVecEnv`` baseline of ``benchmarks/rl_throughput.py``."""

    def __init__(self, world: World | str, *, layout: str = "compact", crop: int = 9) -> None:
        from mtrlx.env import GridWorldEnv

        self.inner = GridWorldEnv(world)
        H, W = self.inner.world.shape
        self.fspec = FeatureSpec(H, W, layout, crop)
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(self.fspec.size,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(4)

    def _feat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return featurize({k: v[None] for k, v in obs.items()}, self.fspec)[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        obs, info = self.inner.reset(seed=seed, options=options)
        return self._feat(obs), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.inner.step(int(action))
        return self._feat(obs), r, term, trunc, info
