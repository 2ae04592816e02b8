"""mtrlx plugin demo: world ``demo-cross``, agent ``demo-frontier``, model ``demo-templates``.

``pyproject.toml`` declares one entry point in group ``mtrlx.plugins``; mtrlx calls
:func:`register` with its registries the first time a name is not found among the built-ins or a
listing is asked for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

WORLD_DIR = Path(__file__).resolve().parent / "worlds" / "demo-cross"


def world_folder() -> Path:
    """A world factory may return a folder of variant files (or a ``mtrlx.worlds.world.World``)."""
    return WORLD_DIR


def register(registries: Any) -> None:
    from .agent import FrontierAgent
    from .templates import PLUGIN

    registries.worlds.add("demo-cross", world_folder)
    registries.agents.add("demo-frontier", FrontierAgent)
    registries.models.add(PLUGIN.name, PLUGIN)
