"""VariBAD's trajectory store: the episodes in flight, one row per env, and a ring buffer of the
last finished ones, which the ELBO replays whole (:mod:`mtrlx.learned.varibad`).

Each step is kept as small integers (the seen-map window as ``int8``, positions as ``int16``), so
1,024 episodes of 200 steps take ~20 MB; a finished episode also keeps the map it had seen by its
end (0 where unseen): what the map decoder reconstructs. ``state`` / ``load`` hold all of it for a
bit-for-bit resume.
"""

from __future__ import annotations

import numpy as np

from mtrlx.learned.features import N_CATS


class Episodes:
    """The episodes in flight (one row per env, ``max_steps`` long) and a ring buffer of finished ones."""

    FIELDS = ("window", "pos", "present", "prev_action", "bumped", "action", "rclass")

    def __init__(self, num_envs: int, max_steps: int, k: int, cells: int, capacity: int) -> None:
        def arrays(n: int) -> dict[str, np.ndarray]:
            return {"window": np.zeros((n, max_steps, k), np.int8), "pos": np.zeros((n, max_steps, 2), np.int16),
                    "present": np.zeros((n, max_steps, N_CATS), bool),
                    "prev_action": np.zeros((n, max_steps), np.int8), "bumped": np.zeros((n, max_steps), bool),
                    "action": np.zeros((n, max_steps), np.int8), "rclass": np.zeros((n, max_steps), np.int8)}

        self.cur = arrays(num_envs)
        self.ring = arrays(capacity)
        self.ring_len = np.zeros(capacity, np.int64)
        self.ring_map = np.zeros((capacity, cells), np.int8)
        self.filled = 0
        self.head = 0

    def finish(self, envs: np.ndarray, lengths: np.ndarray, final_seen: np.ndarray) -> None:
        cap = len(self.ring_len)
        for e, L, seen in zip(envs.tolist(), lengths.tolist(), final_seen, strict=True):
            s = self.head
            for f in self.FIELDS:
                self.ring[f][s, :L] = self.cur[f][e, :L]
            self.ring_len[s] = L
            self.ring_map[s] = seen
            self.head = (s + 1) % cap
            self.filled = min(self.filled + 1, cap)

    def state(self) -> dict[str, np.ndarray]:
        out = {f"cur_{f}": v for f, v in self.cur.items()}
        out.update({f"ring_{f}": v for f, v in self.ring.items()})
        out["ring_len"], out["ring_map"] = self.ring_len, self.ring_map
        out["counters"] = np.array([self.filled, self.head], np.int64)
        return out

    def load(self, arrays: dict[str, np.ndarray]) -> None:
        for f in self.FIELDS:
            self.cur[f][...] = arrays[f"cur_{f}"]
            self.ring[f][...] = arrays[f"ring_{f}"]
        self.ring_len[...] = arrays["ring_len"]
        self.ring_map[...] = arrays["ring_map"]
        self.filled, self.head = (int(x) for x in arrays["counters"])
