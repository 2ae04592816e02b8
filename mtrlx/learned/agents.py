"""Registered agents ``ppo``, ``recurrent-ppo``, ``rl2`` and ``varibad``: a trained policy under the planning agents' protocol.

Each step the policy's greedy (most probable) action is taken epsilon-greedily with the batch's rng
(``planning.epsilon_greedy``, epsilon 0.1 by default like the planning agents), so ``mtrlx evaluate``
runs them like any other agent. The policy is ``runs/<world>/policy_<algo>_seed<k>.zip`` (``seed``
names it, as for the model agents) or the file given as option ``policy``. A policy whose recipe
carries a world digest is refused (one line) when the world's content changed since training.

``rl2`` keeps its GRU state per episode of the batch: reset at ``reset``, fed each step with the
seen-map window, position and presence flags (``rl2_env.observe_parts``, the training observation)
and the action actually taken the step before (the epsilon-greedy one, as in training).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mtrlx.agents.base import Agent, Info, Obs, probability
from mtrlx.errors import MtrlxError, check_requires
from mtrlx.learned.features import FeatureSpec, featurize
from mtrlx.planning.valueiter import epsilon_greedy
from mtrlx.worlds.world import World


class _PolicyAgent(Agent):
    algo: ClassVar[str] = "ppo"
    defaults: ClassVar[dict[str, Any]] = {"epsilon": 0.1, "policy": ""}
    checks: ClassVar[dict[str, Any]] = {"epsilon": probability, "policy": lambda n, v: str(v)}

    def __init__(self, world: World | str, *, runs: Path = Path("runs"), seed: int = 0, **options: Any) -> None:
        check_requires(type(self), f"agent {self.name}")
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
    #: Optional dependencies by pip extra (``errors.check_requires``: one line where one is missing).
    requires: ClassVar[dict[str, tuple[str, ...]]] = {"rl": ("stable_baselines3",)}


class RecurrentPPOAgent(_PolicyAgent):
    """An LSTM PPO policy (sb3-contrib RecurrentPPO, RL^2-style memory) from `mtrlx train-policy`."""

    name: ClassVar[str] = "recurrent-ppo"
    algo: ClassVar[str] = "recurrent-ppo"
    requires: ClassVar[dict[str, tuple[str, ...]]] = {"rl": ("stable_baselines3", "sb3_contrib")}


class RL2Agent(Agent):
    """An RL² GRU policy trained by `mtrlx train-policy --algo rl2` (model-free meta-RL; epsilon-greedy)."""

    name: ClassVar[str] = "rl2"
    defaults: ClassVar[dict[str, Any]] = {"epsilon": 0.1, "policy": ""}
    checks: ClassVar[dict[str, Any]] = {"epsilon": probability, "policy": lambda n, v: str(v)}

    def __init__(self, world: World | str, *, runs: Path = Path("runs"), seed: int = 0, **options: Any) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        from mtrlx.learned.rl2 import load_rl2_policy
        from mtrlx.learned.train import policy_path

        path = Path(self._options["policy"]) if self._options["policy"] else policy_path(
            self.runs, self.world.name, "rl2", self.seed)
        if not path.is_file():
            raise MtrlxError(
                f"{path}: no trained policy; make it with: mtrlx train-policy --algo rl2 "
                f"--world {self.world.name} --seed {self.seed} --runs {self.runs}")
        self.net, recipe = load_rl2_policy(path, self.world)
        self.crop = int(recipe["config"]["crop"])
        self._h: Any = None
        self._prev = np.zeros(0, dtype=np.int64)

    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        import torch

        from mtrlx.learned.rl2 import NO_ACTION

        super().reset(batch_size, rng)
        self._h = torch.zeros(batch_size, self.net.gru.hidden_size)
        self._prev = np.full(batch_size, NO_ACTION, dtype=np.int64)
        self._first = True

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        import torch

        from mtrlx.learned.features import seen_categories
        from mtrlx.learned.rl2_env import observe_parts

        window, present = observe_parts(seen_categories(obs["image"], obs["mask"]), obs["position"], self.crop)
        start = torch.full((self.batch_size,), 1.0 if self._first else 0.0)
        with torch.no_grad():
            x = self.net.embed(torch.from_numpy(window), torch.from_numpy(np.array(obs["position"], dtype=np.int64)),
                               torch.from_numpy(present), torch.from_numpy(self._prev))
            self._h = self.net.core(x, self._h, start)
            logits, _ = self.net.heads(self._h)
        self._first = False
        q = np.zeros((self.batch_size, 4), dtype=np.float32)
        q[np.arange(self.batch_size), logits.argmax(1).numpy()] = 1.0
        actions = epsilon_greedy(q, self._options["epsilon"], self.rng)
        self._prev = np.asarray(actions, dtype=np.int64).copy()
        return actions


class VariBADAgent(Agent):
    """A VariBAD policy trained by `mtrlx train-policy --algo varibad`: the encoder's belief over the
    task, updated every step from what the agent sees, and the policy on the observation and that
    belief (epsilon-greedy, like every agent)."""

    name: ClassVar[str] = "varibad"
    defaults: ClassVar[dict[str, Any]] = {"epsilon": 0.1, "policy": ""}
    checks: ClassVar[dict[str, Any]] = {"epsilon": probability, "policy": lambda n, v: str(v)}

    def __init__(self, world: World | str, *, runs: Path = Path("runs"), seed: int = 0, **options: Any) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        from mtrlx.learned.runs import run_paths
        from mtrlx.learned.varibad import load_varibad_policy

        path = Path(self._options["policy"]) if self._options["policy"] else run_paths(
            self.runs, self.world.name, "varibad", self.seed)["policy"]
        if not path.is_file():
            raise MtrlxError(
                f"{path}: no trained policy; make it with: mtrlx train-policy --algo varibad "
                f"--world {self.world.name} --seed {self.seed} --runs {self.runs}")
        self.net, recipe = load_varibad_policy(path, self.world)
        self.crop = int(recipe["config"]["crop"])
        self._h: Any = None

    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        import torch

        from mtrlx.learned.rl2 import NO_ACTION

        super().reset(batch_size, rng)
        self._h = torch.zeros(batch_size, self.net.hidden)
        self._prev = np.full(batch_size, NO_ACTION, dtype=np.int64)
        self._prev_pos = np.full((batch_size, 2), -1, dtype=np.int64)
        self._first = True

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        import torch

        from mtrlx.learned.features import seen_categories
        from mtrlx.learned.rl2_env import observe_parts

        pos = np.array(obs["position"], dtype=np.int64)
        window, present = observe_parts(seen_categories(obs["image"], obs["mask"]), pos, self.crop)
        bumped = (pos == self._prev_pos).all(1)  # a move that left the agent in place (as in training)
        start = torch.full((self.batch_size,), 1.0 if self._first else 0.0)
        w, p, pr = torch.from_numpy(window), torch.from_numpy(pos), torch.from_numpy(present)
        with torch.no_grad():
            x = self.net.enc_embed(w, p, pr, torch.from_numpy(self._prev), torch.from_numpy(bumped))
            self._h = self.net.enc_step(x, self._h, start)
            mu, logvar = self.net.belief(self._h)
            logits, _ = self.net.policy(w, p, pr, torch.cat([mu, logvar], dim=1))
        self._first = False
        q = np.zeros((self.batch_size, 4), dtype=np.float32)
        q[np.arange(self.batch_size), logits.argmax(1).numpy()] = 1.0
        actions = epsilon_greedy(q, self._options["epsilon"], self.rng)
        self._prev = np.asarray(actions, dtype=np.int64).copy()
        self._prev_pos = pos
        return actions
