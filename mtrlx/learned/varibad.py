"""VariBAD: a belief over the task learned by a VAE on trajectories, and a PPO policy conditioned on it.

The networks are in :mod:`mtrlx.learned.varibad_net`; this module is the training loop, on the same
env side as RL² (:class:`mtrlx.learned.rl2_env.RL2Env`: integer observations, auto-resetting
episodes, each a new variant drawn from the world's weights, the count bonus) and the same
checkpoint and run machinery (:mod:`mtrlx.learned.runs`). One ``update()``:

1. **rollout**: ``n_steps`` steps of ``num_envs`` episodes; each step the encoder's GRU takes the new
   observation, its belief ``(mu, logvar)`` and the observation go to the policy; every step is also
   written into its episode's trajectory, and each finished episode (its steps, rewards and the map
   it had seen by its end) enters a ring buffer of the last ``vae_buffer`` episodes;
2. **PPO** on the policy alone (``n_epochs`` x ``n_minibatches``, GAE), with the beliefs as the
   rollout computed them: no policy gradient reaches the encoder (the paper's choice);
3. **ELBO**: ``vae_updates`` steps of Adam on the encoder and decoders, each on ``vae_batch`` whole
   episodes from the buffer, the encoder replayed over every step, ``elbo_samples`` steps per episode
   reconstructing the whole episode (seen map and rewards) from a latent drawn from that step's
   posterior, and the KL of every step's posterior to the previous step's (``N(0, I)`` first).

Deviations from the paper, each for a reason:

* one episode per task (the BAMDP horizon ``H+`` is one episode): each episode here draws a new
  variant, as for every agent of the project, so what must be inferred is inferred within it;
* the decoders reconstruct the seen map besides the rewards (the paper's optional state decoder):
  a goal's reward comes once, at an episode's end, while the marker that names it is seen long
  before; a reward-only ELBO gives the encoder almost nothing to learn from on these worlds;
* the policy reuses the beliefs stored at rollout time instead of re-encoding the rollout after the
  ELBO step: PPO's ratio then compares the same inputs, and the policy file stays small;
* the ELBO samples ``elbo_samples`` decision steps per episode (the paper's ``vae_subsample_elbos``)
  rather than every step, to bound its cost.

Randomness: ``torch.manual_seed(seed)`` before the network is built, then one ``torch.Generator``
(actions, minibatches, buffer draws, ELBO steps and latents) and the env's generator; ``state`` /
``load_state`` hold them, the ring buffer and the episodes in flight, so a resumed run continues bit
for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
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
from mtrlx.learned.rl2 import NO_ACTION, check_loop, config_from_dict
from mtrlx.learned.rl2_env import RL2Env
from mtrlx.learned.varibad_buffer import Episodes
from mtrlx.learned.varibad_net import VariBADNet, gaussian_kl, params_of, reward_class
from mtrlx.worlds.world import World

FORMAT_VERSION = 1
_DECODERS = ("map_dec.", "rew_")  # trained, but not needed to act: left out of policy files


@dataclass
class VariBADConfig:
    """Settings of the VariBAD loop; ``num_envs * n_steps`` env steps per update."""

    algo: str = "varibad"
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
    latent: int = 8
    crop: int = 9
    vae_lr: float = 1e-3
    vae_batch: int = 32
    vae_updates: int = 2
    vae_buffer: int = 1024
    elbo_samples: int = 8
    kl_weight: float = 0.1
    decode_map: bool = True

    def check(self) -> None:
        check_loop(self, "varibad", ints=("latent", "vae_batch", "vae_buffer", "elbo_samples"),
                   floats=("vae_lr", "kl_weight"))
        if int(self.vae_updates) < 0:
            raise MtrlxError(f"varibad vae_updates must be >= 0, got {self.vae_updates}")
        if (self.num_envs * self.n_steps) % self.n_minibatches:
            raise MtrlxError(f"varibad num_envs * n_steps must be a multiple of n_minibatches ({self.n_minibatches})")

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "varibad") -> VariBADConfig:
        cfg: VariBADConfig = config_from_dict(cls, d, where, "varibad")
        return cfg


class VariBADTrainer:
    """One run's network, optimizers, env, trajectory buffer and random state (module docstring)."""

    algo = "varibad"

    def __init__(self, world: World, cfg: VariBADConfig) -> None:
        cfg.check()
        # never a held-out variant; and the policy's recipe digest is that of train_world(), which
        # is what the varibad agent checks (world_digest of the world with its split would refuse it)
        self.world, self.cfg = world.train_world(), cfg
        H, W = world.shape
        torch.manual_seed(cfg.seed)
        self.net = VariBADNet(H, W, cfg.crop, cfg.hidden, cfg.latent)
        self.opt = torch.optim.Adam(params_of(self.net, "policy"), lr=cfg.learning_rate, eps=1e-5)
        self.vae_opt = torch.optim.Adam(params_of(self.net, "vae"), lr=cfg.vae_lr)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.env = RL2Env(world, cfg.num_envs, crop=cfg.crop, bonus=cfg.bonus, beta=cfg.beta, seed=cfg.seed,
                          keep_final_seen=True)
        self.env.reset()
        B, T = cfg.num_envs, cfg.n_steps
        self.h = torch.zeros(B, cfg.hidden)
        self.prev_action = torch.full((B,), NO_ACTION, dtype=torch.int64)
        self.bumped = torch.zeros(B, dtype=torch.bool)
        self.start = torch.ones(B)
        self.steps = 0
        self.updates = 0
        self.steps_per_update = B * T
        k = cfg.crop * cfg.crop
        self.episodes = Episodes(B, world.max_steps, k, H * W, cfg.vae_buffer)
        self._buf = {
            "window": torch.zeros(T, B, k, dtype=torch.int64), "pos": torch.zeros(T, B, 2, dtype=torch.int64),
            "present": torch.zeros(T, B, N_CATS, dtype=torch.bool), "belief": torch.zeros(T, B, 2 * cfg.latent),
            "action": torch.zeros(T, B, dtype=torch.int64), "logp": torch.zeros(T, B),
            "value": torch.zeros(T, B), "reward": torch.zeros(T, B), "done": torch.zeros(T, B),
        }
        self._stats = np.zeros(6)  # episodes, successes, return sum, length sum, elbo sum, elbo updates

    def _obs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        w, p, pr = self.env.observation()
        return torch.from_numpy(w), torch.from_numpy(p), torch.from_numpy(pr)

    def _belief_step(self, w: torch.Tensor, p: torch.Tensor, pr: torch.Tensor) -> torch.Tensor:
        net = self.net
        self.h = net.enc_step(net.enc_embed(w, p, pr, self.prev_action, self.bumped), self.h, self.start)
        mu, logvar = net.belief(self.h)
        return torch.cat([mu, logvar], dim=1)

    # ------------------------------------------------------------------ training
    def update(self) -> None:
        cfg, buf, net, eps = self.cfg, self._buf, self.net, self.episodes
        rows = np.arange(cfg.num_envs)
        with torch.no_grad():
            for t in range(cfg.n_steps):
                w, p, pr = self._obs()
                at = self.env.env.t.copy()  # each episode's step index
                belief = self._belief_step(w, p, pr)
                logits, value = net.policy(w, p, pr, belief)
                logp_all = F.log_softmax(logits, dim=1)
                a = torch.multinomial(logp_all.exp(), 1, generator=self.gen).squeeze(1)
                buf["window"][t], buf["pos"][t], buf["present"][t], buf["belief"][t] = w, p, pr, belief
                buf["action"][t], buf["value"][t] = a, value
                buf["logp"][t] = logp_all.gather(1, a[:, None]).squeeze(1)
                cur = eps.cur
                cur["window"][rows, at], cur["pos"][rows, at], cur["present"][rows, at] = w.numpy(), p.numpy(), pr.numpy()
                cur["prev_action"][rows, at], cur["bumped"][rows, at] = self.prev_action.numpy(), self.bumped.numpy()
                cur["action"][rows, at] = a.numpy()
                out = self.env.step(a.numpy())
                assert out.world_reward is not None
                cur["rclass"][rows, at] = reward_class(out.world_reward)
                if out.ended.size:
                    assert out.final_seen is not None
                    eps.finish(out.ended, out.ep_length, out.final_seen)
                    self._stats[:4] += (out.ended.size, out.success.sum(), out.ep_return.sum(), out.ep_length.sum())
                done = torch.from_numpy(out.done)
                buf["reward"][t] = torch.from_numpy(out.reward)
                buf["done"][t] = done.float()
                moved = torch.from_numpy(self.env.env.pos.copy()) != p
                self.bumped = ~moved.any(1) & ~done
                self.prev_action = torch.where(done, NO_ACTION, a)
                self.start = done.float()
            w, p, pr = self._obs()
            h_keep = self.h
            _, next_value = net.policy(w, p, pr, self._belief_step(w, p, pr))
            self.h = h_keep  # the bootstrap's encoder step is redone by the next rollout
            adv = torch.zeros_like(buf["reward"])
            last = torch.zeros(cfg.num_envs)
            for t in reversed(range(cfg.n_steps)):
                nv = next_value if t == cfg.n_steps - 1 else buf["value"][t + 1]
                nonterminal = 1.0 - buf["done"][t]
                delta = buf["reward"][t] + cfg.gamma * nv * nonterminal - buf["value"][t]
                last = delta + cfg.gamma * cfg.gae_lambda * nonterminal * last
                adv[t] = last
            ret = adv + buf["value"]
        self._ppo_epochs(adv, ret)
        for _ in range(cfg.vae_updates):
            if eps.filled >= cfg.vae_batch:
                self._elbo_step()
        self.steps += self.steps_per_update
        self.updates += 1

    def _ppo_epochs(self, adv: torch.Tensor, ret: torch.Tensor) -> None:
        cfg, buf, net = self.cfg, self._buf, self.net
        n = cfg.n_steps * cfg.num_envs
        per = n // cfg.n_minibatches
        flat = {k: v.reshape(n, *v.shape[2:]) for k, v in buf.items()}
        adv, ret = adv.reshape(-1), ret.reshape(-1)
        params = params_of(net, "policy")
        for _ in range(cfg.n_epochs):
            order = torch.randperm(n, generator=self.gen)
            for m in range(cfg.n_minibatches):
                idx = order[m * per:(m + 1) * per]
                logits, value = net.policy(flat["window"][idx], flat["pos"][idx], flat["present"][idx],
                                           flat["belief"][idx])
                logp_all = F.log_softmax(logits, dim=1)
                logp = logp_all.gather(1, flat["action"][idx, None]).squeeze(1)
                a = adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8)
                ratio = (logp - flat["logp"][idx]).exp()
                pg = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
                vloss = 0.5 * (value - ret[idx]).pow(2).mean()
                entropy = -(logp_all.exp() * logp_all).sum(1).mean()
                loss = pg + cfg.vf_coef * vloss - cfg.ent_coef * entropy
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.opt.step()

    def _elbo_step(self) -> None:
        cfg, net, eps = self.cfg, self.net, self.episodes
        E = cfg.vae_batch
        pick = torch.randint(eps.filled, (E,), generator=self.gen).numpy()
        lens = torch.from_numpy(eps.ring_len[pick])
        L = int(lens.max())
        ring = eps.ring

        def take(f: str) -> torch.Tensor:  # (L, E, ...) time-major, as the GRU replay wants it
            return torch.from_numpy(ring[f][pick, :L]).transpose(0, 1).contiguous()

        window, pos, present = take("window"), take("pos"), take("present")
        x = net.enc_embed(window.reshape(L * E, -1), pos.reshape(L * E, 2), present.reshape(L * E, -1),
                          take("prev_action").reshape(-1), take("bumped").reshape(-1)).view(L, E, -1)
        start = torch.zeros(L, E)
        start[0] = 1.0
        hs = replay(net.enc_gru, x, torch.zeros(E, cfg.hidden), start)
        mu, logvar = net.belief(hs)  # (L, E, latent)
        valid = (torch.arange(L)[:, None] < lens[None, :]).float()  # (L, E)
        mu0 = torch.cat([torch.zeros(1, E, cfg.latent), mu[:-1]])
        lv0 = torch.cat([torch.zeros(1, E, cfg.latent), logvar[:-1]])
        kl = (gaussian_kl(mu, logvar, mu0, lv0) * valid).sum(0) / lens
        S = cfg.elbo_samples
        ts = (torch.rand(S, E, generator=self.gen) * lens[None, :]).long()  # decision steps to decode from
        cols = torch.arange(E).expand(S, E)
        m = mu[ts, cols] + (0.5 * logvar[ts, cols]).exp() * torch.randn(S, E, cfg.latent, generator=self.gen)
        nll = net.reward_nll(m, pos.transpose(0, 1), take("action").transpose(0, 1), take("rclass").transpose(0, 1),
                             valid.t())  # (S, E)
        if cfg.decode_map:
            seen = torch.from_numpy(eps.ring_map[pick])
            nll = nll + net.map_nll(m.reshape(S * E, -1), seen.repeat(S, 1)).view(S, E)
        loss = nll.mean() + cfg.kl_weight * kl.mean()
        self.vae_opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(params_of(net, "vae"), cfg.max_grad_norm * 10)
        self.vae_opt.step()
        self._stats[4:] += (loss.item(), 1.0)

    def take_stats(self) -> dict[str, float]:
        """Training episodes finished since the last call (count, success, return, length) and the
        mean ELBO loss of the VAE steps since then (``elbo``)."""
        n, s, r, ln, el, ne = self._stats
        self._stats = np.zeros(6)
        nan = float("nan")
        out = {"episodes": float(n), "success": float(s / n) if n else nan,
               "return": float(r / n) if n else nan, "length": float(ln / n) if n else nan}
        out["elbo"] = el / ne if ne else nan
        return out

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(tensors, json_values)`` of everything the next update depends on."""
        arrays, values = self.env.state_dict()
        tensors = {"net": self.net.state_dict(), "opt": self.opt.state_dict(), "vae_opt": self.vae_opt.state_dict(),
                   "gen": self.gen.get_state(), "torch_rng": torch.get_rng_state(), "h": self.h,
                   "prev_action": self.prev_action, "bumped": self.bumped, "start": self.start,
                   "env": {k: torch.from_numpy(v) for k, v in arrays.items()},
                   "episodes": {k: torch.from_numpy(v) for k, v in self.episodes.state().items()}}
        return tensors, {"env": values, "steps": self.steps, "updates": self.updates,
                         "stats": [float(x) for x in self._stats]}

    def load_state(self, tensors: dict[str, Any], values: dict[str, Any]) -> None:
        try:
            self.net.load_state_dict(tensors["net"])
            self.opt.load_state_dict(tensors["opt"])
            self.vae_opt.load_state_dict(tensors["vae_opt"])
            self.gen.set_state(tensors["gen"])
            torch.set_rng_state(tensors["torch_rng"])
            self.h = tensors["h"].clone()
            self.prev_action = tensors["prev_action"].clone()
            self.bumped = tensors["bumped"].clone()
            self.start = tensors["start"].clone()
            self.env.load_state_dict({k: v.numpy() for k, v in tensors["env"].items()}, values["env"])
            self.episodes.load({k: v.numpy() for k, v in tensors["episodes"].items()})
            self.steps, self.updates = int(values["steps"]), int(values["updates"])
            self._stats = np.array(values["stats"], dtype=np.float64)
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise MtrlxError(f"checkpoint does not fit this varibad run ({type(e).__name__}: {str(e)[:200]})") from None

    def recipe(self, train_seconds: float) -> dict[str, Any]:
        return {"format": FORMAT_VERSION, "world": self.world.name, "world_digest": world_digest(self.world),
                "shape": list(self.world.shape), "config": asdict(self.cfg), "trained_steps": int(self.steps),
                "train_seconds": round(float(train_seconds), 3), "provenance": provenance()}

    def save_policy(self, path: Path, train_seconds: float) -> dict[str, Any]:
        rec = self.recipe(train_seconds)
        state = {k: v for k, v in self.net.state_dict().items() if not k.startswith(_DECODERS)}
        write_zip(path, rec, state)
        return rec


def train_varibad(world: World, cfg: VariBADConfig, out: Path,
                  progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Train ``cfg.steps`` (rounded up to whole updates) and write the policy file ``out``;
    ``progress(n)`` is told the ``n`` env steps of each update."""
    torch.set_num_threads(1)  # small batches: more threads only contend on a shared machine
    tr = VariBADTrainer(world.train_world(), cfg)  # never a held-out variant
    t0 = time.perf_counter()
    while tr.steps < cfg.steps:
        before = tr.steps
        tr.update()
        if progress is not None:
            progress(tr.steps - before)
    return tr.save_policy(out, time.perf_counter() - t0)


