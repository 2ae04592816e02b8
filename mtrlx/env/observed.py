"""What a walker may know of the grid: its observations and its own moves, never the variant.

The env knows each episode's variant and its walls (``BatchedGridEnv.valid_actions`` reads them); a
collector or agent that learns must not. ``KnownMoves`` keeps, per episode, the cells known to block
a move: seen walls (a seen cell shows its true colour) and cells a move has bumped into (a bump is
the walker's own evidence: its position did not change). Its ``valid_actions`` are the moves that
stay on the grid and do not enter a known wall. With the default view (and any view of side >= 3)
the four neighbours are always seen, so they equal the env's true valid actions and nothing bumps;
with a view of side 1 a neighbour may be unseen, and a move into it is allowed until it bumps.

``seen_codes`` reads the palette codes of the seen cells back from the observed image (exact palette
colours; -1 where unseen).
"""

from __future__ import annotations

import numpy as np

from mtrlx.env.batched import MOVES
from mtrlx.worlds.cells import PALETTE, WALL

#: Palette colours as 24-bit keys, sorted, and the code of each (for ``seen_codes``).
_KEYS = (PALETTE[:, 0].astype(np.int64) << 16) | (PALETTE[:, 1].astype(np.int64) << 8) | PALETTE[:, 2]
_ORDER = np.argsort(_KEYS)
_WALL_R = np.float32(PALETTE[WALL, 0] / 255.0)  # grey's red channel: no other palette colour has it


def codes_at(image: np.ndarray, b: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Palette codes of the observed cells ``(b, r, c)`` (episode, row, column index arrays) of
    ``image (B, 3, H, W)``: ``seen_codes`` for a few cells, without decoding the whole batch."""
    rgb = np.round(np.asarray(image, dtype=np.float32)[b, :, r, c] * 255).astype(np.int64)  # (n, 3)
    key = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    return _ORDER[np.clip(np.searchsorted(_KEYS[_ORDER], key), 0, len(_KEYS) - 1)].astype(np.int8)


def seen_codes(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(B, H, W)`` int8 palette codes of the seen cells of observations ``image (B, 3, H, W)`` (floats
    in [0, 1], exact palette colours) and ``mask (B, H, W)``; -1 where unseen."""
    rgb = np.round(np.asarray(image, dtype=np.float32) * 255).astype(np.int64)
    key = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    code = _ORDER[np.clip(np.searchsorted(_KEYS[_ORDER], key), 0, len(_KEYS) - 1)].astype(np.int8)
    return np.where(np.asarray(mask) > 0, code, np.int8(-1))


class KnownMoves:
    """Per episode of a batch, the cells known to block a move (module docstring)."""

    def __init__(self, batch_size: int, shape: tuple[int, int]) -> None:
        self.height, self.width = shape
        self.bumped = np.zeros((batch_size, *shape), dtype=bool)
        self._rows = np.arange(batch_size)

    def _targets(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(pos)[:, None, :] + MOVES[None]  # (B, 4, 2)
        inside = (t[..., 0] >= 0) & (t[..., 0] < self.height) & (t[..., 1] >= 0) & (t[..., 1] < self.width)
        return inside, np.clip(t[..., 0], 0, self.height - 1), np.clip(t[..., 1], 0, self.width - 1)

    def valid_actions(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """``(B, 4)`` bool: moves that stay on the grid and enter no seen wall nor a cell bumped into."""
        inside, r, c = self._targets(obs["position"])
        rows = self._rows[:, None]
        wall = (np.asarray(obs["mask"])[rows, r, c] > 0) & (np.asarray(obs["image"])[rows, 0, r, c] == _WALL_R)
        return inside & ~wall & ~self.bumped[rows, r, c]

    def moved(self, before: np.ndarray, actions: np.ndarray, after: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Note the bumps of the step just taken (an active episode that stayed put though its move was
        on the grid) and return them ``(B,)``."""
        inside, r, c = self._targets(before)
        a = np.asarray(actions, dtype=np.int64)
        stay = np.asarray(active) & (np.asarray(before) == np.asarray(after)).all(1) & inside[self._rows, a]
        self.bumped[self._rows[stay], r[self._rows, a][stay], c[self._rows, a][stay]] = True
        return stay


__all__ = ["KnownMoves", "codes_at", "seen_codes"]
