"""The RL² loop's side of the environment: ``BatchedGridEnv`` episodes as small integer observations.

The observation is the ``compact`` layout of :mod:`mtrlx.learned.features` (what every agent sees:
the ``crop x crop`` window of the *seen* map around the agent, its row and column, and one flag per
cell code seen anywhere this episode), kept as integers rather than floats:

* ``window (B, crop*crop) int64``: 0 unseen, 1 + cell code, cells off the grid read as walls;
* ``position (B, 2) int64``; ``present (B, N_CATS) bool`` (flag 0, "unseen", always False).

The network one-hot encodes them itself (``rl2.RL2Net.encode``), so the float vector it reads is
exactly ``features.featurize`` (a test holds the two equal), while a rollout stores ~90 integers
per step instead of ~900 floats. Training builds them incrementally (only the window is gathered,
the presence flags are OR-ed in from it: every seen cell was inside the view, hence inside the crop
window, when it was revealed), about 20x cheaper than ``featurize`` on the whole seen map.
:func:`observe_parts` is the reference from the seen categories (what the ``rl2`` agent uses).

Episodes auto-reset; a restarted episode's variant comes from one generator seeded with the run's
seed, so a run is a function of its seed. ``bonus="count"`` adds ``beta / sqrt(N(position))``
(``N`` the visits of that cell over all training so far), as ``vecenv.GridVecEnv`` does.
``state_dict`` / ``load_state_dict`` hold everything a resumed run needs to continue bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mtrlx.env import BatchedGridEnv, resolve_world
from mtrlx.errors import MtrlxError
from mtrlx.learned.features import N_CATS
from mtrlx.worlds.cells import EMPTY, START, WALL
from mtrlx.worlds.world import World

RL2_BONUSES = ("none", "count")
# BatchedGridEnv's public per-episode arrays: with the variant and the seen mask they are its state.
_ENV_ARRAYS = ("variant", "pos", "seen", "t", "done", "terminated", "truncated", "final_reward", "episode_return")


def observe_parts(cats: np.ndarray, position: np.ndarray, crop: int) -> tuple[np.ndarray, np.ndarray]:
    """``(window (B, crop*crop), present (B, N_CATS))`` from the seen categories ``(B, H, W)``."""
    B, H, W = cats.shape
    pos = np.asarray(position, dtype=np.int64)
    r = crop // 2
    padded = np.pad(cats, ((0, 0), (r, r), (r, r)), constant_values=WALL + 1)
    off = np.arange(crop)
    b = np.arange(B)
    window = padded[b[:, None, None], (pos[:, 0, None] + off)[:, :, None], (pos[:, 1, None] + off)[:, None, :]]
    present = np.zeros((B, N_CATS), dtype=bool)
    present[np.repeat(b, H * W), cats.reshape(-1)] = True
    present[:, 0] = False
    return window.reshape(B, -1).astype(np.int64), present


@dataclass
class StepOut:
    """One vector step: the reward trained on (world reward + bonus), which episodes ended, and for
    those the world's own outcome (success = the blue goal), return and length."""

    reward: np.ndarray
    done: np.ndarray
    ended: np.ndarray
    success: np.ndarray
    ep_return: np.ndarray
    ep_length: np.ndarray
    #: the world's own reward of this step (no bonus), for VariBAD's reward decoder
    world_reward: np.ndarray | None = None
    #: ``(len(ended), H * W) int8`` seen categories of each ended episode at its end (0 unseen), when
    #: the env was made with ``keep_final_seen``; what the episode saw, never an unseen cell
    final_seen: np.ndarray | None = None


