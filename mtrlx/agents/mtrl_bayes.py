"""``mtrl-bayes``: the Bayes-adaptive planner of ``bayes`` over the trained model's own hypotheses.

What it knows: the trained model of ``runs/<world>/*_seed<k>.pt`` and what the agent has seen. What it
does not: the world's variant files (nor ``info["variant"]``). The hypotheses are the decoded maps of
the RBM's ``2^n_hidden`` hidden states with the ``likelihood`` posterior's prior (``rbm.log_prior``,
the posterior mean of a Dirichlet over the states' frequencies fitted to every collected episode:
``mtrlx.models.prior``); identical maps are merged. They go to the
same planners as ``bayes``'s variant files (``mtrlx.planning.belief.select``, option ``planner``): a belief is the set of
hypotheses consistent with every seen cell, planned exactly with the epsilon noise, so with a model
whose decoded maps are the variants ``mtrl-bayes`` *is* ``bayes`` (same actions, same CSV).

A model can be wrong. The fallback, per episode, when its belief is *broken* (a seen cell or bump
contradicts every hypothesis, or the surviving set is one no hypothesis could lead to) or *hopeless*
(no surviving hypothesis offers a reachable success from where the agent stands):

1. **Re-drawn hypotheses** (``mtrlx.agents.redraw``, option ``redraw``). By default (``product``) the
   model's states give the objects (goals and markers: each state's coloured cells, weighted by its
   prior times ``cell_noise`` per seen cell they get wrong) and the walls come apart: the seen walls
   and bumps, plus on unseen cells the walls every state draws (the model's sure walls), or a
   particle's walls (``particles`` (8) maps the model draws given the seen map,
   ``conditional_cells``: ``z ~ q(z | x_seen)`` decoded). Each wall map is crossed with every object
   set, so the goal colouring stays as uncertain as the model says it is whatever the walls. Objects
   are solid: where a seen cell shows one colour and a hypothesis another, the hypothesis's whole
   same-colour 4-connected region takes the seen colour (``overlay_seen``; a per-cell overlay kept the
   unseen rest of a goal seen red as blue, and such chimeras sent the agent back to half-seen goals:
   0.84 success on ``steps4``, model seed 1). ``redraw=overlay`` is the re-draw before 2026-12-24 (each
   state overlaid with the seen map, its own walls kept). Hypotheses with no reachable blue cell from
   the current position are dropped; the rest are merged and cut to the ``redraw_max`` (16) most likely
   (what bounds a decision's cost: an exact solve over at most ``2^16`` beliefs), and planned by a
   fresh planner (same option) from the current position: a particle belief, drawn again with what is
   seen whenever the view contradicts every member. The episode then acts on that planner, whose
   belief is tracked as before; if it breaks or turns hopeless again (another wrong cell), step 1 is
   redone with what is seen now.
2. **Frontier exploration.** When no re-drawn hypothesis offers a success, the episode plans, every
   step, on its seen map with the disputed regions (4-connected cells where the model's hypotheses
   differ: marker and goal sites) of which it has seen nothing yet counted as a success (+1,
   terminal) and the other unseen cells as open, so it looks where the model says things change;
   once no such region is left in reach, every unseen cell counts as a success. The plan is one
   breadth-first distance per map (``distance_q``: steps to the nearest such cell), batched over
   such episodes and as far as the map needs (it used to be ``2 (H + W)`` value-iteration sweeps per
   step, 448 at 112 x 112); it explores until it sees a goal and then takes it. (Measured,
   ``detour`` with a 15-epoch VAE whose second state drew both goals as walls: all-unseen frontier
   search wandered, 0.81 success; aiming at every unseen disputed cell kept the agent beside the
   goal it had seen red, 0.97.)

Every re-draw needs a newly seen contradicting cell, so the fallback cannot loop; neither step stalls
on a table of equal values. With a right model neither ever fires.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from scipy import ndimage

from mtrlx.agents.base import Info, Obs, choice, int_in, positive_int, probability
from mtrlx.agents.bayes import BayesAgent, BeliefAgent
from mtrlx.agents.bonus import maps_to_cells
from mtrlx.agents.redraw import REDRAWS, overlay_seen, redraw_hypotheses
from mtrlx.env import MOVES
from mtrlx.planning.belief import HARD_MAX_HYPOTHESES, BeliefPlanner, merge_duplicates, success_reachable
from mtrlx.planning.horizon import bfs_distance
from mtrlx.worlds.cells import BLUE, EMPTY, RED, START, WALL
from mtrlx.worlds.world import World

MODE_MODEL, MODE_REDRAWN, MODE_FRONTIER = 0, 1, 2
#: Memory of the re-drawn planners kept for reuse after no episode acts on them any more, MiB.
REDRAWN_CACHE_MB = 1024
#: Most particles one re-draw may ask for (option ``particles``): each joins the planner's hypotheses.
MAX_PARTICLES = 64


def model_hypotheses(sampler: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(cells (S, H, W), prior (S,))`` of a trained posterior: its decoded hidden-state maps and the
    likelihood posterior's prior (``PosteriorSampler.hypotheses()`` where it exists)."""
    hyp = getattr(sampler, "hypotheses", None)
    if callable(hyp):
        cells, prior = hyp()
        return np.asarray(cells).astype(np.int64), np.asarray(prior, dtype=np.float64)
    cells = np.asarray(sampler.state_cells()).astype(np.int64)
    lp = np.asarray(sampler.rbm.log_prior.numpy(), dtype=np.float64)
    p = np.exp(lp - lp.max())
    return cells, p / p.sum()


