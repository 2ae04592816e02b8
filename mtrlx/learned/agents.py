"""Registered agents ``ppo`` and ``recurrent-ppo``: a trained policy under the planning agents' protocol.

Each step the policy's greedy (most probable) action is taken epsilon-greedily with the batch's rng
(``planning.epsilon_greedy``, epsilon 0.1 by default like the planning agents), so ``mtrlx evaluate``
runs them like any other agent. The policy is ``runs/<world>/policy_<algo>_seed<k>.zip`` (``seed``
names it, as for the model agents) or the file given as option ``policy``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mtrlx.agents.base import Agent, Info, Obs, probability
from mtrlx.errors import MtrlxError
from mtrlx.learned.features import FeatureSpec, featurize
from mtrlx.planning.valueiter import epsilon_greedy
from mtrlx.worlds.world import World


class _PolicyAgent(Agent):
    algo: ClassVar[str] = "ppo"
    defaults: ClassVar[dict[str, Any]] = {"epsilon": 0.1, "policy": ""}
    checks: ClassVar[dict[str, Any]] = {"epsilon": probability, "policy": lambda n, v: str(v)}

    def __init__(self, world: World | str, *, runs: Path = Path("runs"), seed: int = 0, **options: Any) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        from mtrlx.learned.train import load_policy, policy_path

        path = Path(self._options["policy"]) if self._options["policy"] else policy_path(
            self.runs, self.world.name, self.algo, self.seed)
        if not path.is_file():
            raise MtrlxError(
                f"{path}: no trained policy; make it with: mtrlx train-policy --algo {self.algo} "
                f"--world {self.world.name} --seed {self.seed} --runs {self.runs}")
        self.policy, recipe = load_policy(path, self.world)
        if recipe["config"]["algo"] != self.algo:
            raise MtrlxError(f"{path}: a {recipe['config']['algo']} policy, not {self.algo}")
        cfg = recipe["config"]
        self.spec = FeatureSpec(self.world.shape[0], self.world.shape[1], cfg["layout"], cfg["crop"])
        self._state: Any = None
        self._start = np.ones(0, dtype=bool)

    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        self._state = None
        self._start = np.ones(batch_size, dtype=bool)

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        feats = featurize(obs, self.spec)
        greedy, self._state = self.policy.predict(feats, state=self._state, episode_start=self._start,
                                                  deterministic=True)
        self._start = np.zeros(self.batch_size, dtype=bool)
        q = np.zeros((self.batch_size, 4), dtype=np.float32)
        q[np.arange(self.batch_size), np.asarray(greedy, dtype=np.int64).reshape(-1)] = 1.0
        return epsilon_greedy(q, self._options["epsilon"], self.rng)


class PPOAgent(_PolicyAgent):
    """A PPO policy trained by `mtrlx train-policy --algo ppo` (model-free; epsilon-greedy on its action)."""

    name: ClassVar[str] = "ppo"
    algo: ClassVar[str] = "ppo"


class RecurrentPPOAgent(_PolicyAgent):
    """An LSTM PPO policy (sb3-contrib RecurrentPPO, RL^2-style memory) from `mtrlx train-policy`."""

    name: ClassVar[str] = "recurrent-ppo"
    algo: ClassVar[str] = "recurrent-ppo"
