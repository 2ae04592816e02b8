"""A right model by default: the directed round runs where the data alone say they are thin.

Random walks know nothing of the task, and where the cells that decide the variant lie far apart
(a marker at the start, goals 140 steps down a corridor; 16 goal blocks behind a marker) few walks
see the marker *and* the goal, and some state of the model is a guess. The data show it themselves:
``state_count.unconfirmed_cells`` counts, per state found, the cells where it differs from another
state that no sample fitting it alone saw (``train-rbm`` reports it). Measured against the models'
own quality on 60 random datasets (``results/scaling/thin_data.md``): it flags every wrong model
(7 of 7) and 11 of 53 right ones, and none of the registered worlds' datasets (BW-E, BW-H included).
With two states it cannot fire (a sample that saw a decisive cell in one state's colour fits that
state alone); the wrong models of the hand-made two-variant corridors (docs/robustness.md) were the
decoder tuning's fault (state means too close to be drawn apart, ``models.decoder_spread``), which
more data did not fix.

``thin_reason`` is that rule, read only from the data (never the variant files, their number or
the labels stored beside the samples). ``collect_for_training`` is the default pipeline's
collection: the random round, then, where the rule fires (option ``directed``: ``auto``; ``always``
runs it anyway, ``off`` never), ``DIRECTED_EPISODES`` directed episodes
(``mtrlx.data.directed``) aimed at the cells the data have seen in different colours (the cells
that decide the variant: markers and goals), appended to the dataset. No trained model is needed to
aim it, so the round belongs to collection and every path that trains (``ensure_models``,
``train-vae``, ``reproduce`` and sweeps' collect step) gets the same dataset. The decision and why
go into the dataset's ``meta["directed"]`` and from there into the model's JSON (``directed``).
Where the rule does not fire the samples are the random round's, byte for byte.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mtrlx.data.collect import Dataset, collect, dataset_path, load_dataset, save_dataset
from mtrlx.data.directed import append_datasets, directed_collect_at
from mtrlx.errors import DataError
from mtrlx.models.state_count import StateCount, count_states
from mtrlx.models.state_maps import _observed_cells, informative_mask, variable_cells
from mtrlx.worlds.world import World

#: Values of option ``directed`` (default first).
DIRECTED_MODES: tuple[str, ...] = ("auto", "off", "always")
#: Fewer samples than this that fit a state alone would make the data thin for it. 0: not part of
#: the default rule. Measured (docs/robustness.md): at 50 it flags both hand-made corridors
#: (tests/worlds) on every seed (8-16 such samples per state) and no registered or 28 x 28
#: generated dataset (fewest 151 / 117 at 8 variants; 46 at 16, already flagged), but the round it
#: buys turned no wrong corridor model right (4 of 6 right before and after: their fault was the
#: decoder tuning, not the data; ``models.decoder_spread`` now draws all 6) and one right two-wide corridor model wrong (3 of 4); so it is recorded
#: (``confirming_samples``), not acted on.
MIN_CONFIRMING = 0
#: Directed episodes appended where the rule fires (what ``collect --explore`` suggests, and what
#: fixed the wrong models of ``results/scaling/directed.md``).
DIRECTED_EPISODES = 1000


def check_mode(where: str, mode: str) -> str:
    if mode not in DIRECTED_MODES:
        raise DataError(f"{where} must be one of {', '.join(DIRECTED_MODES)}, got {mode!r}")
    return mode


def confirming_samples(ds: Dataset, info: np.ndarray, found: StateCount) -> list[int]:
    """Per state found, the informative samples that fit it and no other state (on the cells the data
    saw vary): the samples that show the model what that state looks like."""
    var = (found.maps >= 0).any(0)
    if not var.any():
        return [0] * found.n_states
    obs, seen = _observed_cells(ds, np.flatnonzero(info))
    o, s, T = obs[:, var], seen[:, var], found.maps[:, var]
    fits = (((o[:, None] != T[None]) & s[:, None]).sum(2)) == 0  # (n, S)
    alone = fits.sum(1) == 1
    return [int((alone & fits[:, k]).sum()) for k in range(T.shape[0])]


def thin_reason(found: StateCount, confirming: list[int] | None = None, min_confirming: int = MIN_CONFIRMING,
                ) -> str | None:
    """Why the data are thin (one line), or None. Thin: some state found has decisive cells that no
    sample fitting it alone saw (``state_count.unconfirmed_cells``), or (where ``min_confirming`` > 0)
    fewer than ``min_confirming`` samples fit it alone (``confirming_samples``; off by default, see
    ``MIN_CONFIRMING``)."""
    thin = [n for n in found.unconfirmed if n]
    if thin:
        return (f"{len(thin)} of {found.n_states} states rest on guesses at {sum(thin)} cells where they differ "
                "from another state (state_count.unconfirmed_cells)")
    few = [n for n in (confirming or []) if n < min_confirming]
    if few:
        return (f"{len(few)} of {found.n_states} states are shown by fewer than {min_confirming} samples that fit "
                f"them alone (fewest {min(few)})")
    return None


def decide(ds: Dataset, mode: str) -> tuple[bool, dict[str, Any]]:
    """Whether the round runs on ``ds`` under ``mode``, with the record that says why."""
    check_mode("directed", mode)
    rule = "unconfirmed_cells > 0" + (f" or confirming_samples < {MIN_CONFIRMING}" if MIN_CONFIRMING else "")
    rec: dict[str, Any] = {"mode": mode, "rule": rule}
    if mode == "off":
        return False, {**rec, "ran": False, "reason": "turned off (directed = off)"}
    t = time.process_time()
    info = informative_mask(ds.images, ds.masks)
    found = count_states(ds, info) if info.sum() >= 2 else None
    confirming = confirming_samples(ds, info, found) if found is not None else []
    reason = "fewer than 2 samples saw a cell that varies" if found is None else thin_reason(found, confirming)
    rec.update(rule_cpu_s=round(time.process_time() - t, 2), informative=int(info.sum()),
               states_found=found.n_states if found else 0,
               unconfirmed_cells=list(found.unconfirmed) if found else [], confirming_samples=confirming)
    if mode == "always":
        return True, {**rec, "reason": "asked for (directed = always)" + (f"; {reason}" if reason else "")}
    if reason is None:
        return False, {**rec, "ran": False, "reason": "not thin: every state's decisive cells are confirmed"}
    return True, {**rec, "reason": reason}


def directed_round(world: World, ds: Dataset, seed: int, *, mode: str = "auto",
                   episodes: int = DIRECTED_EPISODES) -> Dataset:
    """``ds`` with ``meta["directed"]`` set, and the directed round appended where ``decide`` says so.
    A dataset that already holds a directed round (``collect --explore``, or this one) is left as
    it is (its record kept, or one saying so)."""
    if ds.meta.get("rounds") or isinstance(ds.meta.get("directed"), dict):
        if isinstance(ds.meta.get("directed"), dict):
            return ds
        return _with(ds, {"mode": mode, "ran": False, "reason": "the data already hold a directed round"})
    run, rec = decide(ds, mode)
    if not run:
        return _with(ds, rec)
    t = time.process_time()
    aim = variable_cells(ds.images, ds.masks)
    more = directed_collect_at(world, aim, episodes, seed, persistence=float(ds.meta.get("config", {}).get(
        "persistence", 0.8)), aim=f"the data saw one of {int(aim.sum())} cells in different colours")
    both = append_datasets(ds, more)
    return _with(both, {**rec, "ran": True, "episodes": episodes, "aimed_at_cells": int(aim.sum()),
                        "round_cpu_s": round(time.process_time() - t, 2)})


def _with(ds: Dataset, record: dict[str, Any]) -> Dataset:
    return Dataset(ds.images, ds.masks, ds.variants, ds.lengths, ds.outcomes, {**ds.meta, "directed": record})


def collect_for_training(world: World, episodes: int, seed: int, *, directed: str = "auto",
                         directed_episodes: int = DIRECTED_EPISODES,
                         progress: Callable[[int], None] | None = None) -> Dataset:
    """The default pipeline's dataset: ``episodes`` random episodes, then the directed round where
    the data are thin (module docstring)."""
    check_mode("directed", directed)
    ds = collect(world, episodes, seed, progress=progress)
    return directed_round(world, ds, seed, mode=directed, episodes=directed_episodes)


def ensure_directed(runs: Path, world: World, seed: int, mode: str = "auto",
                    episodes: int = DIRECTED_EPISODES) -> tuple[dict[str, Any], bool]:
    """Before training on ``runs/<world>/dataset_seed<k>.npz``: where the file has no record yet
    (collected by ``mtrlx collect`` or an older version), decide now; where the round runs, the file
    is rewritten with it appended. Returns the record and whether the file was rewritten (a file
    the round leaves as it was is not rewritten, so models trained on it stay fresh)."""
    path = dataset_path(runs, world.name, seed)
    ds = load_dataset(path, world)
    out = directed_round(world, ds, seed, mode=mode, episodes=episodes)
    rewrite = len(out) != len(ds)
    if rewrite:
        save_dataset(out, path)
    return dict(out.meta["directed"]), rewrite


def record_of(ds: Dataset) -> dict[str, Any] | None:
    """The dataset's directed-round record (None: collected without the rule)."""
    rec = ds.meta.get("directed")
    return dict(rec) if isinstance(rec, dict) else None


__all__ = ["DIRECTED_EPISODES", "DIRECTED_MODES", "MIN_CONFIRMING", "check_mode", "confirming_samples", "collect_for_training", "decide", "directed_round",
           "ensure_directed", "record_of", "thin_reason"]
