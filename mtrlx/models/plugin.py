"""The model-plugin contract: how a generative model of maps trains and serves the model agents.

A model is a :class:`ModelPlugin` registered in ``mtrlx.registry.models`` (built-in: ``vae-rbm``,
:mod:`mtrlx.models.builtin`; third parties: an entry point, see ARCHITECTURE.md "Model plugins").
It has two functions and says what it can do:

- ``train(dataset, config, seed, out_dir, world) -> dict``: fit the model to a collected
  :class:`~mtrlx.data.collect.Dataset` and write its artifacts under ``out_dir`` (= ``runs/<world>/``),
  each file named with the seed so seeds never collide. It returns a JSON-able dict: ``files`` (the
  paths it wrote) and anything else worth keeping (losses, times). :func:`train_model` then writes the
  recipe ``runs/<world>/model_<name>_seed<k>.json`` (model, config, seed, dataset sha256, files,
  info): what made the artifacts, so a stamp or a reader can tell them apart.
- ``load(out_dir, world, seed, posterior) -> MapSampler``: the sampler the agents use. A missing or
  stale artifact is a ``DataError`` naming the command that makes it. ``posterior`` is the agents'
  ``--option posterior=`` for models that offer several (``posteriors``), else ``None``.
- ``capabilities``: the optional parts of :class:`MapSampler` it implements, from :data:`CAPABILITIES`.
  An agent that needs one the model lacks says so in one line (:func:`require`).

Numpy in, numpy out everywhere: images ``(B, 3, H, W)`` float32 in [0, 1] (unseen cells 0), masks
``(B, H, W)`` (1 where seen); the caller's ``np.random.Generator`` is the only randomness.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from mtrlx.errors import DataError, MtrlxError, RegistryError

if TYPE_CHECKING:
    from mtrlx.data.collect import Dataset
    from mtrlx.worlds.world import World

#: The default model of every model agent and of ``mtrlx train``.
DEFAULT_MODEL = "vae-rbm"


@runtime_checkable
class MapSampler(Protocol):
    """What every model serves: K full maps per partial map."""

    def sample(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """``(B, k, 3, H, W)`` float32 maps drawn from the model's posterior given each partial map."""
        ...


@runtime_checkable
class Enumerable(Protocol):
    """Capability ``"hypotheses"``: a finite set of whole maps with a prior (``mtrl-bayes`` plans over it)."""

    def hypotheses(self) -> tuple[np.ndarray, np.ndarray]:
        """``cells (S, H, W)`` int palette codes (start as empty) and ``prior (S,)`` summing to 1."""
        ...


@runtime_checkable
class Settling(Protocol):
    """Capability ``"settle"``: posterior probabilities that are all within ``tol`` of 0 or 1 exactly
    when the posterior has settled on one map (``mtrl-info`` replans at once on that map)."""

    def hidden_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, n)`` probabilities: Bernoulli marginals or a categorical posterior."""
        ...


@runtime_checkable
class Differentiable(Protocol):
    """Capability ``"jacobian"``: ``||dz/dx_s||`` per cell, the paper's exploration bonus (``mtrl-alpha``)."""

    def jacobian_norm(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, H, W)`` float32 norm of the latent code's derivative with respect to each cell."""
        ...


#: Capability name -> the protocol a sampler with it satisfies.
CAPABILITIES: dict[str, type] = {"hypotheses": Enumerable, "settle": Settling, "jacobian": Differentiable}

TrainFn = Callable[["Dataset", dict[str, Any], int, Path, "World"], dict[str, Any]]
LoadFn = Callable[[Path, "World", int, "str | None"], MapSampler]


@dataclass(frozen=True)
class ModelPlugin:
    """One generative model of maps (see the module docstring for ``train`` and ``load``)."""

    name: str
    description: str
    train: TrainFn
    load: LoadFn
    #: The config ``train`` gets when none is given (also what ``models list`` shows).
    defaults: Mapping[str, Any] = field(default_factory=dict)
    capabilities: frozenset[str] = frozenset()
    #: Values of the agents' ``posterior`` option this model offers (empty: it has one posterior).
    posteriors: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        bad = sorted(set(self.capabilities) - set(CAPABILITIES))
        if bad:
            raise MtrlxError(f"model {self.name}: unknown capability {bad[0]!r} (known: {', '.join(CAPABILITIES)})")
        if not callable(self.train) or not callable(self.load):
            raise MtrlxError(f"model {self.name}: train and load must be callables")


def get_model(name: str) -> ModelPlugin:
    """The registered model ``name``; a registry entry that is not a ModelPlugin (a plugin with the
    wrong signature) is a one-line RegistryError naming it and its entry point."""
    from mtrlx.registry import models

    obj = models.get(name)
    if callable(obj) and not isinstance(obj, ModelPlugin):
        try:
            obj = obj()  # a factory returning the plugin (entry points may point at one)
        except Exception as e:
            raise RegistryError(f"model {name!r} ({models.target(name)}): factory failed ({type(e).__name__}: {e})") from None
    if not isinstance(obj, ModelPlugin):
        raise RegistryError(f"model {name!r} ({models.target(name)}): not a mtrlx.models.plugin.ModelPlugin "
                            f"(got {type(obj).__name__})")
    return obj


