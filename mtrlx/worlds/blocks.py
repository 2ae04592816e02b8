"""Connected blocks of cells: the goal and marker regions of a world, as 4-connected labels."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

_CROSS = ndimage.generate_binary_structure(2, 1)


def label_blocks(mask: np.ndarray) -> np.ndarray:
    """4-connected component labels of a bool ``(H, W)`` mask (0 = background), numbered 1, 2, ... in
    the row-major order of each block's first cell."""
    lab, _ = ndimage.label(np.asarray(mask, dtype=bool), structure=_CROSS)
    return lab.astype(np.int64)


__all__ = ["label_blocks"]
