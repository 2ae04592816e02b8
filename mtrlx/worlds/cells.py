"""Cell codes, the palette and the conversions between codes and colours.

Arrays are row-major ``(row, col)``; colour images are ``(..., 3, H, W)`` floats in [0, 1].
"""

from __future__ import annotations

import numpy as np

# Cell codes. The order is part of the file format of collected datasets: do not reorder.
EMPTY, START, WALL, RED, BLUE, GREEN, YELLOW, CYAN, MAGENTA = range(9)
CELL_NAMES = ("empty", "start", "wall", "red", "blue", "green", "yellow", "cyan", "magenta")
CHARS = ".S#RBGYCM"
PALETTE = np.array(
    [
        [0, 0, 0],
        [255, 255, 255],
        [128, 128, 128],
        [255, 0, 0],
        [0, 0, 255],
        [0, 255, 0],
        [255, 255, 0],
        [0, 255, 255],
        [255, 0, 255],
    ],
    dtype=np.uint8,
)
#: Palette as floats in [0, 1], the scale of observations.
PALETTE_F = PALETTE.astype(np.float32) / 255.0
MARKERS = (GREEN, YELLOW, CYAN, MAGENTA)

_CHAR_TO_CODE = np.full(256, -1, dtype=np.int16)
for _code, _ch in enumerate(CHARS):
    _CHAR_TO_CODE[ord(_ch)] = _code
_RGB_KEY = {int(r) << 16 | int(g) << 8 | int(b): code for code, (r, g, b) in enumerate(PALETTE)}


def cells_to_rgb(cells: np.ndarray) -> np.ndarray:
    """Cell codes ``(..., H, W)`` to float32 colours ``(..., 3, H, W)``."""
    rgb = PALETTE_F[np.asarray(cells, dtype=np.int64)]  # (..., H, W, 3)
    return np.moveaxis(rgb, -1, -3).copy()


def rgb_to_cells(rgb: np.ndarray) -> np.ndarray:
    """Nearest palette colour of every cell: float ``(..., 3, H, W)`` in [0, 1] to codes ``(..., H, W)``.

    Start (white) is included in the palette; callers that plan treat it as empty.
    """
    x = np.moveaxis(np.asarray(rgb, dtype=np.float32), -3, -1)  # (..., H, W, 3)
    d = ((x[..., None, :] - PALETTE_F) ** 2).sum(-1)  # (..., H, W, 9)
    return d.argmin(-1).astype(np.int8)
