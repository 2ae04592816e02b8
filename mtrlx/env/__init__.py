"""The environment: the paper's partially observed colour grid world.

- :mod:`mtrlx.env.batched`: :class:`BatchedGridEnv`, B episodes stepped at once in numpy (the
  collectors, agents' evaluation and learned baselines run on it);
- :mod:`mtrlx.env.single`: :class:`GridWorldEnv`, one episode behind Gymnasium's ``Env`` API;
- :mod:`mtrlx.env.vector`: :class:`~mtrlx.env.vector.GridVectorEnv`, the batched core behind
  Gymnasium's ``VectorEnv`` API (``gym.make_vec(id, num_envs=256, vectorization_mode="vector_entry_point")``).

Gymnasium ids (registered when :mod:`mtrlx` is imported): ``mtrlx/BW-E-v0``, ``mtrlx/BW-H-v0`` and
``mtrlx/World-v0`` (``world=`` a name or a folder). May import the shared modules and
:mod:`mtrlx.worlds` only.
"""

from __future__ import annotations

import gymnasium as gym

from mtrlx.env.batched import (
    ACTION_NAMES,
    BUMP_REWARD,
    MOVES,
    BatchedGridEnv,
    render_cells,
    resolve_world,
    window_tables,
)
from mtrlx.env.single import GridWorldEnv

#: ``gym.make_vec(id, num_envs)`` builds the batched core behind the VectorEnv API (lazily imported).
VECTOR = "mtrlx.env.vector:GridVectorEnv"


def register_envs() -> None:
    """Register the gymnasium ids documented in README (idempotent)."""
    for env_id, world in (("mtrlx/BW-E-v0", "bw-e"), ("mtrlx/BW-H-v0", "bw-h")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="mtrlx.env:GridWorldEnv", vector_entry_point=VECTOR,
                         kwargs={"world": world})
    if "mtrlx/World-v0" not in gym.registry:
        gym.register(id="mtrlx/World-v0", entry_point="mtrlx.env:GridWorldEnv", vector_entry_point=VECTOR)


__all__ = [
    "ACTION_NAMES", "BUMP_REWARD", "MOVES", "BatchedGridEnv", "GridWorldEnv", "register_envs", "render_cells",
    "resolve_world", "window_tables",
]
