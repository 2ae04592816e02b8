"""The experiment's settings: worlds, agents, seeds, episodes, model config, folders."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..errors import MtrlxError
from .tasks import STEP_VERSIONS

DEFAULT_WORLDS: tuple[str, ...] = ("bw-e", "bw-h")
DEFAULT_AGENTS: tuple[str, ...] = ("random", "oracle", "strl", "mtrl0", "mtrl-alpha", "mtrl-info", "bayes")
#: Agents that plan with the VAE + RBM of their seed (so their evaluation depends on training).
MODEL_AGENTS: frozenset[str] = frozenset({"mtrl0", "mtrl-alpha", "mtrl-info"})


@dataclass
class ReproduceConfig:
    """Everything ``reproduce`` needs; the CLI builds one from its options.

    Attributes:
        worlds: world names (or folders) to run.
        agents: agent names to evaluate; training is skipped when none of them needs the models.
        seeds: number of independent seeds (collect + train + evaluate each), ``seed .. seed+seeds-1``.
        seed: base seed offset.
        episodes: evaluation episodes per (world, agent, seed).
        collect_episodes: random episodes collected per seed; ``None`` uses the collector's default
            (``CollectConfig.episodes``, the same for every world; why it is not the paper's 400 is
            said there).
        vae_epochs: VAE training epochs; ``None`` uses ``VAEConfig``'s default.
        vae: other ``VAEConfig`` fields to override.
        rbm: ``RBMConfig`` fields to override.
        agent_options: per agent, options passed to its constructor (and recorded in its CSV).
        batch_size: evaluation episodes stepped together; ``None`` uses ``mtrlx evaluate``'s default,
            so that both give the same CSV for the same seed (it regroups the agents' random draws).
        workers: parallel processes (joblib, loky backend), one (world, seed) chain at a time each;
            0 means one per CPU core (at most one per chain). 1 runs everything in this process.
        threads: torch threads per process (default 1). The networks are tiny and the batches
            small, so extra threads mostly spin: on the 2-core box, with other jobs running, one
            Jacobian call took 0.71 s with 2 threads and 0.01 s with 1, and 5 VAE epochs 22 s
            against 0.4 s. Parallelism comes from ``workers``; one thread also keeps the trained
            weights independent of the number of workers.
        runs: folder of datasets and checkpoints.
        results: folder of episode CSVs, figures, tables and the report.
        figures: draw the figures.
        quick: marks a smoke run (see ``ReproduceConfig.quick_preset``); recorded in provenance.
        force: kinds of step to redo even when fresh (``"evaluate"``, ...; ``"all"`` for every
            step), e.g. after a change of an agent's code, which the stamps cannot see. Steps
            downstream of a redone one follow only if its output changed.
    """

    worlds: tuple[str, ...] = DEFAULT_WORLDS
    agents: tuple[str, ...] = DEFAULT_AGENTS
    seeds: int = 5
    seed: int = 0
    episodes: int = 500
    collect_episodes: int | None = None
    vae_epochs: int | None = None
    vae: dict[str, Any] = field(default_factory=dict)
    rbm: dict[str, Any] = field(default_factory=dict)
    agent_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    batch_size: int | None = None
    workers: int = 0
    threads: int = 1
    runs: Path = Path("runs")
    results: Path = Path("results")
    figures: bool = True
    quick: bool = False
    force: tuple[str, ...] = ()

    #: What ``--quick`` sets (before any option given explicitly): a smoke run of about a minute.
    QUICK = {"seeds": 1, "episodes": 10, "collect_episodes": 400, "vae_epochs": 30, "rbm": {"epochs": 20}}

    @classmethod
    def quick_preset(cls, **overrides: Any) -> ReproduceConfig:
        kw: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cls.QUICK.items()}
        kw["quick"] = True
        kw.update(overrides)
        return cls(**kw)

    def seed_list(self) -> list[int]:
        return [self.seed + i for i in range(self.seeds)]

    def validate(self) -> None:
        if self.seeds < 1:
            raise MtrlxError(f"--seeds must be >= 1, got {self.seeds}")
        if self.episodes < 1:
            raise MtrlxError(f"--episodes must be >= 1, got {self.episodes}")
        if self.threads < 1:
            raise MtrlxError(f"--threads must be >= 1, got {self.threads}")
        if self.workers < 0:
            raise MtrlxError(f"--workers must be >= 0 (0: one per CPU core), got {self.workers}")
        if self.collect_episodes is not None and self.collect_episodes < 1:
            raise MtrlxError(f"collect episodes must be >= 1, got {self.collect_episodes}")
        if not self.worlds:
            raise MtrlxError("no worlds given")
        if not self.agents:
            raise MtrlxError("no agents given")
        bad = sorted(set(self.force) - set(STEP_VERSIONS) - {"all"})
        if bad:
            raise MtrlxError(f"unknown step {', '.join(bad)} to force (steps: {', '.join(STEP_VERSIONS)}, all)")
        for name, items in (("world", self.worlds), ("agent", self.agents)):
            dup = sorted({x for x in items if list(items).count(x) > 1})
            if dup:
                raise MtrlxError(f"{name} given twice: {', '.join(dup)}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["runs"], d["results"] = str(self.runs), str(self.results)
        d["worlds"], d["agents"], d["force"] = list(self.worlds), list(self.agents), list(self.force)
        return d


