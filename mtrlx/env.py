"""The partially observed colour grid world: a batched numpy core and a single-episode gymnasium env.

Semantics (the paper's environment): actions 0 north, 1 south, 2 east, 3 west; moving into the border or a
wall leaves the agent in place with reward -0.2; entering a red cell gives -1 and ends the episode,
a blue cell +1 and ends it; episodes are truncated at ``max_steps``. The agent sees a window around
itself (corners clipped); seen cells stay revealed for the episode. The observation is presented
before every action, so the start window is already revealed after ``reset``.

The single env steps one episode with Python scalars (fast); tests hold it to the batched core's trajectories.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from .errors import MtrlxError
from .world import BLUE, EMPTY, RED, START, WALL, World, cells_to_rgb

#: (drow, dcol) of actions 0 north, 1 south, 2 east, 3 west.
MOVES = np.array([[-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.int64)
ACTION_NAMES = ("north", "south", "east", "west")
BUMP_REWARD = -0.2


def window_tables(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Flat cell indices of the view window, precomputed for every position.

    ``full (H*W, N)``: the whole window at each position; ``new (4, H*W, M)``: only the cells that
    come into view when action ``a`` has just moved the agent onto that position (the rest of the
    window was already seen from the previous cell). Cells off the grid are replaced by the position
    itself, which is always in view, so that the tables are rectangular and writes stay idempotent.
    """
    H, W = world.shape
    offs = world.offsets
    inset = {(int(a), int(b)) for a, b in offs}
    rr, cc = np.divmod(np.arange(H * W), W)

    def table(o: np.ndarray) -> np.ndarray:
        r = rr[:, None] + o[None, :, 0]
        c = cc[:, None] + o[None, :, 1]
        ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        return np.where(ok, r * W + c, np.arange(H * W)[:, None])

    new = []
    for d in MOVES:
        o = np.array([x for x in offs if (int(x[0] + d[0]), int(x[1] + d[1])) not in inset], dtype=np.int64)
        new.append(o.reshape(-1, 2))
    m = max(len(o) for o in new)
    # Pad with (0, 0) (the agent's own cell) so all four directions have the same width.
    new_t = np.stack([table(np.concatenate([o, np.zeros((m - len(o), 2), dtype=np.int64)])) for o in new])
    return table(offs), new_t


def resolve_world(world: World | str) -> World:
    if isinstance(world, World):
        return world
    from .registry import get_world

    return get_world(world)


