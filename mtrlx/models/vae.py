"""The masked convolutional VAE over seen maps (the paper's Section 4, README 'Differences from the paper' and benchmarks/README.md).

Input: the seen map (RGB, unseen cells 0) plus the seen mask as a fourth channel, so that "unseen"
and "seen empty" differ. Output: a full ``(3, H, W)`` map in [0, 1]. The loss weighs only seen
cells, so the decoder fills unseen cells from what the other samples taught it.

Any ``H x W`` works, and the architecture follows from it: the encoder adds stride-2 levels (each
doubling the channels, at most 64) beyond ``enc_channels`` until the coarsest grid is at most
``max_grid`` cells a side, so the dense layer after the convolutions sees about 7 x 7 cells at any
size (28: the two levels of ``enc_channels``, 56: three, 112: four), and the decoder upsamples back
to exactly the encoder's sizes."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mtrlx.errors import MtrlxError


@dataclass
class VAEConfig:
    """Architecture and training hyperparameters of the masked VAE.

    Defaults follow the paper's experimental setup (latent 2, dense 64 tanh, reconstruction sigma 0.1, minibatches
    of 128, Adam) except where an earlier prototype's measurements and our measurements (``benchmarks/model_training.py``,
    ``results/models/README.md``) show the original fails or is too slow for a 5-seed reproduction:

    - ``decoder`` "dense": one linear map from the decoder's hidden layer to every cell's colour.
      The maps are cell grids, not images: each cell's colour is a per-cell fact, and a dense map
      learns a cell seen in only a few samples (Adam scales each weight's step) while costing a
      fraction of the 5x5 upsampling convolutions ("conv", the prototype's fast network), which at 60
      epochs still had goal blocks wrong. Its price: a cell no sample ever saw stays black
      (BW-E at 2000 episodes: 0-1 such cell per seed).
    - ``enc_channels`` (8, 16) with 3x3 stride-2 convolutions instead of 5x5 convs of 64/128
      channels plus max-pooling: the encoder only has to spot marker and goal colours.
    - ``lr`` 3e-3, not 1e-4 (at 1e-4 the original had not converged in 120 epochs); the output bias
      starts at ``out_bias`` -4 so a high rate does not collapse the output to grey (an earlier prototype).
    - ``epochs`` 40 of 2000 samples (the collector's default) instead of 120 of 400.
    - ``VAEConfig.paper()`` is the paper's / original code's network and training as written;
      ``VAEConfig.original()`` is only its encoder (with this dense decoder), kept for the benchmark.
    """

    latent_dim: int = 2
    latent_from_states: bool = True  # see latent_for; train_vae(..., n_states=) applies it
    enc_channels: tuple[int, ...] = (8, 16)
    enc_kernel: int = 3
    downsample: str = "stride"  # "stride" (conv stride 2) or "pool" (conv stride 1 + 2x2 max-pool)
    hidden: int = 64
    dec_kernel: int = 5
    decoder: str = "dense"  # "conv" (upsample + conv per level), "dense" (one linear map to every cell) or "hybrid" (sum of both)
    recon_sigma: float = 0.1
    recon: str = "gauss"  # "gauss" (squared error / sigma^2) or "bce" (Bernoulli cross-entropy on the logits)
    recon_scale: float = 1.0  # weight of the "bce" reconstruction term
    out_bias: float = -4.0
    lr: float = 3e-3
    batch_size: int = 128
    epochs: int = 40
    channels_last: bool = False
    # Extra stride-2 levels until the coarsest grid is <= max_grid a side (None: exactly enc_channels).
    max_grid: int | None = 8
    # Layer norm on the encoder's dense pre-activation: "auto" = on for maps of more than 28 x 28 cells
    # (``uses_enc_norm``), "on", "off".
    enc_norm: str = "auto"

    def latent_for(self, n_states: int | None) -> int:
        """``latent_dim``, or ``n_states`` (the states the data show) where ``latent_from_states``
        and that is more. With 2 dimensions even the mean code of one quad variant's samples decoded
        as a blend (5 of 12 over 3 seeds) and Algorithm 1 never drew one variant at the start; with
        4, map 1.00 and start shares 0.24-0.26. Two states keep the paper's 2."""
        if self.latent_from_states and n_states is not None:
            return max(int(self.latent_dim), int(n_states))
        return int(self.latent_dim)

    def uses_enc_norm(self, height: int, width: int) -> bool:
        """Whether the encoder normalises its dense layer's input to the tanh.

        Why: on 56 x 56 maps with long collection walks (most cells seen) the ReLU features are
        positive almost everywhere and the dense pre-activations reach |27|, so the tanh saturates,
        its gradient vanishes and every map encodes to one point (measured: code std 1e-4, all four
        variants on one code; the RBM then has nothing to separate). Normalising per sample keeps
        the tanh in range. Off at 28 x 28 and below, where the paper's worlds were measured without
        it, so their models are unchanged."""
        return self.enc_norm == "on" or (self.enc_norm == "auto" and height * width > 28 * 28)

    @classmethod
    def paper(cls, **overrides: Any) -> VAEConfig:
        """The paper's / original code's VAE as written: encoder conv 5x5 (64) + 2x2 max-pool, conv
        5x5 (128) + 2x2 max-pool, dense 64 tanh, latent 2 (mean and log-sigma heads); the mirrored
        decoder (dense 64, dense 128 x 7 x 7, upsample + conv 5x5 (64), upsample + conv 5x5 (3),
        sigmoid); Gaussian reconstruction with sigma 0.1; Adam lr 1e-4, minibatches of 128, 120
        epochs. The output bias starts at 0 (the paper states no initialisation)."""
        kw: dict[str, Any] = dict(latent_dim=2, latent_from_states=False, enc_channels=(64, 128), enc_kernel=5,
                                  downsample="pool", hidden=64,
                                  dec_kernel=5, decoder="conv", recon="gauss", recon_sigma=0.1, out_bias=0.0,
                                  lr=1e-4, batch_size=128, epochs=120)
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def original(cls, **overrides: Any) -> VAEConfig:
        """The original code's *encoder* (5x5 convs of 64 and 128 channels with max-pooling) with the
        project's dense decoder; not the paper's network (that is ``paper()``)."""
        kw: dict[str, Any] = dict(enc_channels=(64, 128), enc_kernel=5, downsample="pool", epochs=120)
        kw.update(overrides)
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["enc_channels"] = list(self.enc_channels)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> VAEConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise MtrlxError(f"unknown VAE config key {unknown[0]!r}")
        d = dict(d)
        if "enc_channels" in d:
            d["enc_channels"] = tuple(int(c) for c in d["enc_channels"])
        return cls(**d)

    def validate(self) -> None:
        if self.latent_dim < 1 or self.hidden < 1 or not self.enc_channels or min(self.enc_channels) < 1:
            raise MtrlxError("VAE latent_dim, hidden and enc_channels must be positive")
        if self.enc_kernel % 2 == 0 or self.dec_kernel % 2 == 0:
            raise MtrlxError("VAE kernel sizes must be odd")
        if self.decoder not in ("conv", "dense", "hybrid"):
            raise MtrlxError(f"VAE decoder must be 'conv', 'dense' or 'hybrid', got {self.decoder!r}")
        if self.recon not in ("gauss", "bce"):
            raise MtrlxError(f"VAE recon must be 'gauss' or 'bce', got {self.recon!r}")
        if self.downsample not in ("stride", "pool"):
            raise MtrlxError(f"VAE downsample must be 'stride' or 'pool', got {self.downsample!r}")
        if self.enc_norm not in ("auto", "on", "off"):
            raise MtrlxError(f"VAE enc_norm must be 'auto', 'on' or 'off', got {self.enc_norm!r}")
        if self.max_grid is not None and self.max_grid < 1:
            raise MtrlxError(f"VAE max_grid must be positive or None, got {self.max_grid}")
        if self.recon_sigma <= 0 or self.lr <= 0 or self.batch_size < 1 or self.epochs < 0:
            raise MtrlxError("VAE recon_sigma, lr, batch_size must be positive and epochs >= 0")


def _down(n: int) -> int:
    # Both stride-2 conv (padding k//2) and ceil-mode 2x2 max-pool give ceil(n / 2).
    return (n + 1) // 2


def level_channels(height: int, width: int, config: VAEConfig) -> tuple[int, ...]:
    """Channels of every encoder level for an ``H x W`` map: ``enc_channels``, then doubling levels
    (capped at 64) while the grid is still larger than ``max_grid`` (see the module docstring)."""
    chans = list(config.enc_channels)
    h, w = height, width
    for _ in chans:
        h, w = _down(h), _down(w)
    while config.max_grid is not None and max(h, w) > config.max_grid:
        chans.append(min(2 * chans[-1], max(64, chans[-1])))
        h, w = _down(h), _down(w)
    return tuple(chans)


class MaskedConvVAE(nn.Module):
    """Encoder: conv layers (4 input channels) -> dense tanh -> mean and log-sigma heads.
    Decoder: dense -> dense grid -> (upsample to the encoder's grid + conv) per level -> sigmoid RGB."""

    def __init__(self, height: int, width: int, config: VAEConfig | None = None) -> None:
        super().__init__()
        cfg = config or VAEConfig()
        cfg.validate()
        self.config = cfg
        self.height, self.width = int(height), int(width)
        self.channels = level_channels(self.height, self.width, cfg)
        sizes = [(self.height, self.width)]
        for _ in self.channels:
            h, w = sizes[-1]
            sizes.append((_down(h), _down(w)))
        self.sizes = sizes
        ke, kd = cfg.enc_kernel, cfg.dec_kernel
        enc: list[nn.Module] = []
        cin = 4
        for c in self.channels:
            if cfg.downsample == "stride":
                enc += [nn.Conv2d(cin, c, ke, stride=2, padding=ke // 2), nn.ReLU()]
            else:
                enc += [nn.Conv2d(cin, c, ke, padding=ke // 2), nn.ReLU(), nn.MaxPool2d(2, ceil_mode=True)]
            cin = c
        self.enc_conv = nn.Sequential(*enc)
        hc, wc = sizes[-1]
        flat = self.channels[-1] * hc * wc
        self.enc_fc = nn.Linear(flat, cfg.hidden)
        # Learnable affine: a model saved without the norm then fails to load strictly (a DataError
        # naming the remake command) instead of loading into a network it was not trained in.
        self.enc_norm: nn.Module = nn.LayerNorm(cfg.hidden) if cfg.uses_enc_norm(self.height, self.width) else nn.Identity()
        self.enc_mu = nn.Linear(cfg.hidden, cfg.latent_dim)
        self.enc_logsig = nn.Linear(cfg.hidden, cfg.latent_dim)
        self.dec_fc1 = nn.Linear(cfg.latent_dim, cfg.hidden)
        self.use_conv = cfg.decoder in ("conv", "hybrid")
        self.use_dense = cfg.decoder in ("dense", "hybrid")
        if self.use_conv:
            self.dec_fc2 = nn.Linear(cfg.hidden, flat)
            dec_out = list(reversed(self.channels[:-1])) + [3]
            dec_in = list(reversed(self.channels))
            self.dec_convs = nn.ModuleList(nn.Conv2d(i, o, kd, padding=kd // 2) for i, o in zip(dec_in, dec_out, strict=True))
        if self.use_dense:
            self.dec_dense = nn.Linear(cfg.hidden, 3 * self.height * self.width)
        with torch.no_grad():
            # The data is mostly black: a strongly negative output bias stops the sigmoid outputs
            # starting at grey, where ReLUs die and the decoder collapses to a constant (an earlier prototype).
            if self.use_conv:
                self.dec_convs[-1].bias.fill_(cfg.out_bias)  # type: ignore[operator]  # ModuleList indexing is untyped
            if self.use_dense:
                self.dec_dense.bias.fill_(0.0 if self.use_conv else cfg.out_bias)
                self.dec_dense.weight.mul_(0.1)
        if cfg.channels_last:
            self.to(memory_format=torch.channels_last)  # type: ignore[call-overload]  # torch stubs lack memory_format

    def _input(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x = torch.cat([image, mask.to(image.dtype).unsqueeze(1)], dim=1)
        if self.config.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def encode(self, image: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``image (B, 3, H, W)``, ``mask (B, H, W)`` -> ``(mu, log_sigma)``, each ``(B, D)``."""
        h = self.enc_conv(self._input(image, mask))
        h = torch.tanh(self.enc_norm(self.enc_fc(h.flatten(1))))
        return self.enc_mu(h), self.enc_logsig(h)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """``z (B, D)`` -> maps ``(B, 3, H, W)`` in (0, 1)."""
        return torch.sigmoid(self.decode_logits(z))

    def decode_logits(self, z: torch.Tensor) -> torch.Tensor:
        """``z (B, D)`` -> the pre-sigmoid outputs ``(B, 3, H, W)``."""
        hc, wc = self.sizes[-1]
        h0 = torch.relu(self.dec_fc1(z))
        logits = torch.zeros((), dtype=z.dtype)
        if self.use_conv:
            h = torch.relu(self.dec_fc2(h0)).view(z.shape[0], self.channels[-1], hc, wc)
            n = len(self.dec_convs)
            for i, conv in enumerate(self.dec_convs):
                h = F.interpolate(h, size=self.sizes[n - 1 - i], mode="nearest")
                h = conv(h)
                if i < n - 1:
                    h = torch.relu(h)
            logits = h
        if self.use_dense:
            logits = logits + self.dec_dense(h0).view(z.shape[0], 3, self.height, self.width)
        return logits

    def forward(
        self, image: torch.Tensor, mask: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Returns the decoder *logits* of a reparameterised sample, and ``(mu, log_sigma)``."""
        mu, logsig = self.encode(image, mask)
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype)
        return self.decode_logits(mu + eps * logsig.exp()), mu, logsig


def vae_loss(
    model: MaskedConvVAE, image: torch.Tensor, mask: torch.Tensor, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-batch mean of KL(q(z|x) || N(0, I)) + sum_i m_i ||(y_i - x_i) / sigma||^2; returns (loss, kl, rec)."""
    logits, mu, logsig = model(image, mask, generator)
    m = mask.to(image.dtype).unsqueeze(1)
    cfg = model.config
    if cfg.recon == "bce":
        bce = F.binary_cross_entropy_with_logits(logits, image, reduction="none")
        rec = cfg.recon_scale * (bce * m).flatten(1).sum(1).mean()
    else:
        y = torch.sigmoid(logits)
        rec = (((y - image) * m / cfg.recon_sigma) ** 2).flatten(1).sum(1).mean()
    kl = 0.5 * (mu.pow(2) + (2 * logsig).exp() - 1 - 2 * logsig).sum(1).mean()
    return kl + rec, kl, rec


ProgressFn = Callable[[int, int, dict[str, float]], None]


@dataclass
class TrainHistory:
    epochs: list[int] = field(default_factory=list)
    loss: list[float] = field(default_factory=list)
    kl: list[float] = field(default_factory=list)
    rec: list[float] = field(default_factory=list)
    seconds: float = 0.0
    cpu_seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run a block with ``n`` intra-op threads and denormals flushed, restoring both afterwards.
    One thread: the ops are too short to split, and OpenMP's spin-waiting made two cost 9x the CPU
    (``benchmarks/model_training.py``); denormals from near-zero sigmoids cost another 2x."""
    old = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(old)


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch's global RNG (weight init) and return a generator for shuffling and noise."""
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    g = torch.Generator()
    g.manual_seed(seed + 0x5EED)
    return g


def train_vae(
    dataset: Any,
    config: VAEConfig | None = None,
    seed: int = 0,
    progress: ProgressFn | None = None,
    *,
    on_epoch: Callable[[int, MaskedConvVAE], None] | None = None,
    threads: int | None = 1,
    n_states: int | None = None,
) -> tuple[MaskedConvVAE, dict[str, Any]]:
    """Fit the VAE on a collected ``Dataset`` (or any object with ``images`` uint8 (N,3,H,W) and
    ``masks`` (N,H,W)). ``progress(epoch, epochs, {"loss": ...})`` is called after every epoch and
    ``on_epoch(epoch, model)`` too (used for the reconstruction figure). Same seed, same weights.
    ``threads`` torch threads while training (None: leave as is; see ``torch_threads``).
    ``n_states``: the states the data show (``state_count.count_states``), which sets the latent
    dimension (``VAEConfig.latent_for``); the model's config records the dimension used."""
    cfg = config or VAEConfig()
    if cfg.latent_for(n_states) != cfg.latent_dim:
        cfg = VAEConfig.from_dict({**cfg.to_dict(), "latent_dim": cfg.latent_for(n_states)})
    with torch_threads(threads):
        return _train_vae(dataset, cfg, seed, progress, on_epoch)


def _train_vae(
    dataset: Any, config: VAEConfig | None, seed: int, progress: ProgressFn | None,
    on_epoch: Callable[[int, MaskedConvVAE], None] | None,
) -> tuple[MaskedConvVAE, dict[str, Any]]:
    cfg = config or VAEConfig()
    cfg.validate()
    images = np.asarray(dataset.images)
    masks = np.asarray(dataset.masks)
    if images.ndim != 4 or images.shape[1] != 3 or masks.shape != (images.shape[0], *images.shape[2:]):
        raise MtrlxError(f"VAE data must be images (N,3,H,W) and masks (N,H,W), got {images.shape} / {masks.shape}")
    n = images.shape[0]
    if n == 0:
        raise MtrlxError("VAE data set is empty")
    x_all = torch.from_numpy(images.astype(np.float32) / (255.0 if images.dtype == np.uint8 else 1.0))
    m_all = torch.from_numpy(masks.astype(np.float32))
    g = seed_everything(seed)
    model = MaskedConvVAE(images.shape[2], images.shape[3], cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    hist = TrainHistory()
    t0, c0 = time.perf_counter(), time.process_time()
    bs = min(cfg.batch_size, n)
    model.train()
    for epoch in range(1, cfg.epochs + 1):
        perm = torch.randperm(n, generator=g)
        tot = [0.0, 0.0, 0.0]
        for lo in range(0, n, bs):
            idx = perm[lo:lo + bs]
            loss, kl, rec = vae_loss(model, x_all[idx], m_all[idx], g)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            k = idx.numel()
            tot[0] += float(loss.detach()) * k
            tot[1] += float(kl.detach()) * k
            tot[2] += float(rec.detach()) * k
        vals = [t / n for t in tot]
        if not all(math.isfinite(v) for v in vals):
            raise MtrlxError(f"VAE training diverged at epoch {epoch} (loss {vals[0]}); lower --lr")
        hist.epochs.append(epoch)
        hist.loss.append(vals[0])
        hist.kl.append(vals[1])
        hist.rec.append(vals[2])
        if progress is not None:
            progress(epoch, cfg.epochs, {"loss": vals[0], "kl": vals[1], "rec": vals[2]})
        if on_epoch is not None:
            model.eval()
            on_epoch(epoch, model)
            model.train()
    model.eval()
    hist.seconds = time.perf_counter() - t0
    hist.cpu_seconds = time.process_time() - c0
    return model, hist.to_dict()
