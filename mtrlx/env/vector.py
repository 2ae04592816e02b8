"""The batched core behind Gymnasium's ``VectorEnv`` API, registered as the ids' vector entry point.

``gym.make_vec("mtrlx/BW-H-v0", num_envs=256, vectorization_mode="vector_entry_point")`` returns a
:class:`GridVectorEnv`: one :class:`~mtrlx.env.batched.BatchedGridEnv` stepping all sub-envs in
numpy, with Gymnasium's default next-step autoreset (the step after an episode ends resets that
sub-env, ignores its action and returns reward 0). It gives exactly what ``SyncVectorEnv`` over
``GridWorldEnv`` gives on the same seeds: ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i``,
and an autoreset draws the next variant from that sub-env's own generator, as an unseeded
``GridWorldEnv.reset()`` does (``tests/test_env.py`` holds the two side by side).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mtrlx.env.batched import BatchedGridEnv, resolve_world
from mtrlx.env.single import GridWorldEnv
from mtrlx.errors import MtrlxError
from mtrlx.worlds.world import World


class GridVectorEnv(VectorEnv):
    """``num_envs`` episodes of one world, stepped together (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, world: World | str = "bw-h", **kwargs: Any) -> None:
        if kwargs:
            raise MtrlxError(f"GridVectorEnv: unknown argument(s) {', '.join(sorted(kwargs))} (known: num_envs, world)")
        if int(num_envs) < 1:
            raise MtrlxError(f"num_envs must be >= 1, got {num_envs}")
        self.world = resolve_world(world)
        self.num_envs = int(num_envs)
        self._env = BatchedGridEnv(self.world, self.num_envs)
        single = GridWorldEnv(self.world)
        self.single_observation_space = single.observation_space
        self.single_action_space: spaces.Discrete = single.action_space  # type: ignore[assignment]
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        variants = (options or {}).get("variants")
        obs, info = self._env.reset(seed=seed, variants=variants)
        self._autoreset[:] = False
        return self._copy(obs), self._infos(info)

    def step(self, actions: np.ndarray | Sequence[int]
             ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        pending = np.flatnonzero(self._autoreset)
        # Sub-envs that ended last step are still frozen in the core, so this step leaves them
        # where they are with reward 0; they are restarted just after, and report their reset obs.
        obs, reward, terminated, truncated, info = self._env.step(np.asarray(actions, dtype=np.int64))
        if pending.size:
            w = self.world.weights
            variants = np.array([self._env.rngs[i].choice(len(w), p=w) for i in pending], dtype=np.int64)
            self._env.reset_episodes(pending, variants)
            obs, info = self._env.observation(), self._env.info()
        self._autoreset = terminated | truncated
        return (self._copy(obs), reward.astype(np.float64), terminated.copy(), truncated.copy(),
                self._infos(info))

    @staticmethod
    def _copy(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: np.array(v, copy=True) for k, v in obs.items()}  # the core reuses its buffers

    def _infos(self, info: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in info.items():  # Gymnasium's vector-info form: each key with its "_key" mask
            out[k] = np.array(v, copy=True)
            out[f"_{k}"] = np.ones(self.num_envs, dtype=bool)
        return out


__all__ = ["GridVectorEnv"]