class RL2Env:
    """``num_envs`` auto-resetting episodes of ``world`` with integer observations (module docstring)."""

    def __init__(self, world: World | str, num_envs: int, *, crop: int = 9, bonus: str = "none",
                 beta: float = 0.1, seed: int = 0, keep_final_seen: bool = False) -> None:
        if bonus not in RL2_BONUSES:
            raise MtrlxError(f"rl2 bonus must be one of {', '.join(RL2_BONUSES)}, got {bonus!r}")
        if crop < 1 or crop % 2 == 0:
            raise MtrlxError(f"crop must be a positive odd number, got {crop}")
        self.world = resolve_world(world).train_world()  # training only: never a held-out variant
        if crop < self.world.view_size:
            # the incremental presence flags need every newly seen cell inside the crop window
            raise MtrlxError(f"crop ({crop}) must be at least the world's view size ({self.world.view_size})")
        self.env = BatchedGridEnv(self.world, num_envs, copy_obs=False)
        self.num_envs, self.crop, self.bonus, self.beta, self.seed = num_envs, crop, bonus, float(beta), int(seed)
        self.keep_final_seen = keep_final_seen
        H, W = self.world.shape
        r = crop // 2
        cells = self.world.variants.astype(np.int64)
        cells[cells == START] = EMPTY  # as the env shows it
        # 1 + cell code, padded with walls: the window of any position is one gather, no clipping
        self._cats = np.pad(cells + 1, ((0, 0), (r, r), (r, r)), constant_values=WALL + 1)
        off = np.arange(crop)
        self._dr = np.repeat(off, crop)  # flat window cell -> offset in padded coordinates
        self._dc = np.tile(off, crop)
        self._pos_counts = np.zeros(H * W, dtype=np.int64)
        self._rng = np.random.default_rng(self.seed)
        self.present = np.zeros((num_envs, N_CATS), dtype=bool)
        self.window = np.zeros((num_envs, crop * crop), dtype=np.int64)

    def reset(self) -> None:
        self.env.reset(seed=self.seed)
        self._rng = np.random.default_rng(self.seed)
        self.present[:] = False
        self._observe()

    def observation(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(window, position, present)`` copies (the rollout keeps them while the env moves on)."""
        return self.window.copy(), self.env.pos.copy(), self.present.copy()

    def _observe(self) -> None:
        env = self.env
        H, W = self.world.shape
        r = self.crop // 2
        rr = env.pos[:, 0, None] + self._dr  # padded coordinates of the window's cells
        cc = env.pos[:, 1, None] + self._dc
        inside = (rr >= r) & (rr < H + r) & (cc >= r) & (cc < W + r)
        seen = np.zeros(rr.shape, dtype=bool)
        seen[inside] = env.seen[np.nonzero(inside)[0], rr[inside] - r, cc[inside] - r]
        cats = self._cats[env.variant[:, None], rr, cc]
        self.window = np.where(seen | ~inside, cats, 0)
        rows = np.broadcast_to(np.arange(self.num_envs)[:, None], rr.shape)
        self.present[rows[seen], cats[seen]] = True

    def step(self, actions: np.ndarray) -> StepOut:
        env = self.env
        _, reward, term, trunc, _ = env.step(actions)
        reward = reward.astype(np.float32)
        world_reward = reward.copy()
        if self.bonus == "count":
            flat = env.pos[:, 0] * env.width + env.pos[:, 1]
            np.add.at(self._pos_counts, flat, 1)
            reward += (self.beta / np.sqrt(self._pos_counts[flat])).astype(np.float32)
        done = term | trunc
        ended = np.flatnonzero(done)
        out = StepOut(reward, done, ended, env.final_reward[ended] > 0, env.episode_return[ended].copy(),
                      env.t[ended].copy(), world_reward)
        if self.keep_final_seen and ended.size:
            r = self.crop // 2
            H, W = self.world.shape
            cats = self._cats[env.variant[ended], r:r + H, r:r + W]
            out.final_seen = np.where(env.seen[ended], cats, 0).reshape(ended.size, -1).astype(np.int8)
        if ended.size:
            w = self.world.weights
            env.reset_episodes(ended, self._rng.choice(len(w), size=ended.size, p=w))
            self.present[ended] = False
        self._observe()
        return out

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """``(arrays, json_values)``: the episodes, the visit counts and the variant generator."""
        arrays = {k: getattr(self.env, k).copy() for k in _ENV_ARRAYS}
        arrays["pos_counts"] = self._pos_counts.copy()
        arrays["present"] = self.present.copy()
        return arrays, {"rng": self._rng.bit_generator.state}

    def load_state_dict(self, arrays: dict[str, np.ndarray], values: dict[str, Any]) -> None:
        env = self.env
        try:
            for k in _ENV_ARRAYS:
                getattr(env, k)[...] = arrays[k]
            self._pos_counts[...] = arrays["pos_counts"]
            self.present[...] = arrays["present"]
            self._rng.bit_generator.state = values["rng"]
        except (KeyError, ValueError, TypeError) as e:
            raise MtrlxError(f"checkpoint's env state does not fit this run ({type(e).__name__}: {e})") from None
        # BatchedGridEnv has no state setter; its seen-image buffer is a function of variant and
        # seen mask, so it is rebuilt from them (this loop never reads it, the env's step writes it).
        env._image[...] = env._rgb[env.variant] * env.seen[:, None]
        self._observe()
