"""Observations for learned policies: the batched env's dict observation turned into a flat vector.

Two layouts, both computed from ``image (B, 3, H, W)``, ``mask (B, H, W)`` and ``position (B, 2)``
alone (what any agent sees), so training (``vecenv``) and evaluation (``agents``) read the same:

* ``compact`` (default): a one-hot ``crop x crop`` window of the *seen* map centred on the agent
  (categories: unseen, then the cell codes empty .. magenta; cells off the grid read as walls),
  the agent's row and column one-hot, and one flag per cell code "seen anywhere this episode" (the
  memory of a marker once it has left the window). ``crop**2 * 10 + H + W + 10`` floats; an MLP on
  it is cheap enough for 256 episodes per step on 2 cores.
* ``full``: the whole seen map one-hot (``H * W * 10``) plus the position one-hot: Markov, but ~9x
  larger on 28 x 28 worlds and slower to train.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.worlds.cells import PALETTE_F, START, WALL

#: The exploration bonuses of ``GridVecEnv`` (``--bonus``); here, not in ``vecenv``, so that the
#: policy's config can be checked without stable-baselines3 (the ``rl`` extra) installed.
BONUSES = ("none", "count", "count-map")

N_CATS = 10  # 0 unseen, 1 + cell code (empty .. magenta)
LAYOUTS = ("compact", "full")

# Palette colours have channels in {0, 0.5, 1}: a base-3 index per colour gives an exact lookup.
_LUT = np.zeros(27, dtype=np.int64)
for _code, _rgb in enumerate(PALETTE_F):
    if _code != START:  # the env shows the start cell as empty
        _LUT[int(np.rint(_rgb[0] * 2)) * 9 + int(np.rint(_rgb[1] * 2)) * 3 + int(np.rint(_rgb[2] * 2))] = _code + 1


@dataclass(frozen=True)
class FeatureSpec:
    height: int
    width: int
    layout: str = "compact"
    crop: int = 9

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise MtrlxError(f"observation layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if self.crop < 1 or self.crop % 2 == 0:
            raise MtrlxError(f"crop must be a positive odd number, got {self.crop}")

    @property
    def size(self) -> int:
        pos = self.height + self.width
        if self.layout == "full":
            return self.height * self.width * N_CATS + pos
        return self.crop * self.crop * N_CATS + pos + N_CATS


def seen_categories(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(B, H, W)`` int64: 0 unseen, else 1 + the cell code read back from the colour."""
    x = np.asarray(image, dtype=np.float32)
    # channels are 0, 1 or 128/255: 2x rounds to 0, 1, 2; one float sum then one rounding
    cats = _LUT[(x[:, 0] * 18 + x[:, 1] * 6 + x[:, 2] * 2 + 0.5).astype(np.int64)]
    return np.where(np.asarray(mask) > 0, cats, 0)


def featurize(obs: dict[str, np.ndarray], spec: FeatureSpec) -> np.ndarray:
    """``(B, spec.size)`` float32 features of a batched observation."""
    return featurize_categories(seen_categories(obs["image"], obs["mask"]), obs["position"], spec)


def featurize_categories(cats: np.ndarray, position: np.ndarray, spec: FeatureSpec) -> np.ndarray:
    """``featurize`` from the seen categories ``(B, H, W)`` (as ``seen_categories`` gives them)."""
    B, H, W = cats.shape
    pos = np.asarray(position, dtype=np.int64)
    if (H, W) != (spec.height, spec.width):
        raise MtrlxError(f"policy was made for {spec.height}x{spec.width} worlds, got {H}x{W}")
    eye = np.eye(N_CATS, dtype=np.float32)
    rows = np.zeros((B, H), dtype=np.float32)
    cols = np.zeros((B, W), dtype=np.float32)
    b = np.arange(B)
    rows[b, pos[:, 0]] = 1.0
    cols[b, pos[:, 1]] = 1.0
    if spec.layout == "full":
        return np.concatenate([eye[cats].reshape(B, -1), rows, cols], axis=1)
    r = spec.crop // 2
    padded = np.pad(cats, ((0, 0), (r, r), (r, r)), constant_values=WALL + 1)
    off = np.arange(spec.crop)
    rr = (pos[:, 0, None] + off)[:, :, None]  # padded coordinates of the window's cells
    cc = (pos[:, 1, None] + off)[:, None, :]
    window = padded[b[:, None, None], rr, cc]  # (B, crop, crop)
    # One count per (episode, category): a bincount is ~5x cheaper than scattering B * H * W ones.
    counts = np.bincount((cats.reshape(B, -1) + (b * N_CATS)[:, None]).ravel(), minlength=B * N_CATS)
    present = (counts.reshape(B, N_CATS) > 0).astype(np.float32)
    present[:, 0] = 0.0  # "unseen" carries no memory
    return np.concatenate([eye[window].reshape(B, -1), rows, cols, present], axis=1)
