"""mtrlx: multi-task RL with deep generative models on partially observed colour grid worlds."""

from __future__ import annotations

__version__ = "0.1.0"

from mtrlx.env import BatchedGridEnv, GridWorldEnv, register_envs  # noqa: E402
from mtrlx.errors import MtrlxError  # noqa: E402
from mtrlx.worlds.world import World, load_world  # noqa: E402

register_envs()

__all__ = ["BatchedGridEnv", "GridWorldEnv", "MtrlxError", "World", "load_world", "__version__"]
