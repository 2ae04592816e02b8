"""``ensure_models``: collect and train, with the default settings, what a ``(world, seed)`` model lacks.

The one place that decides which files a model needs (``dataset_seed<k>.npz``, ``vae_seed<k>``,
``rbm_seed<k>`` and ``vae_tuned_seed<k>``) and in what order they are made (the dataset with the
directed round where the data are thin, ``mtrlx.models.directed``, unless ``directed="off"``): ``evaluate`` (a model
agent with no model yet), ``model-quality --train`` and the benchmarks all call it. A new VAE
always gets a new RBM and tuned decoder, since an RBM belongs to the VAE whose codes it was fitted
to. One trainer per ``(world, seed)``: a second process needing the same model waits on the lock,
then finds the files made (every check is redone under the lock) and trains nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

from mtrlx.data.collect import CollectConfig, dataset_path, save_dataset
from mtrlx.io_utils import file_lock
from mtrlx.models.checkpoint import rbm_path, tuned_vae_path, vae_path
from mtrlx.models.directed import check_mode, collect_for_training, ensure_directed
from mtrlx.models.train import train_rbm_for, train_vae_for
from mtrlx.models.vae import VAEConfig
from mtrlx.worlds.world import World

#: ``bar(description, total)``: a context manager giving an object with ``advance(n)`` and
#: ``update(completed=, total=, status=)`` (the CLI passes its ``LazyProgress``).
Bar = Callable[[str, "float | None"], AbstractContextManager[Any]]


class _Quiet:
    def advance(self, n: float = 1) -> None:
        pass

    def update(self, **kwargs: Any) -> None:
        pass


def _quiet(description: str, total: float | None) -> AbstractContextManager[Any]:
    return nullcontext(_Quiet())


def _epochs(bar: Any, key: str) -> Callable[[int, int, dict[str, float]], None]:
    def cb(done: int, total: int, vals: dict[str, float]) -> None:
        bar.update(completed=done, total=total, status=f"{key} {vals.get(key, float('nan')):.3f}")

    return cb


def ensure_models(
    runs: Path, world: World, seed: int, *, episodes: int | None = None, vae_config: VAEConfig | None = None,
    bar: Bar | None = None, directed: str = "auto",
) -> list[Path]:
    """Make whatever of ``runs/<world>/*seed<k>*`` is missing (``episodes`` random walks, the
    default ``CollectConfig`` count unless given, then the directed round where ``directed``
    (``auto``: the data's own rule; ``off``; ``always``) says; ``vae_config`` for the VAE, the
    default unless given); returns the files written, none when the model was complete."""
    check_mode("directed", directed)
    with file_lock(Path(runs) / world.name / f".train_seed{seed}.lock"):
        return _ensure_locked(Path(runs), world, seed, episodes, vae_config, bar or _quiet, directed)


def _ensure_locked(runs: Path, world: World, seed: int, episodes: int | None, vae_config: VAEConfig | None,
                   bar: Bar, directed: str) -> list[Path]:
    made: list[Path] = []
    dp = dataset_path(runs, world.name, seed)
    vp, rp, tp = vae_path(runs, world.name, seed), rbm_path(runs, world.name, seed), tuned_vae_path(runs, world.name, seed)
    new_vae = not vp.exists()
    record = None
    if not dp.exists():
        n = int(episodes or CollectConfig.episodes)
        with bar(f"collect {world.name}", n) as b:
            save_dataset(collect_for_training(world, n, seed, directed=directed, progress=b.advance), dp)
        made.append(dp)
    elif new_vae:  # a dataset from `mtrlx collect` (or older): the rule is decided before training on it
        with bar(f"directed round? {world.name}", None):
            record, rewritten = ensure_directed(runs, world, seed, directed)
        if rewritten:
            made.append(dp)
    if new_vae:
        with bar(f"train-vae {world.name} seed {seed}", None) as b:
            train_vae_for(runs, world, seed, vae_config, progress=_epochs(b, "loss"), directed=record)
        made.append(vp)
    if new_vae or not rp.exists() or not tp.exists():
        with bar(f"train-rbm {world.name} seed {seed}", None) as b:
            train_rbm_for(runs, world, seed, progress=_epochs(b, "loglik"))
        made += [tp, rp]
    return made


__all__ = ["ensure_models"]
