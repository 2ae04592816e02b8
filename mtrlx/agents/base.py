"""Agent base classes: the contract every agent follows, option handling, and the planning loop.

Contract (ARCHITECTURE.md "agents/"):

* ``AgentClass(world, *, runs=Path("runs"), seed=0, **options)``. ``seed`` names the trained models
  to load (``runs/<world>/vae_seed<k>.pt``), it is not the source of randomness; ``options`` are
  checked against the class's ``defaults`` (an unknown name or a bad value is an ``MtrlxError``).
* ``reset(batch_size, rng)`` before each batch of episodes; ``rng`` is the *only* randomness the agent
  may use for that batch (epsilon, ties, posterior samples), so a seeded evaluation reproduces.
* ``act(obs, info, active) -> (B,) int64`` once per step with the batched env's observation and info
  and the bool mask of episodes still running (actions for finished episodes are ignored).
* ``options() -> dict`` the options it runs with, written as CSV columns.
* ``records() -> dict`` after each batch: what each of its episodes ran with (a ``(B,)`` array or one
  value for the batch), written as CSV columns after the options but never part of the agent's
  spec: e.g. ``sweeps_used`` where an option said ``iters=auto`` (``RECORDS`` below).

Records vs options. An option is what the user asked (``planner=auto``, ``iters=auto``) and names
the agent's table row; a record is what that resolved to in each episode (``planner_used=approx``,
``sweeps_used=140``) and names nothing: ``mtrlx.evaluate.episodes`` treats record columns as data,
so adding one never changes an agent's spec or row label. ``evaluate`` calls ``records()`` at the end
of each batch (``batch_records``) and appends the columns after the option columns, so the columns
before them are what they were before records existed. ``RECORDS`` are the built-in names (README
"Episode CSV columns"); a plugin agent adds its own by naming them in its class's ``record_names``, which the
CSV reader looks up in the registry.

``PlanningAgent`` adds the paper's action loop: every ``persist`` (tau) steps the agent replans
(``plan`` returns a Q table ``(n, 4, H, W)`` for the episodes being replanned). Option
``persist_mode`` (offered by the model agents, ``PlanningAgent.persist_option``) says what persists
between replans:

- ``"plan"`` (default; the authors' code): the Q table persists, and at *every* step the agent acts
  epsilon-greedily on it at its current position;
- ``"action"`` (the paper's wording, "the action persists tau steps"): the epsilon-greedy action
  chosen at the replan is repeated until the next replan.

Subclasses implement ``plan``; they may override ``replan_mask`` (e.g. to replan early when the
belief changes; in ``"action"`` mode such a replan also picks a new action).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mtrlx.env import resolve_world
from mtrlx.errors import MtrlxError
from mtrlx.planning.horizon import grid_reach, reach_warning, resolve_iters
from mtrlx.planning.valueiter import epsilon_greedy, q_at
from mtrlx.worlds.world import World

Obs = dict[str, np.ndarray]
#: ``PlanningAgent`` option ``persist_mode``: what persists for ``persist`` steps (default first).
PERSIST_MODES: tuple[str, ...] = ("plan", "action")
Info = dict[str, Any]


# ----------------------------------------------------------------------------- records

#: The built-in record columns and what each holds (README "Episode CSV columns").
RECORDS: dict[str, str] = {
    "planner_used": "the belief planner that planned the episode: exact, or approx if the search planned any "
                    "of its decisions (bayes, mtrl-bayes)",
    "sweeps_used": "value-iteration sweeps per plan (option iters resolved; iters=auto from what the agent knows)",
    "fallback": "1 when mtrl-bayes's hypotheses were all contradicted in that episode and it fell back, else 0",
}


def batch_records(agent: Any, agent_name: str, n: int) -> dict[str, np.ndarray]:
    """The agent's record columns (``RECORDS`` and its own) for the batch of ``n`` episodes it just
    ran, each as ``(n,)``; a constant is repeated. An agent without ``records`` has none."""
    get = getattr(agent, "records", None)
    got = get() if callable(get) else {}
    out: dict[str, np.ndarray] = {}
    for k, v in dict(got).items():
        a = np.asarray(v)
        if a.ndim == 0:
            a = np.full(n, a.item(), dtype=a.dtype)
        if a.shape != (n,):
            raise MtrlxError(f"agent {agent_name}: record {k!r} has shape {a.shape}, expected one value per "
                             f"episode ({n},)")
        out[str(k)] = a.copy()  # the agent reuses its arrays in the next batch
    return out


# ----------------------------------------------------------------------------- option checks


def positive_int(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer, float)) or int(v) != v or int(v) < 1:
        raise MtrlxError(f"option {name} must be a positive integer, got {v!r}")
    return int(v)


def int_in(lo: int, hi: int) -> Callable[[str, Any], int]:
    """An option check: an integer in ``lo..hi``."""
    def check(name: str, v: Any) -> int:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer, float)) or int(v) != v or not lo <= int(v) <= hi:
            raise MtrlxError(f"option {name} must be an integer in {lo}..{hi}, got {v!r}")
        return int(v)

    return check


def probability(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not 0.0 <= float(v) <= 1.0:
        raise MtrlxError(f"option {name} must be a number in [0, 1], got {v!r}")
    return float(v)


def non_negative(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not math.isfinite(v) or v < 0:
        raise MtrlxError(f"option {name} must be a finite number >= 0, got {v!r}")
    return float(v)


def iters_option(name: str, v: Any) -> int | str:
    """Option ``iters``: a positive number of value-iteration sweeps, or ``auto`` (from the world:
    ``mtrlx.planning.horizon.resolve_iters``)."""
    if isinstance(v, str) and v.lower() == "auto":
        return "auto"
    if isinstance(v, str):
        raise MtrlxError(f"option {name} must be a positive integer or auto, got {v!r}")
    return positive_int(name, v)


def choice(*allowed: str) -> Callable[[str, Any], str]:
    def check(name: str, v: Any) -> str:
        if v not in allowed:
            raise MtrlxError(f"option {name} must be one of {', '.join(allowed)}, got {v!r}")
        return str(v)

    return check


def _default_check(name: str, default: Any) -> Callable[[str, Any], Any]:
    if isinstance(default, bool):

        def check_bool(n: str, v: Any) -> bool:
            if isinstance(v, str) and v.lower() in ("true", "1", "yes", "false", "0", "no"):
                return v.lower() in ("true", "1", "yes")
            if not isinstance(v, (bool, np.bool_)):
                raise MtrlxError(f"option {n} must be true or false, got {v!r}")
            return bool(v)

        return check_bool
    if isinstance(default, int):
        return positive_int
    if isinstance(default, float):
        return non_negative
    return lambda n, v: v


class Agent:
    """Base class of every agent (see the module docstring for the contract)."""

    #: Registry name, set by each subclass.
    name: ClassVar[str] = "agent"
    #: Option name -> default value (the paper's). Only these names are accepted.
    defaults: ClassVar[dict[str, Any]] = {}
    #: Option name -> checker ``(name, value) -> value``; options without one are checked by type.
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {}
    #: Record columns of this agent beyond ``RECORDS`` (a plugin's own), so the
    #: CSV reader keeps them out of the agent's spec.
    record_names: ClassVar[tuple[str, ...]] = ()

    def __init__(self, world: World | str, *, runs: Path = Path("runs"), seed: int = 0, **options: Any) -> None:
        self.world: World = resolve_world(world)
        self.runs = Path(runs)
        self.seed = int(seed)
        self._options = self._check_options(options)
        self.batch_size = 0
        self.rng: np.random.Generator = np.random.default_rng(0)

    # -------------------------------------------------------------- options
    @classmethod
    def _check_options(cls, given: dict[str, Any]) -> dict[str, Any]:
        unknown = sorted(set(given) - set(cls.defaults))
        if unknown:
            known = ", ".join(sorted(cls.defaults)) or "none"
            raise MtrlxError(f"agent {cls.name} has no option {unknown[0]!r} (its options: {known})")
        out = dict(cls.defaults)
        for k, v in given.items():
            check = cls.checks.get(k) or _default_check(k, cls.defaults[k])
            out[k] = check(k, v)
        return out

    def options(self) -> dict[str, Any]:
        """The options this agent runs with (defaults filled in), in a stable order."""
        return dict(self._options)

    def option(self, name: str) -> Any:
        return self._options[name]

    def records(self) -> dict[str, Any]:
        """Per-episode record columns of the batch just run (module docstring): name -> ``(B,)``
        array or one value for every episode of the batch. None here."""
        return {}

    # -------------------------------------------------------------- episode loop
    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        """Start a batch of ``batch_size`` episodes; ``rng`` is the batch's only source of randomness."""
        if batch_size < 1:
            raise MtrlxError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = int(batch_size)
        self.rng = rng

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        """``(B,)`` int64 actions for the current observations."""
        raise NotImplementedError


