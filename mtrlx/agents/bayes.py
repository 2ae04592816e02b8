"""The exact Bayes-optimal reference agent over the world's own variant files (``bayes``).

The planning is :class:`mtrlx.planning.belief.BeliefPlanner` (belief = subset of hypotheses consistent with
every seen cell; values over (position, subset) solved with the epsilon noise; see its module
docstring). ``bayes`` gives it the world's variant maps and weights as the hypotheses, so its expected
length is the floor for any agent under the same epsilon and view. Values are solved to convergence
once at construction; acting is a table look-up, so ``persist`` defaults to 1.

:class:`BeliefAgent` is the acting loop shared with ``mtrl-bayes``: it tracks each episode's belief
(seen colours and, where the view does not show the neighbours, bumps) and acts epsilon-greedily on
the planner's Q table of that belief. Subclasses supply the hypotheses (:meth:`BeliefAgent.hypotheses`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mtrlx.agents.base import Info, Obs, PlanningAgent, choice, non_negative, positive_int
from mtrlx.errors import MtrlxError
from mtrlx.planning.belief import DEFAULT_BUDGET, PLANNERS, make_belief_planner
from mtrlx.worlds.world import World


class BeliefAgent(PlanningAgent):
    """Acts on a :class:`BeliefPlanner` over :meth:`hypotheses`; tracks each episode's belief."""

    # planner: exact | approx | auto (exact where the reachable belief states fit, else the RTDP-Bel
    # search); budget: the search's most trials per decision and episode, which it stops short of where the
    # gap between its bounds at the root closes (unused by the exact planners); trials: its name before
    # (kept so that committed CSVs keep their column; a budget left at its default takes it)
    defaults: ClassVar[dict[str, Any]] = {
        **PlanningAgent.defaults, "persist": 1, "red_cost": 1000.0, "planner": "auto", "trials": DEFAULT_BUDGET,
        "budget": DEFAULT_BUDGET,
    }
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {
        **PlanningAgent.checks, "red_cost": non_negative, "planner": choice(*PLANNERS), "trials": positive_int,
        "budget": positive_int,
    }

    def __init__(
        self,
        world: World | str,
        *,
        runs: Path = Path("runs"),
        seed: int = 0,
        tol: float = 1e-7,
        max_sweeps: int = 20_000,
        **options: Any,
    ) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        self._tol, self._max_sweeps = tol, max_sweeps

    def hypotheses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cells (S, H, W), prior (S,))`` to plan over."""
        raise NotImplementedError

    def make_planner(self, cells: np.ndarray, prior: np.ndarray, origin: tuple[int, int]) -> Any:
        """The planner option ``planner`` picks (``mtrlx.planning.belief.select``)."""
        o = self._options
        budget = int(o["budget"]) if int(o["budget"]) != DEFAULT_BUDGET else int(o["trials"])
        return make_belief_planner(
            cells, prior, self.world.offsets, origin, planner=o["planner"], epsilon=float(o["epsilon"]),
            red_cost=float(o["red_cost"]), tol=self._tol, max_sweeps=self._max_sweeps, budget=budget,
        )

    def _init_planner(self) -> None:
        cells, prior = self.hypotheses()
        self.planner = self.make_planner(cells, prior, self.world.start)

    # -------------------------------------------------------------- queries
    @property
    def subsets(self) -> np.ndarray:
        return self.planner.subsets

    @property
    def sweeps(self) -> int:
        return int(getattr(self.planner, "sweeps", 0))

    @property
    def planner_used(self) -> str:
        """``exact`` or ``approx``: what ``planner=auto`` resolved to."""
        return str(self.planner.kind)

    def expected_steps(self) -> float:
        """Expected episode length from the start (ignoring the step limit), prior-weighted."""
        return self.planner.expected_steps()

    # -------------------------------------------------------------- acting
    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        self.belief = np.full(batch_size, self.planner.universe, dtype=np.int64)
        self._checked = np.zeros((batch_size, *self.world.shape), dtype=bool)  # seen cells already tested
        self._last_pos: np.ndarray | None = None
        self._last_action = np.zeros(batch_size, dtype=np.int64)
        # per episode: did the search plan any of its decisions (record planner_used)
        self.approx_used = np.full(batch_size, self.planner.kind == "approx")
        seq = getattr(rng.bit_generator, "seed_seq", None)
        if self.planner.kind == "approx" and isinstance(seq, np.random.SeedSequence):
            # the search's own stream, derived without drawing from rng (its draws per step stay 3)
            self.planner.rng = np.random.default_rng(seq.spawn(1)[0])

    def records(self) -> dict[str, Any]:
        """``planner_used`` per episode: ``approx`` where the search planned any of its decisions (a
        ``planner=auto`` too large for exact planning; ``mtrl-bayes``'s re-drawn planners count too)."""
        return {**super().records(), "planner_used": np.where(self.approx_used, "approx", "exact")}

    def replan_mask(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        # the search's table holds the current cell only: it decides again at every step
        return active if self.planner.kind == "approx" else super().replan_mask(obs, info, active)

    def update_belief(self, obs: Obs, pos: np.ndarray, active: np.ndarray) -> None:
        """Intersect each active episode's belief with what it sees now (and its last bump). Only the
        cells seen since the last step are tested (``BeliefModel.consistent_new``: the same belief);
        an episode whose seen map shrank (restarted) is tested afresh."""
        mask = np.asarray(obs["mask"]).astype(bool)
        self._checked &= ~(self._checked & ~mask).any(axis=(1, 2))[:, None, None]
        belief = self.belief & self.planner.consistent_new(obs["image"], mask, self._checked)
        self._checked[active] = mask[active]
        if self._last_pos is not None:
            # a bump (or not) is evidence too where the view does not show the neighbours
            belief &= self.planner.bump_consistent(self._last_pos, self._last_action, pos)
        self.belief = np.where(active, belief, self.belief)

    def act(self, obs: Obs, info: Info, active: np.ndarray) -> np.ndarray:
        pos = np.array(obs["position"], dtype=np.int64)  # a copy: the env may reuse its buffer
        active = np.asarray(active, dtype=bool)
        self.update_belief(obs, pos, active)
        self.before_acting(obs, pos, active)
        actions = super().act(obs, info, active)
        self._last_pos = pos
        self._last_action = actions
        return actions

    def before_acting(self, obs: Obs, pos: np.ndarray, active: np.ndarray) -> None:
        """Hook between the belief update and planning (``mtrl-bayes`` checks its model here)."""

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        pos = np.asarray(obs["position"], dtype=np.int64)
        if np.isinf(self.planner.values(self.belief[idx], pos)).any():
            raise MtrlxError(f"{self.name}: observation inconsistent with every hypothesis (wrong world?)")
        # higher is better for the shared epsilon-greedy
        return -self.planner.q_table(self.belief[idx], pos).astype(np.float32)


class BayesAgent(BeliefAgent):
    """Exact Bayes-optimal agent over the world's variant files, planned with the epsilon noise."""

    name: ClassVar[str] = "bayes"

    def __init__(self, world: World | str, **kwargs: Any) -> None:
        super().__init__(world, **kwargs)
        self._init_planner()  # load_world already refused more variants than mtrlx.limits allows

    def hypotheses(self) -> tuple[np.ndarray, np.ndarray]:
        w = self.world
        cells = np.stack([w.cells(v) for v in range(w.n_variants)]).astype(np.int64)  # (V, H, W), start as empty
        return cells, np.asarray(w.weights, dtype=np.float64)


__all__ = ["BayesAgent", "BeliefAgent"]