def most_likely(cells: np.ndarray, prior: np.ndarray, most: int) -> tuple[np.ndarray, np.ndarray]:
    """Identical maps merged, then at most ``most`` of them, the most probable (file order kept; ties by
    order): a model of a large family (hundreds of layouts, one state each) is planned over its
    likeliest states, and the re-draw's particles stand in for the rest where the view contradicts them."""
    if len(cells) <= most:
        return cells, prior  # as they are (the planners merge duplicates themselves)
    cells, prior, _ = merge_duplicates(cells, prior)
    if len(cells) <= most:
        return cells, prior
    keep = np.sort(np.argsort(-prior, kind="stable")[:most])
    return cells[keep], prior[keep] / prior[keep].sum()


def distance_q(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Q (n, 4, H, W) float32, dist (n, H, W))`` on maps ``codes``: minus the steps to the nearest
    blue cell after each action (walls, red and the border block; a bump costs a step and gains
    nothing; red is never chosen); ``dist`` -1 where no blue cell is reachable."""
    c = np.asarray(codes)
    n, H, W = c.shape
    d = bfs_distance((c != WALL) & (c != RED) & (c != BLUE), c == BLUE)
    far = float(4 * H * W)  # farther than any path: unreachable
    cost = np.where(d < 0, far, d).astype(np.float32)
    pad_c = np.full((n, H + 2, W + 2), WALL, dtype=c.dtype)
    pad_c[:, 1:-1, 1:-1] = c
    pad_d = np.full((n, H + 2, W + 2), far, dtype=np.float32)
    pad_d[:, 1:-1, 1:-1] = cost
    q = np.empty((n, 4, H, W), dtype=np.float32)
    for a, (dr, dc) in enumerate(MOVES):  # one shifted view per action, not per cell
        tc = pad_c[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W]
        td = pad_d[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W]
        q[:, a] = np.where(tc == WALL, -(2.0 + cost), np.where(tc == RED, -2.0 * far, -(1.0 + td)))
    return q, d


class MTRLBayesAgent(BeliefAgent):
    """Project's own: exact belief-space planning over the trained model's decoded hypotheses."""

    name: ClassVar[str] = "mtrl-bayes"
    defaults: ClassVar[dict[str, Any]] = {
        **BeliefAgent.defaults, "posterior": "likelihood", "cell_noise": 1e-3, "model": "vae-rbm",
        "particles": 8, "redraw_max": 16, "redraw": "product",
    }
    checks: ClassVar[dict[str, Callable[[str, Any], Any]]] = {
        **BeliefAgent.checks, "posterior": choice("likelihood", "exact"), "cell_noise": probability,
        "model": lambda n, v: str(v),  # checked against the models registry when it is loaded
        "particles": int_in(0, MAX_PARTICLES), "redraw_max": positive_int, "redraw": choice(*REDRAWS),
    }

    def __init__(
        self,
        world: World | str,
        *,
        runs: Path = Path("runs"),
        seed: int = 0,
        sampler: Any = None,
        hypotheses: tuple[np.ndarray, np.ndarray] | None = None,
        **options: Any,
    ) -> None:
        super().__init__(world, runs=runs, seed=seed, **options)
        # Injected hypotheses or sampler (tests) win over loading; loading here makes a missing model a
        # one-line DataError before any episode runs.
        self._sampler: Any = sampler  # draws the re-draw's particles where it can (``conditional_cells``)
        if hypotheses is not None:
            self._hyp = (np.asarray(hypotheses[0]).astype(np.int64), np.asarray(hypotheses[1], dtype=np.float64))
        elif sampler is not None:
            self._hyp = model_hypotheses(sampler)
        elif self._options["posterior"] == "exact":
            self._hyp = BayesAgent.hypotheses(self)  # type: ignore[arg-type]  # the variant files: a diagnostic
        else:
            from mtrlx.models.plugin import (  # torch is imported only by agents that need it
                load_model,
                require,
            )

            m = self._options["model"]  # any model with the "hypotheses" capability (vae-rbm by default)
            sm = load_model(m, self.world, self.runs, self.seed, self._options["posterior"])
            require(sm, "hypotheses", agent=self.name, model=m)
            self._hyp = model_hypotheses(sm)
            self._sampler = sm
        self._hyp = most_likely(*self._hyp, HARD_MAX_HYPOTHESES)
        # Where the model's hypotheses differ (marker, goals): where the frontier fallback looks first.
        self._disputed_lab = ndimage.label((self._hyp[0] != self._hyp[0][:1]).any(axis=0))[0]
        self._init_planner()
        # re-drawn planners by what they are a function of (``_redrawn_planner``), least recent first
        self._redrawn: OrderedDict[bytes, Any] = OrderedDict()
        self.planner_builds = 0  # re-drawn planners built (a reused one is not counted)

    def hypotheses(self) -> tuple[np.ndarray, np.ndarray]:
        return self._hyp

    # -------------------------------------------------------------- acting
    def reset(self, batch_size: int, rng: np.random.Generator) -> None:
        super().reset(batch_size, rng)
        H, W = self.world.shape
        self.mode = np.zeros(batch_size, dtype=np.int64)
        self.own: dict[int, Any] = {}  # episode -> its re-drawn planner
        self.own_belief = np.zeros(batch_size, dtype=np.int64)
        self.own_checked = np.zeros((batch_size, H, W), dtype=bool)  # seen cells tested against own[i]
        self.walls = np.zeros((batch_size, H, W), dtype=bool)  # bumps into cells the view did not show
        self.fallbacks = np.zeros(batch_size, dtype=np.int64)  # re-draws and frontier switches, per episode
        seq = getattr(rng.bit_generator, "seed_seq", None)
        # the particles' own stream, derived without drawing from rng (the acting draws stay the same)
        self._particle_rng = np.random.default_rng(seq.spawn(1)[0] if isinstance(seq, np.random.SeedSequence) else 0)

    def records(self) -> dict[str, Any]:
        """Adds ``fallback`` (README "Episode CSV columns"): 1 where the episode's model hypotheses were all
        contradicted (or hopeless) and it re-drew or explored, else 0."""
        return {**super().records(), "fallback": (self.fallbacks > 0).astype(np.int64)}

    def before_acting(self, obs: Obs, pos: np.ndarray, active: np.ndarray) -> None:
        self._note_bumps(obs, pos, active)
        check = active & (self.mode == MODE_MODEL)
        bad = np.zeros(len(check), dtype=bool)
        if check.any():
            bad[check] = self.planner.hopeless_at(self.belief[check], pos[check])
        mask = np.asarray(obs["mask"]).astype(bool)
        for g in self._by_planner(np.flatnonzero(active & (self.mode == MODE_REDRAWN))):
            p = self.own[int(g[0])]  # the episodes acting on one shared planner, checked at once
            b = self.own_belief[g] & p.consistent_new(obs["image"][g], mask[g], self.own_checked[g])
            self.own_checked[g] = mask[g]
            if self._last_pos is not None:
                b &= p.bump_consistent(self._last_pos[g], self._last_action[g], pos[g])
            self.own_belief[g] = b
            bad[g] = p.hopeless_at(b, pos[g])
        for i in np.flatnonzero(bad).tolist():
            self._redraw(i, obs, pos[i])

    def _by_planner(self, eps: np.ndarray) -> list[np.ndarray]:
        """Episodes ``eps`` (in ``MODE_REDRAWN``) grouped by the planner they act on, in order."""
        groups: dict[int, list[int]] = {}
        for i in eps.tolist():
            groups.setdefault(id(self.own[i]), []).append(i)
        return [np.array(g, dtype=np.int64) for g in groups.values()]

    def _redrawn_planner(self, cells: np.ndarray, prior: np.ndarray, at: tuple[int, int]) -> Any:
        """The planner of a re-drawn set, built once per distinct set and shared by every episode and
        re-draw that asks for it again. An exact planner is a pure function of the merged maps, their
        weights (to the bit) and the first beliefs at ``at`` (which hypotheses agree on the window
        there); the dense one does not depend on ``at`` otherwise, the reachable-state one does. The
        search keeps state (its table, its random stream) and is never shared."""
        H, W = self.world.shape  # cells come merged (``_redraw``)
        rr, cc = self.world.offsets[:, 0] + at[0], self.world.offsets[:, 1] + at[1]
        inside = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
        view = cells[:, rr[inside], cc[inside]]  # (S, cells of the window at ``at``)
        first = ((view[:, None] == view[None]).all(axis=2) & (prior > 0)[None]).astype(np.uint8)
        h = hashlib.blake2b(digest_size=20)
        for part in (np.array(cells.shape, dtype=np.int64), cells.astype(np.int8), prior, first):
            h.update(part.tobytes())
        key, key_at = h.digest(), h.digest() + np.array(at, dtype=np.int64).tobytes()
        for k in (key, key_at):
            if k in self._redrawn:
                self._redrawn.move_to_end(k)
                return self._redrawn[k]
        p = self.make_planner(cells, prior, at)
        self.planner_builds += 1
        if p.kind == "exact":
            self._redrawn[key if isinstance(p, BeliefPlanner) else key_at] = p
            size = {id(q): _nbytes(q) for q in self._redrawn.values()}
            while len(self._redrawn) > 1 and sum(size.values()) > REDRAWN_CACHE_MB * 2**20:
                size.pop(id(self._redrawn.popitem(last=False)[1]), None)  # episodes keep theirs
        return p

    def _note_bumps(self, obs: Obs, pos: np.ndarray, active: np.ndarray) -> None:
        if self._last_pos is None:
            return
        H, W = self.world.shape
        tgt = self._last_pos + MOVES[self._last_action]
        inside = (tgt[:, 0] >= 0) & (tgt[:, 0] < H) & (tgt[:, 1] >= 0) & (tgt[:, 1] < W)
        hit = np.flatnonzero(active & inside & (pos == self._last_pos).all(axis=1))
        self.walls[hit, tgt[hit, 0], tgt[hit, 1]] = True

    def _seen_cells(self, image: np.ndarray, mask: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Episode ``i``'s seen map as codes, with the walls its bumps found, and where it is known."""
        seen = mask.astype(bool)
        codes = maps_to_cells(image).astype(np.int64)
        codes[codes == START] = EMPTY
        codes[self.walls[i] & ~seen] = WALL
        return codes, seen | self.walls[i]

    def _redraw(self, i: int, obs: Obs, pos: np.ndarray) -> None:
        """Fallback step 1 (or 2 when nothing re-drawn offers a success); see the module docstring."""
        self.fallbacks[i] += 1
        at = (int(pos[0]), int(pos[1]))
        codes, seen = self._seen_cells(obs["image"][i], obs["mask"][i], i)
        k = int(self._options["particles"])
        parts = None
        if k and callable(getattr(self._sampler, "conditional_cells", None)):
            # particles: maps the model draws given what is seen now, beside its fixed states
            parts = self._sampler.conditional_cells(obs["image"][i], obs["mask"][i], k, self._particle_rng)
        drawn, w = redraw_hypotheses(self._options["redraw"], *self._hyp, codes, seen, parts,
                                     cell_noise=float(self._options["cell_noise"]),
                                     most=int(self._options["redraw_max"]))
        ok = success_reachable(drawn, at)
        if ok.any():
            drawn, w = drawn[ok], w[ok]
            drawn, w, _ = merge_duplicates(drawn, w)
            # the decision's cost is bounded by the planner's size: the most likely ones only
            keep = np.sort(np.argsort(-w, kind="stable")[: int(self._options["redraw_max"])])
            p = self._redrawn_planner(drawn[keep], w[keep], at)
            self.approx_used[i] |= p.kind == "approx"  # a re-drawn set may be too large for exact
            self.own[i] = p
            self.own_belief[i] = p.universe
            self.own_checked[i] = False  # the next check tests every seen cell against the new set
            self.mode[i] = MODE_REDRAWN
        else:
            self.own.pop(i, None)
            self.mode[i] = MODE_FRONTIER

    def _frontier_q(self, images: np.ndarray, masks: np.ndarray, pos: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """Fallback step 2 for episodes ``eps`` at once: the breadth-first distance on each seen map to
        the disputed regions it has seen nothing of (``_unresolved``) or a seen blue cell, the other
        unseen cells open; where none of those is in reach, to every unseen cell. One BFS per map
        (``planning.horizon.bfs_distance``, as far as the map needs), not value-iteration sweeps."""
        seen_maps = [self._seen_cells(images[j], masks[j], int(i)) for j, i in enumerate(eps)]
        focus = np.stack([np.where(sn, c, np.where(self._unresolved(sn), BLUE, EMPTY)) for c, sn in seen_maps])
        out, d = distance_q(focus)
        far = d[np.arange(len(eps)), pos[:, 0], pos[:, 1]] < 0  # no unseen disputed region in reach
        if far.any():
            out[far] = distance_q(np.stack([np.where(seen_maps[j][1], seen_maps[j][0], BLUE) for j in np.flatnonzero(far)]))[0]
        return out

    def _unresolved(self, seen: np.ndarray) -> np.ndarray:
        """``(H, W) bool``: the disputed regions (4-connected) of which no cell is seen yet. Objects
        are solid, so one seen cell of a region shows what it is; looking further into a goal seen red
        would only keep the agent beside it."""
        lab = self._disputed_lab
        shown = np.unique(lab[seen & (lab > 0)])
        return (lab > 0) & ~np.isin(lab, shown)

    def plan(self, obs: Obs, info: Info, idx: np.ndarray) -> np.ndarray:
        mode = self.mode[idx]
        out = np.empty((len(idx),) + self.table.shape[1:], dtype=np.float32)
        m = mode == MODE_MODEL
        pos = np.asarray(obs["position"], dtype=np.int64)
        if m.any():
            out[m] = -self.planner.q_table(self.belief[idx[m]], pos[m]).astype(np.float32)
        red = np.flatnonzero(mode == MODE_REDRAWN)
        at = {int(i): j for j, i in zip(red.tolist(), idx[red].tolist(), strict=True)}
        for g in self._by_planner(idx[red]):
            j = np.array([at[int(i)] for i in g], dtype=np.int64)
            out[j] = -self.own[int(g[0])].q_table(self.own_belief[g], pos[j]).astype(np.float32)
        f = np.flatnonzero(mode == MODE_FRONTIER)
        if f.size:
            out[f] = self._frontier_q(obs["image"][f], obs["mask"][f], np.asarray(obs["position"])[f], idx[f])
        return out


def _nbytes(planner: Any) -> int:
    """Bytes of a planner's arrays and its hypothesis model's (what its cache entry holds)."""
    return int(planner.nbytes())


__all__ = ["MTRLBayesAgent", "distance_q", "model_hypotheses", "most_likely", "overlay_seen"]
