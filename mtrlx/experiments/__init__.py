"""Experiments: an experiment's task graph (collect → train → evaluate → figures → report), its
stamps, the executors that run it and the progress display. ``mtrlx reproduce`` runs it."""

from __future__ import annotations

from .graph import episodes_csv_path, needs_models, plan, world_digest
from .progress import RichProgress, write_timings
from .runner import reproduce, write_provenance
from .spec import DEFAULT_AGENTS, DEFAULT_WORLDS, MODEL_AGENTS, ReproduceConfig
from .steps import STEPS
from .tasks import STAMP_SUFFIX, STEP_VERSIONS, Task, is_fresh, read_stamp, run_task, stamp_path

__all__ = [
    "DEFAULT_AGENTS", "DEFAULT_WORLDS", "MODEL_AGENTS", "STAMP_SUFFIX", "STEPS", "STEP_VERSIONS",
    "ReproduceConfig", "RichProgress", "Task", "episodes_csv_path", "is_fresh", "needs_models", "plan",
    "read_stamp", "reproduce", "run_task", "stamp_path", "world_digest", "write_provenance", "write_timings",
]
