"""RL²: a GRU actor-critic trained with PPO on a lean loop of the project's own over ``BatchedGridEnv``.

In the spirit of CleanRL's ``ppo_atari_lstm.py``: each update collects ``n_steps`` steps of
``num_envs`` auto-resetting episodes into preallocated torch tensors (integer observations of
:mod:`mtrlx.learned.rl2_env`, no per-episode info dicts), computes GAE, and runs ``n_epochs`` of PPO
over minibatches of *whole episodes-in-flight* (env columns), replaying the GRU over the rollout
from the hidden state it had at the rollout's start (truncated BPTT over ``n_steps``). The hidden
state is reset where an episode starts: each episode draws a new variant, and what the GRU carries
is what it has learned about that variant (the RL² / VariBAD meta-RL baseline, one episode per
trial). The network's input is the agents' observation (``features`` compact layout) plus the
previous action, which the GRU needs to tell a bump from a move.

Randomness: ``torch.manual_seed(seed)`` before the network is built (its initial weights), then one
``torch.Generator`` seeded by ``seed`` for actions and minibatch order, and the env's own generator:
``state`` / ``load_state`` hold them all, so a resumed run continues bit for bit.

A time-out is treated as terminal in GAE (CleanRL's convention): the observation has no clock, so
the value cannot anticipate it, and bootstrapping it would need a forward pass per finished episode.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mtrlx.errors import MtrlxError
from mtrlx.identity import world_digest
from mtrlx.io_utils import provenance
from mtrlx.learned.ckpt import check_recipe_world, read_zip, write_zip
from mtrlx.learned.features import N_CATS
from mtrlx.learned.gru import replay
from mtrlx.learned.rl2_env import RL2_BONUSES, RL2Env
from mtrlx.worlds.world import World

FORMAT_VERSION = 1
NO_ACTION = 4  # "previous action" at an episode's first step


@dataclass
class RL2Config:
    """PPO settings of the RL² loop; ``num_envs * n_steps`` env steps per update."""

    algo: str = "rl2"
    steps: int = 1_000_000
    seed: int = 0
    bonus: str = "count"
    beta: float = 0.1
    num_envs: int = 256
    n_steps: int = 32
    n_minibatches: int = 4
    n_epochs: int = 4
    learning_rate: float = 1e-3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: int = 64
    crop: int = 9

    def check(self) -> None:
        check_loop(self, "rl2")
        if self.num_envs % self.n_minibatches:
            raise MtrlxError(f"rl2 num_envs ({self.num_envs}) must be a multiple of n_minibatches ({self.n_minibatches})")

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "rl2") -> RL2Config:
        cfg: RL2Config = config_from_dict(cls, d, where, "rl2")
        return cfg


def check_loop(cfg: Any, algo: str, ints: tuple[str, ...] = (), floats: tuple[str, ...] = ()) -> None:
    """The checks the settings of the project's PPO loops share (``rl2``, ``varibad``), one line each;
    ``ints`` must be >= 1 and ``floats`` finite and >= 0 besides the shared ones."""
    if cfg.algo != algo:
        raise MtrlxError(f"{type(cfg).__name__} is for algo {algo}, got {cfg.algo!r}")
    if cfg.bonus not in RL2_BONUSES:
        raise MtrlxError(f"{algo} bonus must be one of {', '.join(RL2_BONUSES)}, got {cfg.bonus!r}")
    for k in ("steps", "num_envs", "n_steps", "n_minibatches", "n_epochs", "hidden", *ints):
        if int(getattr(cfg, k)) < 1:
            raise MtrlxError(f"{algo} {k} must be >= 1, got {getattr(cfg, k)}")
    for k in ("learning_rate", "beta", "ent_coef", "vf_coef", "max_grad_norm", "clip", *floats):
        v = float(getattr(cfg, k))
        if not (v >= 0 and np.isfinite(v)):
            raise MtrlxError(f"{algo} {k} must be a finite number >= 0, got {v}")
    if not (0 <= cfg.gamma <= 1 and 0 <= cfg.gae_lambda <= 1):
        raise MtrlxError(f"{algo} gamma and gae_lambda must be in [0, 1]")


def config_from_dict(cls: Any, d: dict[str, Any], where: str, algo: str) -> Any:
    """``cls(**d)`` with each value cast to its field's type, then checked; unknown names are one line."""
    names = {f.name for f in fields(cls)}
    bad = sorted(set(d) - names)
    if bad:
        raise MtrlxError(f"{where}: unknown {algo} setting(s) {', '.join(bad)} (known: {', '.join(sorted(names))})")
    try:
        cfg = cls(**{k: type(getattr(cls, k))(v) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise MtrlxError(f"{where}: bad {algo} setting ({e})") from None
    cfg.check()
    return cfg


def _layer(layer: nn.Linear, std: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, std)  # CleanRL's init: small policy logits, unit-scale values
    nn.init.zeros_(layer.bias)
    return layer


class SparseInput(torch.autograd.Function):
    """``Linear(x)`` for an ``x`` given by its non-zero ``(columns, values)``: the forward pass sums
    ~94 weight columns per row (``embedding_bag``, ~6x faster than the dense product of an 880-wide,
    ~11%-full input); the weight gradient is the dense product ``grad^T x`` (``embedding_bag``'s own
    scatter-add backward was slower still)."""

    @staticmethod
    def forward(ctx: Any, idx: torch.Tensor, val: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
                n_in: int) -> torch.Tensor:
        ctx.save_for_backward(idx, val)
        ctx.n_in = n_in
        return F.embedding_bag(idx, weight.t().contiguous(), per_sample_weights=val, mode="sum") + bias

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[Any, ...]:  # type: ignore[override]
        idx, val = ctx.saved_tensors
        x = torch.zeros(idx.shape[0], ctx.n_in, dtype=grad.dtype).scatter_(1, idx, val)
        return None, None, grad.t() @ x, grad.sum(0), None


class RL2Net(nn.Module):
    """observation + previous action -> ReLU layer -> GRU cell -> (policy logits, value).

    The input vector (``encode``: ``features.featurize``'s compact layout, then the previous action)
    is ~89% zeros, so the first layer works from its non-zero entries (``SparseInput``); the PPO
    epochs replay the GRU with ``mtrlx.learned.gru.replay`` (the cell's weights, fewer ops).
    """

    _win_base: torch.Tensor
    _pres_base: torch.Tensor

    def __init__(self, height: int, width: int, crop: int, hidden: int) -> None:
        super().__init__()
        self.height, self.width, self.crop = height, width, crop
        k = crop * crop
        self._bases = (k * N_CATS, k * N_CATS + height, k * N_CATS + height + width,
                       k * N_CATS + height + width + N_CATS)
        self.n_in = self._bases[3] + 4
        self.register_buffer("_win_base", torch.arange(k) * N_CATS, persistent=False)
        self.register_buffer("_pres_base", torch.arange(N_CATS) + self._bases[2], persistent=False)
        self.inp = _layer(nn.Linear(self.n_in, hidden), float(np.sqrt(2)))
        self.gru = nn.GRUCell(hidden, hidden)
        self.pi = _layer(nn.Linear(hidden, 4), 0.01)
        self.v = _layer(nn.Linear(hidden, 1), 1.0)

    def _index(self, window: torch.Tensor, pos: torch.Tensor, present: torch.Tensor,
               prev_action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(columns, values)``, both ``(N, 94)`` at a 9 x 9 window: where ``encode``'s vector is
        non-zero (ascending within a row) and what it holds there."""
        n = window.shape[0]
        b0, b1, _, b3 = self._bases
        idx = torch.cat([window + self._win_base, pos[:, :1] + b0, pos[:, 1:] + b1,
                         self._pres_base.expand(n, -1), (prev_action.clamp(max=3) + b3)[:, None]], dim=1)
        val = torch.cat([torch.ones(n, idx.shape[1] - N_CATS - 1), present.float(),
                         (prev_action < NO_ACTION).float()[:, None]], dim=1)
        return idx, val

    def encode(self, window: torch.Tensor, pos: torch.Tensor, present: torch.Tensor,
               prev_action: torch.Tensor) -> torch.Tensor:
        """``(N, n_in)`` float: ``features.featurize``'s compact vector (the window one-hot, row,
        column, presence flags), then the previous action one-hot (all zero at an episode's start)."""
        idx, val = self._index(window, pos, present, prev_action)
        return torch.zeros(window.shape[0], self.n_in).scatter_(1, idx, val)

    def embed(self, window: torch.Tensor, pos: torch.Tensor, present: torch.Tensor,
              prev_action: torch.Tensor) -> torch.Tensor:
        """``relu(inp(encode(...)))``, without building the mostly-zero input (``SparseInput``)."""
        idx, val = self._index(window, pos, present, prev_action)
        out: torch.Tensor = SparseInput.apply(idx, val, self.inp.weight, self.inp.bias, self.n_in)
        return F.relu(out)

    def core(self, x: torch.Tensor, h: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
        """The next hidden state; ``start`` (float, 1 at an episode's first step) resets it."""
        return self.gru(x, h * (1.0 - start)[:, None])

    def heads(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.pi(h), self.v(h).squeeze(-1)


class RL2Trainer:
    """One run's network, optimizer, env and random state; ``update()`` is one rollout + PPO epochs."""

    algo = "rl2"

    def __init__(self, world: World, cfg: RL2Config) -> None:
        cfg.check()
        self.world, self.cfg = world.train_world(), cfg  # never a held-out variant
        H, W = world.shape
        torch.manual_seed(cfg.seed)
        self.net = RL2Net(H, W, cfg.crop, cfg.hidden)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.learning_rate, eps=1e-5)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.env = RL2Env(world, cfg.num_envs, crop=cfg.crop, bonus=cfg.bonus, beta=cfg.beta, seed=cfg.seed)
        self.env.reset()
        B, T = cfg.num_envs, cfg.n_steps
        self.h = torch.zeros(B, cfg.hidden)
        self.prev_action = torch.full((B,), NO_ACTION, dtype=torch.int64)
        self.start = torch.ones(B)
        self.steps = 0
        self.updates = 0
        self.steps_per_update = B * T
        k = cfg.crop * cfg.crop
        self._buf = {
            "window": torch.zeros(T, B, k, dtype=torch.int64), "pos": torch.zeros(T, B, 2, dtype=torch.int64),
            "present": torch.zeros(T, B, N_CATS, dtype=torch.bool),
            "prev_action": torch.zeros(T, B, dtype=torch.int64), "start": torch.zeros(T, B),
            "action": torch.zeros(T, B, dtype=torch.int64), "logp": torch.zeros(T, B),
            "value": torch.zeros(T, B), "reward": torch.zeros(T, B), "done": torch.zeros(T, B),
        }
        self._stats = np.zeros(4)  # episodes, successes, return sum, length sum (since take_stats)

    # ------------------------------------------------------------------ training
    def _obs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        w, p, pr = self.env.observation()
        return torch.from_numpy(w), torch.from_numpy(p), torch.from_numpy(pr)

    def update(self) -> None:
        cfg, buf, net = self.cfg, self._buf, self.net
        h0 = self.h.clone()
        with torch.no_grad():
            for t in range(cfg.n_steps):
                w, p, pr = self._obs()
                buf["window"][t], buf["pos"][t], buf["present"][t] = w, p, pr
                buf["prev_action"][t], buf["start"][t] = self.prev_action, self.start
                self.h = net.core(net.embed(w, p, pr, self.prev_action), self.h, self.start)
                logits, value = net.heads(self.h)
                logp_all = F.log_softmax(logits, dim=1)
                a = torch.multinomial(logp_all.exp(), 1, generator=self.gen).squeeze(1)
                buf["action"][t], buf["value"][t] = a, value
                buf["logp"][t] = logp_all.gather(1, a[:, None]).squeeze(1)
                out = self.env.step(a.numpy())
                done = torch.from_numpy(out.done)
                buf["reward"][t] = torch.from_numpy(out.reward)
                buf["done"][t] = done.float()
                self.prev_action = torch.where(done, NO_ACTION, a)
                self.start = done.float()
                if out.ended.size:
                    self._stats += (out.ended.size, out.success.sum(), out.ep_return.sum(), out.ep_length.sum())
            w, p, pr = self._obs()
            _, next_value = net.heads(net.core(net.embed(w, p, pr, self.prev_action), self.h, self.start))
            adv = torch.zeros_like(buf["reward"])
            last = torch.zeros(cfg.num_envs)
            for t in reversed(range(cfg.n_steps)):
                nv = next_value if t == cfg.n_steps - 1 else buf["value"][t + 1]
                nonterminal = 1.0 - buf["done"][t]
                delta = buf["reward"][t] + cfg.gamma * nv * nonterminal - buf["value"][t]
                last = delta + cfg.gamma * cfg.gae_lambda * nonterminal * last
                adv[t] = last
            ret = adv + buf["value"]
        self._ppo_epochs(h0, adv, ret)
        self.steps += self.steps_per_update
        self.updates += 1

    def _ppo_epochs(self, h0: torch.Tensor, adv: torch.Tensor, ret: torch.Tensor) -> None:
        cfg, buf, net = self.cfg, self._buf, self.net
        T, B = cfg.n_steps, cfg.num_envs
        per = B // cfg.n_minibatches
        for _ in range(cfg.n_epochs):
            order = torch.randperm(B, generator=self.gen)
            for m in range(cfg.n_minibatches):
                idx = order[m * per:(m + 1) * per]
                x = net.embed(buf["window"][:, idx].reshape(T * per, -1), buf["pos"][:, idx].reshape(T * per, 2),
                              buf["present"][:, idx].reshape(T * per, -1),
                              buf["prev_action"][:, idx].reshape(-1)).view(T, per, -1)
                # truncated BPTT: the GRU replayed over the rollout from its starting state
                hs = replay(net.gru, x, h0[idx], buf["start"][:, idx])
                logits, value = net.heads(hs.view(T * per, -1))
                logp_all = F.log_softmax(logits, dim=1)
                act = buf["action"][:, idx].reshape(-1)
                logp = logp_all.gather(1, act[:, None]).squeeze(1)
                a = adv[:, idx].reshape(-1)
                a = (a - a.mean()) / (a.std() + 1e-8)
                ratio = (logp - buf["logp"][:, idx].reshape(-1)).exp()
                pg = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
                vloss = 0.5 * (value - ret[:, idx].reshape(-1)).pow(2).mean()
                entropy = -(logp_all.exp() * logp_all).sum(1).mean()
                loss = pg + cfg.vf_coef * vloss - cfg.ent_coef * entropy
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
                self.opt.step()

    def take_stats(self) -> dict[str, float]:
        """Training episodes finished since the last call: count, success rate, mean return and length."""
        n, s, r, ln = self._stats
        self._stats = np.zeros(4)
        if n == 0:
            return {"episodes": 0.0, "success": float("nan"), "return": float("nan"), "length": float("nan")}
        return {"episodes": float(n), "success": s / n, "return": r / n, "length": ln / n}

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(tensors, json_values)`` of everything the next update depends on."""
        arrays, values = self.env.state_dict()
        tensors = {"net": self.net.state_dict(), "opt": self.opt.state_dict(), "gen": self.gen.get_state(),
                   "torch_rng": torch.get_rng_state(), "h": self.h, "prev_action": self.prev_action,
                   "start": self.start, "env": {k: torch.from_numpy(v) for k, v in arrays.items()}}
        return tensors, {"env": values, "steps": self.steps, "updates": self.updates,
                         "stats": [float(x) for x in self._stats]}

    def load_state(self, tensors: dict[str, Any], values: dict[str, Any]) -> None:
        try:
            self.net.load_state_dict(tensors["net"])
            self.opt.load_state_dict(tensors["opt"])
            self.gen.set_state(tensors["gen"])
            torch.set_rng_state(tensors["torch_rng"])
            self.h = tensors["h"].clone()
            self.prev_action = tensors["prev_action"].clone()
            self.start = tensors["start"].clone()
            self.env.load_state_dict({k: v.numpy() for k, v in tensors["env"].items()}, values["env"])
            self.steps, self.updates = int(values["steps"]), int(values["updates"])
            self._stats = np.array(values["stats"], dtype=np.float64)
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise MtrlxError(f"checkpoint does not fit this rl2 run ({type(e).__name__}: {str(e)[:200]})") from None

    def recipe(self, train_seconds: float) -> dict[str, Any]:
        return policy_recipe(self.world, self.cfg, self.steps, train_seconds)

    def save_policy(self, path: Path, train_seconds: float) -> dict[str, Any]:
        rec = self.recipe(train_seconds)
        write_zip(path, rec, self.net.state_dict())
        return rec


def policy_recipe(world: World, cfg: RL2Config, steps: int, train_seconds: float) -> dict[str, Any]:
    return {"format": FORMAT_VERSION, "world": world.name, "world_digest": world_digest(world),
            "shape": list(world.shape), "config": asdict(cfg), "trained_steps": int(steps),
            "train_seconds": round(float(train_seconds), 3), "provenance": provenance()}


def train_rl2(world: World, cfg: RL2Config, out: Path,
              progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Train ``cfg.steps`` (rounded up to whole updates) and write the policy file ``out``;
    ``progress(n)`` is told the ``n`` env steps of each update."""
    torch.set_num_threads(1)  # small batches: more threads only contend on a shared machine
    tr = RL2Trainer(world.train_world(), cfg)  # never a held-out variant
    t0 = time.perf_counter()
    while tr.steps < cfg.steps:
        before = tr.steps
        tr.update()
        if progress is not None:
            progress(tr.steps - before)
    return tr.save_policy(out, time.perf_counter() - t0)


def load_rl2_policy(path: Path, world: World) -> tuple[RL2Net, dict[str, Any]]:
    """The network (eval mode) and its recipe; only tensors are read from the file."""
    recipe, state = read_zip(path)
    cfg_d = recipe.get("config")
    if not isinstance(cfg_d, dict) or cfg_d.get("algo") != "rl2":
        raise MtrlxError(f"{path}: not an rl2 policy (algo {cfg_d.get('algo') if isinstance(cfg_d, dict) else None!r})")
    if recipe.get("world_digest") is None:
        raise MtrlxError(f"{path}: rl2 policy without a world digest; retrain it")
    check_recipe_world(path, recipe, world, "rl2")
    cfg = RL2Config.from_dict(cfg_d, str(path))
    net = RL2Net(world.shape[0], world.shape[1], cfg.crop, cfg.hidden)
    try:
        net.load_state_dict(state)
    except RuntimeError as e:
        raise MtrlxError(f"{path}: weights do not fit the recipe ({str(e).splitlines()[0]})") from None
    net.eval()
    return net, recipe