class BatchedGridEnv:
    """B episodes of one world stepped together with numpy.

    Episode ``i`` of ``reset(seed=s)`` is exactly the episode of ``GridWorldEnv.reset(seed=s + i)``
    (or of ``seed[i]`` when a sequence is given). Finished episodes are frozen: later steps leave
    them unchanged, give reward 0 and report neither terminated nor truncated again; ``done`` says
    which episodes have ended.

    With ``copy_obs=False`` the observation arrays are read-only views of the env's own buffers,
    valid until the next ``step``/``reset`` (copying a (B, 3, H, W) image is most of a step's cost);
    the default returns fresh arrays that callers may keep.
    """

    def __init__(
        self, world: World | str, batch_size: int, *, max_steps: int | None = None, copy_obs: bool = True
    ) -> None:
        self.world = resolve_world(world)
        if batch_size < 1:
            raise MtrlxError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = batch_size
        self.max_steps = int(max_steps if max_steps is not None else self.world.max_steps)
        self.height, self.width = self.world.shape
        cells = self.world.variants.astype(np.int8).copy()
        cells[cells == START] = EMPTY
        self._cells = cells  # (V, H, W)
        self._rgb = cells_to_rgb(cells).astype(np.float32)  # (V, 3, H, W)
        self._blocked = cells == WALL
        self._offsets = self.world.offsets
        HW = self.height * self.width
        self._win_full, self._win_new = window_tables(self.world)
        self._rgb_flat = self._rgb.reshape(-1)  # (V * 3 * HW,) for flat gathers
        self._names = np.array(self.world.variant_names)
        self._hw = HW
        self.copy_obs = copy_obs
        self.variant = np.zeros(batch_size, dtype=np.int64)
        self.pos = np.zeros((batch_size, 2), dtype=np.int64)
        self.seen = np.zeros((batch_size, self.height, self.width), dtype=bool)
        # The seen image is kept up to date cell by cell as cells are revealed, rather than recomputed
        # as rgb * seen for the whole batch at every step (that dominated the step time).
        self._image = np.zeros((batch_size, 3, self.height, self.width), dtype=np.float32)
        self.t = np.zeros(batch_size, dtype=np.int64)
        self.done = np.ones(batch_size, dtype=bool)
        self.terminated = np.zeros(batch_size, dtype=bool)
        self.truncated = np.zeros(batch_size, dtype=bool)
        self.final_reward = np.zeros(batch_size, dtype=np.float64)
        self.episode_return = np.zeros(batch_size, dtype=np.float64)
        self.rngs: list[np.random.Generator] = []

    # -------------------------------------------------------------- reset / step
    def reset(
        self,
        *,
        seed: int | Sequence[int] | None = None,
        variants: Sequence[int] | np.ndarray | None = None,
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        B = self.batch_size
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(B)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != B:
                raise MtrlxError(f"got {len(seeds)} seeds for a batch of {B}")
        self.rngs = [seeding.np_random(s)[0] for s in seeds]
        if variants is None:
            w = self.world.weights
            self.variant = np.array([rng.choice(len(w), p=w) for rng in self.rngs], dtype=np.int64)
        else:
            v = np.asarray(variants, dtype=np.int64).reshape(-1)
            if v.shape[0] != B or (v < 0).any() or (v >= self.world.n_variants).any():
                raise MtrlxError(f"variants must be {B} indices in [0, {self.world.n_variants})")
            self.variant = v.copy()
        self.pos[:] = self.world.start
        self.seen[:] = False
        self._image[:] = 0.0
        self.t[:] = 0
        self.done[:] = False
        self.terminated[:] = False
        self.truncated[:] = False
        self.final_reward[:] = 0.0
        self.episode_return[:] = 0.0
        self._reveal(np.arange(B), self._win_full[self._flat_pos(slice(None))])
        return self.observation(), self.info()

    def reset_episodes(self, idx: np.ndarray, variants: np.ndarray) -> None:
        """Restart episodes ``idx`` in place on ``variants``, leaving the others as they are.

        For auto-resetting vectorised envs (``mtrlx.learned.vecenv``); the caller draws the variants.
        """
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        v = np.asarray(variants, dtype=np.int64).reshape(-1)
        if v.shape != idx.shape or (v < 0).any() or (v >= self.world.n_variants).any():
            raise MtrlxError(f"need one variant in [0, {self.world.n_variants}) per restarted episode")
        self.variant[idx] = v
        self.pos[idx] = self.world.start
        self.seen[idx] = False
        self._image[idx] = 0.0
        self.t[idx] = 0
        for a in (self.done, self.terminated, self.truncated):
            a[idx] = False
        self.final_reward[idx] = 0.0
        self.episode_return[idx] = 0.0
        self._reveal(idx, self._win_full[self._flat_pos(idx)])

    def step(
        self, actions: np.ndarray | Sequence[int]
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every active episode by one action: ``(obs, reward, terminated, truncated, info)``."""
        a = np.asarray(actions, dtype=np.int64).reshape(-1)
        if a.shape[0] != self.batch_size:
            raise MtrlxError(f"got {a.shape[0]} actions for a batch of {self.batch_size}")
        if ((a < 0) | (a > 3)).any():
            raise MtrlxError("actions must be 0 (north), 1 (south), 2 (east) or 3 (west)")
        active = ~self.done
        target = self.pos + MOVES[a]
        inside = (
            (target[:, 0] >= 0) & (target[:, 0] < self.height) & (target[:, 1] >= 0) & (target[:, 1] < self.width)
        )
        tr = np.clip(target[:, 0], 0, self.height - 1)
        tc = np.clip(target[:, 1], 0, self.width - 1)
        bump = ~inside | self._blocked[self.variant, tr, tc]
        moved = active & ~bump
        self.pos[moved] = target[moved]
        cell = self._cells[self.variant, self.pos[:, 0], self.pos[:, 1]]
        reward = np.where(bump, BUMP_REWARD, 0.0)
        reward = np.where(moved & (cell == RED), -1.0, reward)
        reward = np.where(moved & (cell == BLUE), 1.0, reward)
        reward = np.where(active, reward, 0.0)
        terminated = moved & ((cell == RED) | (cell == BLUE))
        self.t[active] += 1
        truncated = active & ~terminated & (self.t >= self.max_steps)
        idx = np.flatnonzero(moved)
        if idx.size:
            self._reveal(idx, self._win_new[a[idx], self._flat_pos(idx)])
        self.final_reward[terminated] = reward[terminated]
        self.episode_return += reward
        self.terminated |= terminated
        self.truncated |= truncated
        self.done |= terminated | truncated
        return self.observation(), reward, terminated, truncated, self.info()

    # -------------------------------------------------------------- views
    def _flat_pos(self, idx: np.ndarray | slice) -> np.ndarray:
        return self.pos[idx, 0] * self.width + self.pos[idx, 1]

    def _reveal(self, idx: np.ndarray, cells: np.ndarray) -> None:
        """Mark flat cells ``cells (n, M)`` of episodes ``idx (n,)`` seen and copy in their colours."""
        HW = self._hw
        b = idx[:, None]
        self.seen.reshape(-1, HW)[b, cells] = True
        img = self._image.reshape(-1)
        dst = b * (3 * HW) + cells
        src = self.variant[idx][:, None] * (3 * HW) + cells
        for ch in range(3):  # three flat gathers beat one (n, M, 3) fancy index with a slice
            img[dst + ch * HW] = self._rgb_flat[src + ch * HW]

    def observation(self) -> dict[str, np.ndarray]:
        """Seen map ``(B, 3, H, W)`` float32 (unseen 0), mask ``(B, H, W)`` int8, position ``(B, 2)``."""
        if self.copy_obs:  # a caller may keep an observation while the env moves on
            return {"image": self._image.copy(), "mask": self.seen.astype(np.int8), "position": self.pos.copy()}
        views: dict[str, np.ndarray] = {
            "image": self._image.view(), "mask": self.seen.view(np.int8), "position": self.pos.view()
        }
        for v in views.values():
            v.flags.writeable = False  # a caller's write must not corrupt the episodes
        return views

    def info(self) -> dict[str, Any]:
        return {
            "variant": self.variant.copy(),
            "variant_name": self._names[self.variant],
            "steps": self.t.copy(),
        }

    def valid_actions(self) -> np.ndarray:
        """``(B, 4)`` bool: actions that neither leave the grid nor enter a wall."""
        target = self.pos[:, None, :] + MOVES[None, :, :]
        inside = (
            (target[..., 0] >= 0) & (target[..., 0] < self.height) & (target[..., 1] >= 0) & (target[..., 1] < self.width)
        )
        tr = np.clip(target[..., 0], 0, self.height - 1)
        tc = np.clip(target[..., 1], 0, self.width - 1)
        return inside & ~self._blocked[self.variant[:, None], tr, tc]

    def true_cells(self) -> np.ndarray:
        """``(B, H, W)`` cell codes of each episode's variant (privileged; for oracles and figures)."""
        return self._cells[self.variant]

    def render_rgb(self, index: int = 0, scale: int = 8) -> np.ndarray:
        """``(H*scale, W*scale, 3)`` uint8 picture: unseen cells dimmed, the agent as an orange square."""
        return render_cells(self._cells[self.variant[index]], self.seen[index],
                            (int(self.pos[index, 0]), int(self.pos[index, 1])), scale)


class GridWorldEnv(gym.Env):
    """One episode of a world, gymnasium style.

    ``GridWorldEnv("bw-h")`` or ``gymnasium.make("mtrlx/BW-H-v0")``; ``options={"variant": i}`` in
    ``reset`` forces a variant instead of drawing one by the world's weights.

    The rules are those of ``BatchedGridEnv`` (tests check that the two give identical trajectories),
    but one episode is stepped with Python scalars and an incrementally revealed image: the numpy
    call overhead of the batched core at B = 1 made a single env slower than MiniGrid's.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(
        self, world: World | str = "bw-h", *, render_mode: str | None = None, max_steps: int | None = None
    ) -> None:
        super().__init__()
        self.world = resolve_world(world)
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
            w = self.world.weights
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


def render_cells(cells: np.ndarray, seen: np.ndarray, pos: tuple[int, int], scale: int = 8) -> np.ndarray:
    """``(H*scale, W*scale, 3)`` uint8 picture: unseen cells dimmed, the agent as an orange square."""
    from .world import PALETTE

    img = PALETTE[cells].astype(np.float32)
    img[~seen] *= 0.3
    img[pos] = (255, 140, 0)
    img = img.astype(np.uint8)
    return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)


def register_envs() -> None:
    """Register the gymnasium ids documented in README (idempotent)."""
    for env_id, world in (("mtrlx/BW-E-v0", "bw-e"), ("mtrlx/BW-H-v0", "bw-h")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="mtrlx.env:GridWorldEnv", kwargs={"world": world})
    if "mtrlx/World-v0" not in gym.registry:
        gym.register(id="mtrlx/World-v0", entry_point="mtrlx.env:GridWorldEnv")
