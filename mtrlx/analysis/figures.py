"""Pictures: worlds in the terminal and as PNG (more figures live beside the code they show)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mtrlx.worlds.world import CHARS, PALETTE, World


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


#: Height in pixels of the strip under each panel that names its variant (when a panel is wide enough).
LABEL_HEIGHT = 14


def world_figure(world: World, variants: Sequence[int], path: Path, *, scale: int = 16, labels: bool = True) -> None:
    """Upscaled PNG of the given variants side by side: ``scale`` pixels per cell, thin grid lines,
    a 2-cell gap between variants (white marks the start, as in the paper's world figure), and under
    each panel its variant's name (``labels``; left out when a panel is narrower than the name)."""
    from PIL import Image, ImageDraw

    from mtrlx.io_utils import atomic_path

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
    body = np.concatenate(parts, axis=1)
    names = [f"{v}: {world.variant_names[v]}" for v in variants]
    # PIL's built-in font is about 6 px per character.
    if labels and all(6 * len(n) + 4 <= W * scale for n in names):
        strip = np.full((LABEL_HEIGHT, body.shape[1], 3), 255, dtype=np.uint8)
        im = Image.fromarray(np.concatenate([body, strip], axis=0), mode="RGB")
        draw = ImageDraw.Draw(im)
        for i, n in enumerate(names):
            draw.text((i * (W + 2) * scale + 2, H * scale + 1), n, fill=(0, 0, 0))
    else:
        im = Image.fromarray(body, mode="RGB")
    with atomic_path(path) as tmp:
        im.save(tmp, format="PNG")


__all__ = ["CHARS", "LABEL_HEIGHT", "draw_world_terminal", "world_figure"]