def merge_config(defaults: Mapping[str, Any], given: Mapping[str, Any]) -> dict[str, Any]:
    """``given`` over ``defaults``, one level deep for dict values (``vae={"epochs": 3}`` keeps the
    other VAE defaults), so the recipe records the whole config the model trained with."""
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in defaults.items()}
    for k, v in given.items():
        out[k] = {**out[k], **v} if isinstance(out.get(k), dict) and isinstance(v, Mapping) else v
    return out


def recipe_path(runs: Path, world: str, model: str, seed: int) -> Path:
    return Path(runs) / world / f"model_{model}_seed{seed}.json"


def train_command(model: str, world: str, seed: int, runs: Path) -> str:
    opts = f"--world {world} --seed {seed}" + ("" if Path(runs) == Path("runs") else f" --runs {runs}")
    return f"mtrlx train --model {model} {opts}"


def train_model(
    name: str, world: World | str, seed: int, runs: Path = Path("runs"), config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Train model ``name`` on ``runs/<world>/dataset_seed<k>.npz`` and write its recipe; returns it."""
    from mtrlx.data.collect import dataset_path, load_dataset
    from mtrlx.env import resolve_world

    plugin = get_model(name)
    w = resolve_world(world).train_world()  # a model plugin never sees a held-out variant
    dpath = dataset_path(runs, w.name, seed)
    if not dpath.exists():
        raise DataError(f"{dpath}: dataset not found (run `mtrlx collect --world {w.name} --seed {seed}`"
                        f"{'' if Path(runs) == Path('runs') else f' --runs {runs}'} first)")
    ds = load_dataset(dpath, w)
    cfg = merge_config(plugin.defaults, config or {})
    out_dir = Path(runs) / w.name
    out_dir.mkdir(parents=True, exist_ok=True)
    info = plugin.train(ds, cfg, int(seed), out_dir, w)
    if not isinstance(info, dict):
        raise MtrlxError(f"model {name}: train returned {type(info).__name__}, not a dict")
    return write_recipe(name, w, int(seed), Path(runs), cfg, info)


def write_recipe(name: str, world: World, seed: int, runs: Path, config: Mapping[str, Any],
                 info: Mapping[str, Any]) -> dict[str, Any]:
    """Write ``runs/<world>/model_<name>_seed<k>.json`` for artifacts just trained from
    ``runs/<world>/dataset_seed<k>.npz``; returns the recipe with its own path under ``"recipe"``."""
    from mtrlx.data.collect import dataset_path
    from mtrlx.io_utils import atomic_write_json

    dpath = dataset_path(runs, world.name, seed)
    recipe: dict[str, Any] = {
        "model": name, "world": world.name, "seed": int(seed), "config": dict(config), "dataset": str(dpath),
        "dataset_sha256": hashlib.sha256(dpath.read_bytes()).hexdigest(),
        "files": [str(f) for f in info.get("files", [])],
        "info": {k: v for k, v in info.items() if k != "files"},
    }
    path = recipe_path(runs, world.name, name, seed)
    atomic_write_json(path, recipe)
    recipe["recipe"] = str(path)
    return recipe


def load_model(name: str, world: World, runs: Path, seed: int, posterior: str | None = None) -> MapSampler:
    """The sampler of model ``name`` trained for (world, seed). ``posterior`` is dropped for a model
    with one posterior; a value the model does not offer is an MtrlxError."""
    plugin = get_model(name)
    if plugin.posteriors:
        if posterior is not None and posterior not in plugin.posteriors:
            raise MtrlxError(f"model {name} has no posterior {posterior!r} (its posteriors: {', '.join(plugin.posteriors)})")
    else:
        posterior = None
    sampler = plugin.load(Path(runs) / world.name, world, int(seed), posterior)
    if not isinstance(sampler, MapSampler):
        raise MtrlxError(f"model {name}: load returned {type(sampler).__name__}, which has no sample(images, masks, k, rng)")
    return sampler


def has(sampler: object, capability: str) -> bool:
    return isinstance(sampler, CAPABILITIES[capability])


def require(sampler: object, capability: str, *, agent: str, model: str) -> None:
    """One-line MtrlxError when ``sampler`` lacks ``capability`` that ``agent`` needs."""
    if not has(sampler, capability):
        raise MtrlxError(f"agent {agent} needs the model capability {capability!r}, which model {model} does not "
                         f"provide (`mtrlx models list` shows each model's capabilities)")


__all__ = [
    "CAPABILITIES", "DEFAULT_MODEL", "Differentiable", "Enumerable", "MapSampler", "ModelPlugin", "Settling",
    "get_model", "has", "load_model", "merge_config", "recipe_path", "require", "train_command", "train_model", "write_recipe",
]