def take(batch: dict[str, Any], idx: np.ndarray) -> dict[str, Any]:
    """The rows ``idx`` of every per-episode array in an obs or info dict (other entries as they are)."""
    out: dict[str, Any] = {}
    for k, v in batch.items():
        out[k] = v[idx] if isinstance(v, np.ndarray) and v.ndim >= 1 else v
    return out


class PlanningAgent(Agent):
    """Replans every ``persist`` steps and acts epsilon-greedily on the current Q table every step.

    Subclasses implement ``plan(obs, info, idx) -> (len(idx), 4, H, W)`` float Q table ("higher is
    better") for the episodes ``idx`` (``obs`` and ``info`` are already restricted to them).
    ``self.t`` holds each episode's step count (0 before its first action).
    """

    defaults: ClassVar[dict[str, Any]] = {"epsilon": 0.1, "persist": 3}
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {"epsilon": probability, "persist": positive_int}
    #: Merge into ``defaults`` / ``checks`` to offer option ``persist_mode`` (the model agents do;
    #: an agent without it runs "plan").
    persist_option: ClassVar[dict[str, Any]] = {"persist_mode": "plan"}
    persist_check: ClassVar[dict[str, Callable[[str, Any], Any]]] = {"persist_mode": choice(*PERSIST_MODES)}

    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        H, W = self.world.shape
        self.t = np.zeros(batch_size, dtype=np.int64)
        self.table = np.zeros((batch_size, 4, H, W), dtype=np.float32)
        #: ``persist_mode="action"``: the action chosen at each episode's last replan.
        self.held = np.zeros(batch_size, dtype=np.int64)

    def horizon_reach(self) -> int | None:
        """Steps from the start to the farthest goal this agent knows of, from what it knows (a model
        agent: its model's hypotheses; never the variant files unless the agent is privileged), or
        None when it knows of no goal (then ``iters=auto`` plans as far as the open grid reaches,
        ``grid_reach``, and no warning is given)."""
        return None

    @property
    def iters(self) -> int:
        """Value-iteration sweeps this agent runs (option ``iters`` resolved; ``auto`` from
        ``horizon_reach``, once)."""
        if not hasattr(self, "_iters"):
            def reach() -> int:
                r = self.horizon_reach()
                return grid_reach(self.world.shape, self.world.start) if r is None else r

            self._iters = resolve_iters(self._options["iters"], reach)
        return self._iters

    def records(self) -> dict[str, Any]:
        """``sweeps_used``: the sweeps of every plan, where the agent has option ``iters`` (the same
        for every episode: ``auto`` resolves from the world, once)."""
        out = super().records()
        if "iters" in self._options:
            out["sweeps_used"] = self.iters
        return out

    def horizon_warning(self) -> str | None:
        """One line when a fixed ``iters`` cannot reach the goals the agent knows of (else None);
        ``evaluate`` prints it. Agents without option ``iters`` plan to convergence: None."""
        if "iters" not in self._options or self._options["iters"] == "auto":
            return None
        reach = self.horizon_reach()
        return None if reach is None else reach_warning(self.name, int(self._options["iters"]), self.world.name, reach)

    def replan_mask(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        """Which episodes replan before this step: every ``persist`` steps, starting at step 0."""
        return active & (self.t % self._options["persist"] == 0)

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        active = np.asarray(active, dtype=bool)
        idx = np.flatnonzero(self.replan_mask(obs, info, active))
        if idx.size:
            self.table[idx] = self.plan(take(obs, idx), take(info, idx), idx)
        if self._options.get("persist_mode", "plan") == "plan":
            actions = epsilon_greedy(q_at(self.table, obs["position"]), self._options["epsilon"], self.rng)
        else:
            if idx.size:
                q = q_at(self.table[idx], obs["position"][idx])
                self.held[idx] = epsilon_greedy(q, self._options["epsilon"], self.rng)
            actions = self.held.copy()
        self.t[active] += 1
        return actions
