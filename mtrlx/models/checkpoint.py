"""Checkpoints: a ``state_dict`` (``.pt``, loaded with ``weights_only=True``) plus a JSON beside it
holding the config, the training curve, the SHA-256 of the ``.pt`` and ``io_utils.provenance()``.

Paths: ``runs/<world>/vae_seed<k>.pt`` (+ ``.json``) and ``runs/<world>/rbm_seed<k>.pt`` (+ ``.json``).
Every fault (missing, truncated, edited, or made for another world or VAE) is a one-line DataError.

The ``.pt`` bytes depend only on the weights: ``torch.save`` writes into memory under a fixed
archive name and the bytes go to disk atomically (saving straight into the temp file would write
its random name into the zip), so the same seed and data give the same file and sha256. Each JSON
holds ``world_digest`` (``mtrlx.identity.world_digest``); :func:`check_world` refuses a model
whose world's files have changed since it was trained.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import torch

from mtrlx.errors import DataError
from mtrlx.identity import train_digest
from mtrlx.io_utils import atomic_path, atomic_write_json, check_stored, file_sha256, provenance
from mtrlx.models.rbm import GaussianBernoulliRBM, RBMConfig
from mtrlx.models.vae import MaskedConvVAE, VAEConfig

FORMAT_VERSION = 1


def vae_path(runs: Path, world: str, seed: int) -> Path:
    return Path(runs) / world / f"vae_seed{seed}.pt"


def tuned_vae_path(runs: Path, world: str, seed: int) -> Path:
    """The VAE whose decoder ``train-rbm`` fitted to its RBM's states (the sampler's VAE)."""
    return Path(runs) / world / f"vae_tuned_seed{seed}.pt"


def rbm_path(runs: Path, world: str, seed: int) -> Path:
    return Path(runs) / world / f"rbm_seed{seed}.pt"


def json_path(pt: Path) -> Path:
    return Path(pt).with_suffix(".json")


def sha256(path: Path) -> str:
    return file_sha256(path)


def state_bytes(module: torch.nn.Module) -> bytes:
    """``torch.save`` of the module's ``state_dict`` as bytes that depend only on the weights."""
    buf = io.BytesIO()
    torch.save(module.state_dict(), buf)  # a buffer is written under the fixed name "archive"
    return buf.getvalue()


def _save(module: torch.nn.Module, path: Path, meta: dict[str, Any]) -> None:
    path = Path(path)
    data = state_bytes(module)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    meta = dict(meta, format_version=FORMAT_VERSION, sha256=sha256(path), provenance=provenance())
    atomic_write_json(json_path(path), meta)


def _read(path: Path, kind: str, make_cmd: str) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    path = Path(path)
    jp = json_path(path)
    if not path.exists() or not jp.exists():
        missing = path if not path.exists() else jp
        raise DataError(f"{missing}: {kind} checkpoint not found (make it with `{make_cmd}`)")
    try:
        meta = json.loads(jp.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        raise DataError(f"{jp}: unreadable or truncated {kind} metadata (remake it with `{make_cmd}`)") from None
    if not isinstance(meta, dict) or meta.get("kind") != kind or meta.get("format_version") != FORMAT_VERSION:
        raise DataError(f"{jp}: not an mtrlx {kind} checkpoint of format {FORMAT_VERSION} (remake it with `{make_cmd}`)")
    check_stored(path, f"{kind} checkpoint", DataError)  # its size before it is hashed or decoded
    if meta.get("sha256") != sha256(path):
        raise DataError(f"{path}: checksum differs from {jp.name}: truncated or replaced (remake it with `{make_cmd}`)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise DataError(f"{path}: unreadable {kind} checkpoint ({type(e).__name__})") from None
    if not isinstance(state, dict):
        raise DataError(f"{path}: not a state_dict")
    return meta, state


def check_world(meta: dict[str, Any], world: Any, path: Path, make_cmd: str) -> None:
    """Refuse a model trained on another version of ``world`` (its stored ``world_digest``, the digest
    of the world it was trained on, i.e. of ``world.train_world()``, differs), naming the train
    variants when those are what differ (a model trained on one split, used on another).
    Models written before digests were stored carry none and are accepted."""
    want = meta.get("world_digest")
    if want is not None and want != train_digest(world):
        had = meta.get("train_variants")
        now = list(world.train_world().variant_names) if hasattr(world, "train_world") else None
        if isinstance(had, list) and now is not None and had != now:
            raise DataError(f"{path}: trained on the train variants {', '.join(map(str, had))} but world "
                            f"{world.name} trains on {', '.join(now)} (another split); retrain with `{make_cmd}`")
        raise DataError(f"{path}: trained on a different {meta.get('world', world.name)!r} world (its files "
                        f"changed since); retrain with `{make_cmd}`")


def save_vae(model: MaskedConvVAE, path: Path, *, history: dict[str, Any], extra: dict[str, Any] | None = None) -> None:
    meta = {
        "kind": "vae", "config": model.config.to_dict(), "height": model.height, "width": model.width,
        "history": history, **(extra or {}),
    }
    _save(model, path, meta)


def load_vae(
    path: Path, *, shape: tuple[int, int] | None = None, make_cmd: str = "mtrlx train-vae"
) -> tuple[MaskedConvVAE, dict[str, Any]]:
    meta, state = _read(path, "vae", make_cmd)
    try:
        cfg = VAEConfig.from_dict(meta["config"])
        model = MaskedConvVAE(int(meta["height"]), int(meta["width"]), cfg)
        model.load_state_dict(state, strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise DataError(f"{path}: weights do not match the config in {json_path(path).name} ({type(e).__name__})") from None
    if shape is not None and (model.height, model.width) != tuple(shape):
        raise DataError(
            f"{path}: VAE is for {model.height}x{model.width} maps but the world is {shape[0]}x{shape[1]} "
            f"(remake it with `{make_cmd}`)"
        )
    model.eval()
    return model, meta


def save_rbm(
    rbm: GaussianBernoulliRBM, path: Path, *, config: RBMConfig, history: dict[str, Any],
    extra: dict[str, Any] | None = None,
) -> None:
    meta = {
        "kind": "rbm", "config": config.to_dict(), "n_visible": rbm.n_visible, "n_hidden": rbm.n_hidden,
        "softmax": rbm.softmax, "sigma": rbm.sigma, "history": history, **(extra or {}),
    }
    _save(rbm, path, meta)


def load_rbm(path: Path, *, make_cmd: str = "mtrlx train-rbm") -> tuple[GaussianBernoulliRBM, dict[str, Any]]:
    meta, state = _read(path, "rbm", make_cmd)
    try:
        rbm = GaussianBernoulliRBM(int(meta["n_visible"]), int(meta["n_hidden"]), float(meta["sigma"]),
                                   softmax=bool(meta.get("softmax", False)))
        rbm.load_state_dict(state, strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise DataError(f"{path}: weights do not match the config in {json_path(path).name} ({type(e).__name__})") from None
    return rbm, meta
