"""``collect --explore``: a directed round aimed by the model trained on the dataset.

The random collector (``mtrlx.data.collect``) knows nothing; on large worlds few of its walks see the
marker and the good goal together, and a model can only learn which goal goes with which marker from
samples that show both. A second round uses the model trained on the first: its hypotheses (the
decoded maps of the RBM's states, ``PosteriorSampler.hypotheses``) differ exactly on the cells that
decide the variant (marker and goal sites, as the model currently draws them), so a walker that
keeps going to the nearest such cell it has not yet seen gathers the evidence the model lacks. That
is the paper's exploration idea (look where the model is unsure) used to collect data for the model
rather than to act; the episodes still carry no reward signal and read nothing of the variant files.

The walker itself (``directed_collect``) is data collection and lives in ``mtrlx.data.directed``;
the default pipeline's own round, aimed by the data alone, is ``mtrlx.models.directed``.
"""

from __future__ import annotations

from pathlib import Path

from mtrlx.data.collect import Dataset
from mtrlx.data.directed import _walk, append_datasets, directed_collect, directed_collect_at, disputed_cells
from mtrlx.errors import DataError
from mtrlx.worlds.world import World

# The walker moved to ``mtrlx.data.directed`` (it is data collection, and the models layer's default
# pipeline runs it); its names stay importable from here.
__all__ = ["_walk", "append_datasets", "directed_collect", "directed_collect_at", "disputed_cells", "explore_round"]


def explore_round(runs: Path, world: World, seed: int, episodes: int, **kwargs: object) -> tuple[Path, Dataset]:
    """``mtrlx collect --explore``: append ``episodes`` directed episodes to
    ``runs/<world>/dataset_seed<k>.npz``, aimed by the model trained on that very file (refused in
    one line when the model is missing or was trained on other data). Returns the path and the
    whole new dataset; the model is then stale (its ``dataset_sha256``), so ``train-vae`` retrains."""
    import json

    from mtrlx.data.collect import dataset_path, load_dataset, save_dataset
    from mtrlx.identity import command
    from mtrlx.models.checkpoint import rbm_path, sha256
    from mtrlx.models.sampler import PosteriorSampler

    runs = Path(runs)
    path = dataset_path(runs, world.name, seed)
    first = load_dataset(path, world)
    sampler = PosteriorSampler.load(runs, world, seed, posterior="likelihood")
    rmeta = json.loads(rbm_path(runs, world.name, seed).with_suffix(".json").read_text())
    if rmeta.get("dataset_sha256") not in (None, sha256(path)):
        raise DataError(f"{rbm_path(runs, world.name, seed)}: trained on another dataset than {path.name} "
                        f"(retrain with `{command('train-vae', world, seed, runs)}` before exploring again)")
    cells, _ = sampler.hypotheses()
    more = directed_collect(world, cells, episodes, seed, **kwargs)  # type: ignore[arg-type]
    both = append_datasets(first, more)
    save_dataset(both, path)
    return path, both
