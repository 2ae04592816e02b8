"""Generative models of maps: the masked VAE, the Gaussian-Bernoulli RBM and the posterior sampler."""

from __future__ import annotations

from mtrlx.models.rbm import GaussianBernoulliRBM, RBMConfig, train_rbm
from mtrlx.models.sampler import PosteriorSampler
from mtrlx.models.train import train_models, train_rbm_for, train_vae_for
from mtrlx.models.vae import MaskedConvVAE, VAEConfig, train_vae

__all__ = [
    "GaussianBernoulliRBM", "MaskedConvVAE", "PosteriorSampler", "RBMConfig", "VAEConfig",
    "train_models", "train_rbm", "train_rbm_for", "train_vae", "train_vae_for",
]
