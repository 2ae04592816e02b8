"""Experiments: experiment files, their task graph (collect → train → evaluate → figures → report, or
the sweep's table and ablation figures), stamps, the executors that run it and the progress display.
``mtrlx reproduce`` and ``mtrlx sweep`` run it (see ARCHITECTURE.md for each module's contract)."""

from __future__ import annotations

from mtrlx.experiments.agents import AgentSpec
from mtrlx.experiments.graph import episodes_csv_path, needs_models, plan, world_digest
from mtrlx.experiments.progress import RichProgress, write_timings
from mtrlx.experiments.runner import reproduce, run, sweep, write_provenance
from mtrlx.experiments.spec import (
    DEFAULT_AGENTS,
    DEFAULT_WORLDS,
    MODEL_AGENTS,
    STEP_VERSIONS,
    Experiment,
    ReproduceConfig,
    load_experiment,
)
from mtrlx.experiments.steps import STEPS
from mtrlx.experiments.tasks import STAMP_SUFFIX, Task, is_fresh, read_stamp, stamp_path

__all__ = [
    "DEFAULT_AGENTS", "DEFAULT_WORLDS", "MODEL_AGENTS", "STAMP_SUFFIX", "STEPS", "STEP_VERSIONS", "AgentSpec",
    "Experiment", "ReproduceConfig", "RichProgress", "Task", "episodes_csv_path", "is_fresh", "load_experiment",
    "needs_models", "plan", "read_stamp", "reproduce", "run", "stamp_path", "sweep", "world_digest",
    "write_provenance", "write_timings",
]
