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
    """Upscaled PNG of the given variants side by side with a grid, like the paper's world figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io_utils import atomic_path

    n = len(variants)
    H, W = world.shape
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), squeeze=False)
    for ax, v in zip(axes[0], variants):
        ax.imshow(PALETTE[world.variants[v]], interpolation="nearest")
        ax.set_xticks(np.arange(-0.5, W, 1), minor=True)
        ax.set_yticks(np.arange(-0.5, H, 1), minor=True)
        ax.grid(which="minor", color=(0.25, 0.25, 0.25), linewidth=0.3)
        ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)
        ax.set_title(f"{world.name}: {world.variant_names[v]}", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=max(72, scale * 6))
    plt.close(fig)


__all__ = ["CHARS", "draw_world_terminal", "world_figure"]
