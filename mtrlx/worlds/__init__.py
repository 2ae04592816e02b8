"""Worlds: the cell model, world files, generated families and what an agent can see.

- :mod:`mtrlx.worlds.cells`: cell codes and the palette;
- :mod:`mtrlx.worlds.files`: reading ASCII and PNG variant files and ``world.toml``;
- :mod:`mtrlx.worlds.world`: the :class:`~mtrlx.worlds.world.World` (variants, weights, start, view);
- :mod:`mtrlx.worlds.generate`: generated task families (size, variants, marker placement);
- :mod:`mtrlx.worlds.visibility`: reachable and visible cells, vectorised;
- :mod:`mtrlx.worlds.blocks`: connected blocks of cells (goals, markers).

May import only the shared modules (:mod:`mtrlx.errors`, :mod:`mtrlx.limits`, :mod:`mtrlx.io_utils`).
"""

from __future__ import annotations

from mtrlx.worlds.world import World, load_world

__all__ = ["World", "load_world"]
