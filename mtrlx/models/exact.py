"""The exact posterior over a world's own variant files, with the sampler interface of the models.

A diagnostic and a test double (``--option posterior=exact``): it reads the variant files, which no
trained model does, so it measures what the agents do when the model is exactly right.
"""

from __future__ import annotations

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.worlds.world import START, World, cells_to_rgb


class ExactPosteriorSampler:
    """TEST DOUBLE with the interface of ``PosteriorSampler``, answered exactly from the world files.

    The posterior over variants given an observation is the world's weights restricted to the variants
    whose colours match every seen cell. ``sample`` draws K whole variant maps from it (so, like the
    RBM's samples, each is a pure variant, never a mixture). ``encode`` and ``hidden_probs`` both
    return the posterior ``(B, V)``: it is one-hot exactly when the observation has settled the
    variant, which is the test ``mtrl-info`` applies to real hidden probabilities too.
    ``jacobian_norm`` is a deterministic stand-in for the model's Jacobian: 1 on the cells that differ
    between variants (the world's decisive cells), 0 elsewhere.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        cells = world.variants.astype(np.int8).copy()
        cells[cells == START] = 0
        self._rgb = cells_to_rgb(cells).astype(np.float32)  # (V, 3, H, W)
        self._decisive = world.distinguishing_mask().astype(np.float32)

    def posterior(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        img = np.asarray(images, dtype=np.float32)
        seen = np.asarray(masks, dtype=bool)
        diff = np.abs(img[:, None] - self._rgb[None]).sum(axis=2)  # (B, V, H, W)
        consistent = ~((diff > 1e-3) & seen[:, None]).any(axis=(2, 3))
        p = consistent * self.world.weights[None, :]
        total = p.sum(axis=1, keepdims=True)
        if (total <= 0).any():
            raise MtrlxError("observation matches no variant of the world (exact test sampler)")
        return (p / total).astype(np.float64)

    def encode(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return self.posterior(images, masks).astype(np.float32)

    def hidden_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return self.posterior(images, masks).astype(np.float32)

    def sample(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        p = self.posterior(images, masks)
        cdf = np.cumsum(p, axis=1)
        u = rng.random((p.shape[0], k))
        idx = np.minimum((u[..., None] >= cdf[:, None, :]).sum(-1), p.shape[1] - 1)  # (B, k)
        return self._rgb[idx]

    def map_estimate(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, 3, H, W)`` the most probable variant's map (first one on ties)."""
        return self._rgb[self.posterior(images, masks).argmax(axis=1)]

    def jacobian_norm(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        B = np.asarray(images).shape[0]
        return np.broadcast_to(self._decisive, (B,) + self._decisive.shape).copy()



__all__ = ["ExactPosteriorSampler"]
