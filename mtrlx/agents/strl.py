"""The paper's single-task baseline (STRL): value iteration on the visible map only.

Seen cells are planned with their observed colours (red -1 terminal, blue +1 terminal, grey wall);
every unseen cell is an empty cell carrying the pseudo-reward ``eps_n = eps0 * kappa**n`` at step n
(paper: eps0 = 0.3, kappa = 0.9), which is what makes the agent explore at all.

How an unseen cell pays (option ``pseudo``), a choice the paper leaves open:

* ``"terminal"`` (default): entering an unseen cell ends the planner's episode with reward eps_n
  ("reach the frontier"). That is what an unseen cell really pays: once entered it is seen and its
  pseudo-reward is gone. The agent heads for the nearest frontier and prefers a seen blue goal once
  ``gamma**d`` of the goal beats ``eps_n``, which is the behaviour the paper describes (a weak,
  annealed push to explore that still times out often).
* ``"reward"``: an ordinary non-terminal reward collected on entering. The planner then believes it
  can collect eps_n on every step inside unseen territory (V about eps_n / (1 - gamma), 6 at step 0),
  so the agent ignores a seen blue goal until eps_n has decayed below about (1 - gamma), ~17 steps.

Measured side by side (500 episodes, seed 0, epsilon 0.1, tau 3; ``mtrlx evaluate --agent strl --world W
[--option pseudo=reward]``): "terminal" gives mean final reward 0.436 / 0.428 and length 141 / 137 on
BW-E / BW-H (success 0.58, failure 0.15, timeout 0.27); "reward" gives 0.464 / 0.438 and 141 / 138.
The paper reports 0.21 / 0.23 and 184, the throw-away prototype 0.36 / 145. "terminal" is the
default because it is the faithful model of a one-off payment; the two differ little in practice.
Where the rest of the gap may come from: the failures are almost all stale plans (tau = 3 walks into a
red cell that was an unseen frontier at the last replan; ``--persist 1`` gives failure 0.008), and the
result is sensitive to how tiny values are compared: eps_n is ~1e-6 by step 120, and treating Q
values within 1e-6 *absolute* as ties (an earlier version of ``planning.greedy``) made late STRL a
random walk and gave 0.21 / 0.22 and 157 steps, close to the paper's rewards. Ties are now relative
(exact up to float32 rounding), so the annealed pseudo-reward keeps steering to the frontier.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from mtrlx.agents.base import Info, Obs, PlanningAgent, choice, iters_option, non_negative, probability
from mtrlx.planning.valueiter import GAMMA, ITERS, aggregate_q, mdp_from_cells, with_bonus
from mtrlx.worlds.world import EMPTY, rgb_to_cells


class STRLAgent(PlanningAgent):
    """Paper's STRL baseline: value iteration on the visible map, annealed pseudo-reward on unseen cells."""

    name: ClassVar[str] = "strl"
    defaults: ClassVar[dict[str, Any]] = {
        **PlanningAgent.defaults,
        "eps0": 0.3,
        "kappa": 0.9,
        "pseudo": "terminal",
        "iters": ITERS,  # value-iteration sweeps (the paper's 40 reach ~40 cells; auto: from the world)
    }
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {
        **PlanningAgent.checks,
        "eps0": non_negative,
        "kappa": probability,
        "pseudo": choice("terminal", "reward"),
        "iters": iters_option,
    }

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        seen = obs["mask"].astype(bool)  # (n, H, W)
        cells = np.where(seen, rgb_to_cells(obs["image"]), EMPTY)
        eps_n = self._options["eps0"] * self._options["kappa"] ** self.t[idx].astype(np.float64)
        bonus = np.broadcast_to(eps_n[:, None, None].astype(np.float32), seen.shape)
        mdp = with_bonus(
            mdp_from_cells(cells), bonus, combine="max", terminal=self._options["pseudo"] == "terminal", where=~seen
        )
        return aggregate_q(*mdp, gamma=GAMMA, iters=self.iters)