def load_varibad_policy(path: Path, world: World) -> tuple[VariBADNet, dict[str, Any]]:
    """The network (eval mode; encoder and policy, no decoders) and its recipe; only tensors are read."""
    recipe, state = read_zip(path)
    cfg_d = recipe.get("config")
    if not isinstance(cfg_d, dict) or cfg_d.get("algo") != "varibad":
        raise MtrlxError(f"{path}: not a varibad policy (algo {cfg_d.get('algo') if isinstance(cfg_d, dict) else None!r})")
    if recipe.get("world_digest") is None:
        raise MtrlxError(f"{path}: varibad policy without a world digest; retrain it")
    check_recipe_world(path, recipe, world, "varibad")
    cfg = VariBADConfig.from_dict(cfg_d, str(path))
    net = VariBADNet(world.shape[0], world.shape[1], cfg.crop, cfg.hidden, cfg.latent)
    try:
        missing, unexpected = net.load_state_dict(state, strict=False)
    except RuntimeError as e:
        raise MtrlxError(f"{path}: weights do not fit the recipe ({str(e).splitlines()[0]})") from None
    if unexpected or any(not k.startswith(_DECODERS) for k in missing):
        raise MtrlxError(f"{path}: weights do not fit the recipe (missing {missing[:3]}, unexpected {unexpected[:3]})")
    net.eval()
    return net, recipe
