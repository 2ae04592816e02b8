"""The single-episode gymnasium env over one world: Python scalars per step (fast for one episode),
the same semantics as the batched core (:mod:`mtrlx.env.batched`), which the tests hold it to."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mtrlx.env.batched import BUMP_REWARD, MOVES, render_cells, resolve_world
from mtrlx.errors import MtrlxError
from mtrlx.worlds.world import BLUE, EMPTY, RED, START, WALL, World, cells_to_rgb


class GridWorldEnv(gym.Env):
    """One episode of a world, gymnasium style.

    ``GridWorldEnv("bw-h")`` or ``gymnasium.make("mtrlx/BW-H-v0")``; ``options={"variant": i}`` in
    ``reset`` forces a variant instead of drawing one by the world's weights. ``split`` (``all``,
    ``train``, ``test``; ``World.split_weights``) restricts the drawn variants, as in
    ``BatchedGridEnv``: an agent trained on ``split="train"`` never meets a held-out variant.

    The rules are those of ``BatchedGridEnv`` (tests check that the two give identical trajectories),
    but one episode is stepped with Python scalars and an incrementally revealed image: the numpy
    call overhead of the batched core at B = 1 made a single env slower than MiniGrid's.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(
        self, world: World | str = "bw-h", *, render_mode: str | None = None, max_steps: int | None = None,
        split: str = "all",
    ) -> None:
        super().__init__()
        self.world = resolve_world(world)
        self._draw = self.world.split_weights(split)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise MtrlxError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.max_steps = int(max_steps if max_steps is not None else self.world.max_steps)
        H, W = self.world.shape
        self.height, self.width = H, W
        cells = self.world.variants.astype(np.int8).copy()
        cells[cells == START] = EMPTY
        self._cells = cells  # (V, H, W), start as empty
        # Flat per-variant tables: Python lists for the scalar step, (3, H*W) colours for revealing.
        self._cells_flat = [row.reshape(-1).tolist() for row in cells]
        self._rgb_flat = cells_to_rgb(cells).reshape(cells.shape[0], 3, H * W)
        # Flat indices of the in-grid cells of the view window at every position (computed once).
        offs = self.world.offsets
        rr, cc = np.divmod(np.arange(H * W), W)
        r = rr[:, None] + offs[None, :, 0]
        c = cc[:, None] + offs[None, :, 1]
        ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        self._window = [(r[i] * W + c[i])[ok[i]] for i in range(H * W)]
        self._img = np.zeros((3, H * W), dtype=np.float32)
        self._mask = np.zeros(H * W, dtype=np.int8)
        self._variant = 0
        self._r, self._c = self.world.start
        self._t = 0
        self._done = True
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0.0, 1.0, shape=(3, H, W), dtype=np.float32),
                "mask": spaces.MultiBinary([H, W]),
                "position": spaces.Box(
                    low=np.zeros(2, dtype=np.int64), high=np.array([H - 1, W - 1], dtype=np.int64), dtype=np.int64
                ),
            }
        )
        self.action_space = spaces.Discrete(4)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "variant" in options:
            variant = int(options["variant"])
            if not 0 <= variant < self.world.n_variants:
                raise MtrlxError(f"variant must be in [0, {self.world.n_variants}), got {variant}")
        else:
            # The same draw as BatchedGridEnv.reset makes from the same seed.
            w = self._draw
            variant = int(self.np_random.choice(len(w), p=w))
        self._variant = variant
        self._r, self._c = self.world.start
        self._t = 0
        self._done = False
        self._img.fill(0.0)
        self._mask.fill(0)
        self._reveal()
        return self._obs(), self._info()

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._done:
            raise MtrlxError("step() called on a finished episode; call reset() first")
        a = int(action)
        if not 0 <= a <= 3:
            raise MtrlxError("actions must be 0 (north), 1 (south), 2 (east) or 3 (west)")
        dr, dc = _MOVES_PY[a]
        r, c = self._r + dr, self._c + dc
        W = self.width
        reward = 0.0
        terminated = False
        if 0 <= r < self.height and 0 <= c < W and (cell := self._cells_flat[self._variant][r * W + c]) != WALL:
            self._r, self._c = r, c
            self._reveal()
            if cell == RED:
                reward, terminated = -1.0, True
            elif cell == BLUE:
                reward, terminated = 1.0, True
        else:
            reward = BUMP_REWARD
        self._t += 1
        truncated = not terminated and self._t >= self.max_steps
        self._done = terminated or truncated
        return self._obs(), reward, terminated, truncated, self._info()

    def _reveal(self) -> None:
        idx = self._window[self._r * self.width + self._c]
        self._mask[idx] = 1
        self._img[:, idx] = self._rgb_flat[self._variant][:, idx]

    def _obs(self) -> dict[str, np.ndarray]:
        # Copies: a caller may keep an observation while the env moves on.
        H, W = self.height, self.width
        return {
            "image": self._img.reshape(3, H, W).copy(),
            "mask": self._mask.reshape(H, W).copy(),
            "position": np.array((self._r, self._c), dtype=np.int64),
        }

    def _info(self) -> dict[str, Any]:
        v = self._variant
        return {"variant": v, "variant_name": self.world.variant_names[v], "steps": self._t}

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode == "rgb_array":
            return render_cells(self._cells[self._variant], self._mask.reshape(self.height, self.width) > 0,
                                (self._r, self._c))
        return None


_MOVES_PY: tuple[tuple[int, int], ...] = tuple((int(r), int(c)) for r, c in MOVES)

