"""Pictures: worlds in the terminal and as PNG (more figures live beside the code they show)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .world import CHARS, PALETTE, World


def draw_world_terminal(cells: np.ndarray) -> str:
    """Rich markup drawing each cell as two coloured blocks (one terminal row per grid row)."""
    lines = []
    for row in np.asarray(cells):
        parts = []
        for c in row:
            r, g, b = (int(v) for v in PALETTE[int(c)])
            parts.append(f"[on rgb({r},{g},{b})]  [/]")
        lines.append("".join(parts))
    return "\n".join(lines)


def world_figure(world: World, variants: Sequence[int], path: Path, *, scale: int = 16) -> None:
    """Upscaled PNG of the given variants side by side: ``scale`` pixels per cell, thin grid lines,
    a 2-cell gap between variants (white marks the start, as in the paper's world figure)."""
    from PIL import Image

    from .io_utils import atomic_path

    if scale < 1:
        raise ValueError("scale must be >= 1")
    H, W = world.shape
    panels = []
    for v in variants:
        img = np.repeat(np.repeat(PALETTE[world.variants[v]], scale, axis=0), scale, axis=1)
        if scale >= 4:  # grid lines only where a cell is big enough to keep its colour readable
            img[::scale, :, :] = 64
            img[:, ::scale, :] = 64
        panels.append(img)
    gap = np.full((H * scale, 2 * scale, 3), 255, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for i, pnl in enumerate(panels):
        if i:
            parts.append(gap)
        parts.append(pnl)
    with atomic_path(path) as tmp:
        Image.fromarray(np.concatenate(parts, axis=1), mode="RGB").save(tmp, format="PNG")


__all__ = ["CHARS", "draw_world_terminal", "world_figure"]
