"""The partially observed colour grid world's batched numpy core: B episodes stepped at once.

Semantics (the paper's environment): actions 0 north, 1 south, 2 east, 3 west; moving into the border or a
wall leaves the agent in place with reward -0.2; entering a red cell gives -1 and ends the episode,
a blue cell +1 and ends it; episodes are truncated at ``max_steps``. The agent sees a window around
itself (corners clipped); seen cells stay revealed for the episode. The observation is presented
before every action, so the start window is already revealed after ``reset``.

The single-episode gymnasium env (:mod:`mtrlx.env.single`) is held to this core's trajectories by the tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from mtrlx.errors import MtrlxError
from mtrlx.worlds.world import BLUE, EMPTY, RED, START, WALL, World, cells_to_rgb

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
    from mtrlx.registry import get_world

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

    ``split`` (``all``, ``train``, ``test``; ``World.split_weights``): the variants a drawn episode
    comes from, by the world's weights renormalised over them; ``all`` draws exactly as before splits.
    Variant indices stay the world's own. Learners never come here with a split: they get
    ``World.train_world()``, which holds no held-out variant at all.
    """

    def __init__(
        self, world: World | str, batch_size: int, *, max_steps: int | None = None, copy_obs: bool = True,
        split: str = "all",
    ) -> None:
        self.world = resolve_world(world)
        self.split = split
        self.draw_weights = self.world.split_weights(split)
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
            w = self.draw_weights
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


def render_cells(cells: np.ndarray, seen: np.ndarray, pos: tuple[int, int], scale: int = 8) -> np.ndarray:
    """``(H*scale, W*scale, 3)`` uint8 picture: unseen cells dimmed, the agent as an orange square."""
    from mtrlx.worlds.world import PALETTE

    img = PALETTE[cells].astype(np.float32)
    img[~seen] *= 0.3
    img[pos] = (255, 140, 0)
    img = img.astype(np.uint8)
    return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
