"""The paper's model-based agents: ``mtrl0`` (no bonus) and ``mtrl-alpha`` (Jacobian bonus).

Every ``persist`` (tau) steps each running episode draws K maps from the trained VAE + RBM posterior
given its seen map (Algorithm 1), keeps its seen cells at their observed colour in every sample
(README 'Differences from the paper'), deduces an MDP per sample by nearest palette colour, runs value iteration on all K x n maps
at once (gamma 0.95, 40 sweeps) and keeps the K-averaged Q table; at every step it acts
epsilon-greedily on that table at its current position (:class:`~mtrlx.agents.base.PlanningAgent`).

``mtrl-alpha`` adds ``B(s) = alpha * tanh(eps + ||dz/dx_s||)`` from one batched autograd pass
through the encoder (the sampler's ``jacobian_norm``), recomputed at every replan and folded into
every sample's reward as ``max(R, B)`` (default) or ``R + B`` on the unseen cells (default) or on all.

Option ``model`` names the generative model (a ``mtrlx.models.plugin.ModelPlugin`` from the
``models`` registry; default the built-in ``vae-rbm``, whose posterior comes from
``runs/<world>/*_seed<k>.pt``; ``seed`` names the trained models); option ``posterior`` picks how
the built-in posterior is computed (``mtrlx.models.sampler``; ignored by a model with one posterior):

- ``"alg1"`` (default of ``mtrl0`` and ``mtrl-alpha``): the paper's Algorithm 1 as written, encoder
  mean -> ``h ~ p(h | z)`` -> MAP ``z`` -> decode, with the VAE as ``train-vae`` made it;
- ``"likelihood"`` (the project's; default of ``mtrl-info``): Bayes' rule over the decoded maps of
  the RBM's hidden states, with the decoder ``train-rbm`` tuned to them;
- ``"exact"``: :class:`~mtrlx.models.exact.ExactPosteriorSampler`, the exact posterior over the
  world's own variant files: a diagnostic of "the same agent with a perfect model" (it reads the
  variant files, as ``bayes`` does), never a default.

The Jacobian bonus is of the encoder, which is the same under both model posteriors (tuning changes
the decoder only).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np

from mtrlx.agents.base import Info, Obs, PlanningAgent, choice, iters_option, non_negative, positive_int
from mtrlx.agents.bonus import (
    BONUS_CELLS,
    BONUS_GOALS,
    BONUS_MODES,
    JACOBIAN_EPS,
    bonus_mdp,
    jacobian_bonus,
    maps_to_cells,
    overlay_seen,
)
from mtrlx.models.exact import ExactPosteriorSampler
from mtrlx.planning.distinct import distinct_per_row
from mtrlx.planning.horizon import goal_reach
from mtrlx.planning.valueiter import GAMMA, ITERS, MDP, aggregate_q, mdp_from_cells
from mtrlx.worlds.world import World


class Sampler(Protocol):
    """What the agents need of ``mtrlx.models.sampler.PosteriorSampler`` (numpy in, numpy out)."""

    def encode(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray: ...

    def hidden_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray: ...

    def sample(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray: ...

    def jacobian_norm(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray: ...


#: Values of the model agents' ``posterior`` option (fixed names other code relies on).
POSTERIOR_OPTIONS: tuple[str, ...] = ("alg1", "likelihood", "vae", "exact")


def load_sampler(world: World, runs: Path, seed: int, posterior: str, model: str = "vae-rbm") -> Sampler:
    """The trained posterior of model ``model`` (a ``mtrlx.models.plugin.ModelPlugin``; the built-in
    ``vae-rbm`` reads ``runs/<world>/*_seed<k>.pt`` with ``posterior`` ``"alg1"`` or
    ``"likelihood"``) or, for ``posterior="exact"``, the test double (whatever the model)."""
    if posterior == "exact":
        return ExactPosteriorSampler(world)
    from mtrlx.models.plugin import load_model  # torch is imported only by agents that need it

    return load_model(model, world, runs, seed, posterior)  # type: ignore[return-value]


def check_capabilities(agent: str, sampler: object, model: str, needs: tuple[str, ...]) -> None:
    """One line naming agent, model and capability when the loaded model lacks one the agent needs."""
    from mtrlx.models.plugin import require

    for cap in needs:
        require(sampler, cap, agent=agent, model=model)


#: Prior draws that stand in for a model's hypotheses where it offers none (``known_maps``).
PRIOR_DRAWS = 64


def known_maps(sampler: Any, shape: tuple[int, int]) -> np.ndarray:
    """``(S, H, W)`` cell maps a model knows: its hypotheses (the decoded maps of its hidden states)
    where it offers them, else ``PRIOR_DRAWS`` draws of its posterior given nothing seen, from a
    fixed generator so that no episode's random stream is touched."""
    hyp = getattr(sampler, "hypotheses", None)
    if callable(hyp):
        return np.asarray(hyp()[0])
    H, W = shape
    draws = sampler.sample(np.zeros((1, 3, H, W), np.float32), np.zeros((1, H, W), np.int8), PRIOR_DRAWS,
                           np.random.default_rng(0))
    return maps_to_cells(np.asarray(draws))[0]


class MTRL0Agent(PlanningAgent):
    """Paper's MTRL-0: value iteration over K maps sampled from the VAE + RBM posterior, no bonus."""

    name: ClassVar[str] = "mtrl0"
    # iters: value-iteration sweeps (the paper's 40 reach ~40 cells: evaluate warns where the goals lie
    # farther; iters=auto takes them from the world)
    defaults: ClassVar[dict[str, Any]] = {
        **PlanningAgent.defaults, **PlanningAgent.persist_option, "samples": 10, "posterior": "alg1", "iters": ITERS,
        "model": "vae-rbm",
    }
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {
        **PlanningAgent.checks,
        **PlanningAgent.persist_check,
        "samples": positive_int,
        "iters": iters_option,
        "posterior": choice(*POSTERIOR_OPTIONS),
        "model": lambda n, v: str(v),  # checked against the registry when it is loaded
    }
    #: Model capabilities (``mtrlx.models.plugin.CAPABILITIES``) this agent needs of its sampler.
    needs: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        world: World | str,
        *,
        runs: Path = Path("runs"),
        seed: int = 0,
        sampler: Sampler | None = None,
        **options: Any,
    ) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        # An injected sampler (tests, figures) wins over loading one; loading here makes a missing
        # model a one-line DataError before any episode runs.
        o = self._options
        self.sampler: Sampler = sampler or load_sampler(self.world, self.runs, self.seed, o["posterior"], o["model"])
        check_capabilities(self.name, self.sampler, o["model"] if sampler is None else "(injected)",
                           self.capabilities_needed())
        #: Set by render_episode: keep the last plan's sample mean and bonus per episode.
        self.record_trace = False
        self.trace: dict[str, np.ndarray] = {}

    def capabilities_needed(self) -> tuple[str, ...]:
        """The model capabilities this agent needs with its options (``needs`` by default)."""
        return self.needs

    def horizon_reach(self) -> int | None:
        """``goal_reach`` over the maps the model knows (``known_maps``), never the variant files:
        with a right model they are the variants' maps, so ``iters=auto`` is what it was."""
        return goal_reach(known_maps(self.sampler, self.world.shape), self.world.start)

    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        H, W = self.world.shape
        if self.record_trace:
            self.trace = {
                "mean": np.zeros((batch_size, 3, H, W), dtype=np.float32),
                "bonus": np.zeros((batch_size, H, W), dtype=np.float32),
                "replanned": np.zeros(batch_size, dtype=bool),
            }

    # -------------------------------------------------------------- planning
    def sample_maps(self, obs: Obs) -> np.ndarray:
        """``(n, K, 3, H, W)`` posterior samples with every seen cell at its observed colour."""
        s = self.sampler.sample(obs["image"], obs["mask"], self._options["samples"], self.rng)
        return overlay_seen(s, obs["image"], obs["mask"])

    def bonus(self, obs: Obs, maps: np.ndarray, mdp: MDP) -> tuple[MDP, np.ndarray | None]:
        """Hook: the maps with the agent's bonus folded in, and the ``(n, H, W)`` bonus (None: none).

        ``maps (n, D, 3, H, W)`` are each episode's *distinct* samples (D <= K), ``mdp`` theirs."""
        return mdp, None

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        maps = self.sample_maps(obs)
        # The K samples of an episode repeat (at most 2^n_hidden distinct maps): convert, shape and
        # plan each distinct one once; aggregate_q's mean over ``slots`` is bit-identical to the
        # mean over all K (planning.aggregate_q_naive).
        kept, slots = distinct_per_row(maps)
        few = maps[np.arange(maps.shape[0])[:, None], kept]  # (n, D, 3, H, W)
        mdp = mdp_from_cells(maps_to_cells(few))  # (n, D, H, W) each; start/markers are reward 0
        mdp, b = self.bonus(obs, few, mdp)
        if self.record_trace:
            self._record(idx, maps.mean(axis=1), b)
        return aggregate_q(*mdp, gamma=GAMMA, iters=self.iters, slots=slots)

    def _record(self, idx: np.ndarray, mean: np.ndarray, bonus: np.ndarray | None) -> None:
        self.trace["replanned"][:] = False
        self.trace["replanned"][idx] = True
        self.trace["mean"][idx] = mean
        self.trace["bonus"][idx] = 0.0 if bonus is None else bonus


class MTRLAlphaAgent(MTRL0Agent):
    """Paper's MTRL-alpha: MTRL-0 plus the Jacobian bonus alpha * tanh(eps + ||dz/dx_s||)."""

    name: ClassVar[str] = "mtrl-alpha"
    #: alpha's default is the choice of the sweep in results/sweep_alpha.md (benchmarks/alpha_sweep.py
    #: with the default posterior alg1, models of seeds 5-7, held out from the reproduction's seeds
    #: 0-4; rule: highest mean success over the worlds, ties within 0.005 by the shortest length): 0.1.
    #: (Under the earlier likelihood default the same rule chose 0.03.) Larger alphas make episodes
    #: longer on both worlds (bonus-driven wandering).
    defaults: ClassVar[dict[str, Any]] = {
        **MTRL0Agent.defaults,
        "alpha": 0.1,
        "bonus_mode": "max",
        "bonus_cells": "unseen",
        "bonus_goals": "bonus",
    }
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {
        **MTRL0Agent.checks,
        "alpha": non_negative,
        "bonus_mode": choice(*BONUS_MODES),
        "bonus_cells": choice(*BONUS_CELLS),
        "bonus_goals": choice(*BONUS_GOALS),
    }
    needs: ClassVar[tuple[str, ...]] = ("jacobian",)

    def jacobian_bonus(self, obs: Obs) -> np.ndarray:
        """``(n, H, W)`` bonus of the current observations (one batched autograd pass)."""
        j = self.sampler.jacobian_norm(obs["image"], obs["mask"])
        return jacobian_bonus(j, self._options["alpha"], JACOBIAN_EPS)

    def bonus(self, obs: Obs, maps: np.ndarray, mdp: MDP) -> tuple[MDP, np.ndarray | None]:
        b = self.jacobian_bonus(obs)
        seen = obs["mask"].astype(bool)
        shaped = bonus_mdp(
            mdp, b[:, None], seen[:, None], mode=self._options["bonus_mode"], cells=self._options["bonus_cells"],
            goals=self._options["bonus_goals"],
        )
        # Report the bonus where it is applied (figures show what the planner was paid).
        return shaped, (np.where(seen, 0.0, b).astype(np.float32) if self._options["bonus_cells"] == "unseen" else b)


__all__ = ["POSTERIOR_OPTIONS", "MTRL0Agent", "MTRLAlphaAgent", "Sampler", "check_capabilities", "load_sampler"]
