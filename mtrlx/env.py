"""The partially observed colour grid world: a batched numpy core and a single-episode gymnasium env.

Semantics (SPEC section 2): actions 0 north, 1 south, 2 east, 3 west; moving into the border or a
wall leaves the agent in place with reward -0.2; entering a red cell gives -1 and ends the episode,
a blue cell +1 and ends it; episodes are truncated at ``max_steps``. The agent sees a window around
itself (corners clipped); seen cells stay revealed for the episode. The observation is presented
before every action, so the start window is already revealed after ``reset``.

The single env is the batched core with B = 1, so the two cannot drift apart.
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
    """

    def __init__(self, world: World | str, batch_size: int, *, max_steps: int | None = None) -> None:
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
        self.variant = np.zeros(batch_size, dtype=np.int64)
        self.pos = np.zeros((batch_size, 2), dtype=np.int64)
        self.seen = np.zeros((batch_size, self.height, self.width), dtype=bool)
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
        self.t[:] = 0
        self.done[:] = False
        self.terminated[:] = False
        self.truncated[:] = False
        self.final_reward[:] = 0.0
        self.episode_return[:] = 0.0
        self._reveal(np.ones(B, dtype=bool))
        return self.observation(), self.info()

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
        self._reveal(moved)
        self.final_reward[terminated] = reward[terminated]
        self.episode_return += reward
        self.terminated |= terminated
        self.truncated |= truncated
        self.done |= terminated | truncated
        return self.observation(), reward, terminated, truncated, self.info()

    # -------------------------------------------------------------- views
    def _reveal(self, which: np.ndarray) -> None:
        idx = np.flatnonzero(which)
        if idx.size == 0:
            return
        r = self.pos[idx, 0, None] + self._offsets[None, :, 0]
        c = self.pos[idx, 1, None] + self._offsets[None, :, 1]
        ok = (r >= 0) & (r < self.height) & (c >= 0) & (c < self.width)
        b = np.broadcast_to(idx[:, None], r.shape)
        self.seen[b[ok], r[ok], c[ok]] = True

    def observation(self) -> dict[str, np.ndarray]:
        """Seen map ``(B, 3, H, W)`` float32 (unseen 0), mask ``(B, H, W)`` int8, position ``(B, 2)``."""
        image = self._rgb[self.variant] * self.seen[:, None, :, :]
        return {"image": image, "mask": self.seen.astype(np.int8), "position": self.pos.copy()}

    def info(self) -> dict[str, Any]:
        return {
            "variant": self.variant.copy(),
            "variant_name": np.array([self.world.variant_names[v] for v in self.variant]),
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
        from .world import PALETTE

        cells = self._cells[self.variant[index]]
        img = PALETTE[cells].astype(np.float32)
        img[~self.seen[index]] *= 0.3
        img[tuple(self.pos[index])] = (255, 140, 0)
        img = img.astype(np.uint8)
        return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)


class GridWorldEnv(gym.Env):
    """One episode of a world, gymnasium style.

    ``GridWorldEnv("bw-h")`` or ``gymnasium.make("mtrlx/BW-H-v0")``; ``options={"variant": i}`` in
    ``reset`` forces a variant instead of drawing one by the world's weights.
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
        self._core = BatchedGridEnv(self.world, 1, max_steps=max_steps)
        H, W = self.world.shape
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

    @property
    def max_steps(self) -> int:
        return self._core.max_steps

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "variant" in options:
            variant = int(options["variant"])
        else:
            w = self.world.weights
            variant = int(self.np_random.choice(len(w), p=w))
        self._core.reset(variants=[variant])
        return self._obs(), self._info()

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._core.done[0]:
            raise MtrlxError("step() called on a finished episode; call reset() first")
        _, r, term, trunc, _ = self._core.step(np.array([int(action)]))
        return self._obs(), float(r[0]), bool(term[0]), bool(trunc[0]), self._info()

    def _obs(self) -> dict[str, np.ndarray]:
        o = self._core.observation()
        return {"image": o["image"][0], "mask": o["mask"][0], "position": o["position"][0]}

    def _info(self) -> dict[str, Any]:
        v = int(self._core.variant[0])
        return {"variant": v, "variant_name": self.world.variant_names[v], "steps": int(self._core.t[0])}

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode == "rgb_array":
            return self._core.render_rgb(0)
        return None


def register_envs() -> None:
    """Register the gymnasium ids of SPEC section 6 (idempotent)."""
    for env_id, world in (("mtrlx/BW-E-v0", "bw-e"), ("mtrlx/BW-H-v0", "bw-h")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="mtrlx.env:GridWorldEnv", kwargs={"world": world})
    if "mtrlx/World-v0" not in gym.registry:
        gym.register(id="mtrlx/World-v0", entry_point="mtrlx.env:GridWorldEnv")
