"""The random collector: the documented file, determinism, batch-size independence, no action that
leaves the grid or enters a wall, and one-line DataErrors for broken dataset files."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import WORLDS
from typer.testing import CliRunner

import mtrlx.data.collect as collect_mod
from mtrlx.cli.app import app
from mtrlx.data.collect import collect, dataset_path, load_dataset, save_dataset
from mtrlx.env import BUMP_REWARD, BatchedGridEnv
from mtrlx.errors import DataError
from mtrlx.registry import get_world
from mtrlx.worlds.world import PALETTE, load_world

SMALL = "#.......B\n..#.#....\n.S#.#.R..\n..###....\n.........\n"
KEYS = ("images", "masks", "variants", "lengths", "outcomes")


@pytest.fixture(scope="module")
def cli_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    res = CliRunner().invoke(app, ["collect", "--world", "bw-h", "--episodes", "400", "--seed", "0",
                                   "--runs", str(runs)])
    assert res.exit_code == 0, res.output
    path = runs / "bw-h" / "dataset_seed0.npz"
    assert path.exists() and path == dataset_path(runs, "bw-h", 0)
    assert [p.name for p in (runs / "bw-h").iterdir()] == ["dataset_seed0.npz"]  # no temp files left
    return path


def test_cli_writes_documented_file(cli_dataset: Path) -> None:
    w = get_world("bw-h")
    with np.load(cli_dataset, allow_pickle=False) as z:
        assert sorted(z.files) == sorted(KEYS + ("meta",))
        assert z["images"].dtype == np.uint8 and z["images"].shape == (400, 3, 28, 28)
        assert z["masks"].dtype == np.uint8 and z["masks"].shape == (400, 28, 28)
        assert z["variants"].dtype == np.int64 and z["lengths"].dtype == np.int64
        assert z["outcomes"].dtype == np.int8
        meta = json.loads(str(z["meta"]))
    assert meta["world"] == "bw-h" and meta["config"]["seed"] == 0 and meta["config"]["episodes"] == 400
    assert meta["format_version"] == collect_mod.FORMAT_VERSION and "git_commit" in meta["provenance"]
    ds = load_dataset(cli_dataset, w)
    assert len(ds) == 400
    assert set(np.unique(ds.variants)) == {0, 1}
    assert set(np.unique(ds.masks)) <= {0, 1} and set(np.unique(ds.outcomes)) <= {-1, 0, 1}


def test_cli_dataset_equals_api_same_seed(cli_dataset: Path) -> None:
    a = load_dataset(cli_dataset)
    b = collect("bw-h", 400, 0)
    for k in KEYS:
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes(), k


def test_samples_are_consistent_with_the_world(cli_dataset: Path) -> None:
    w = get_world("bw-h")
    ds = load_dataset(cli_dataset, w)
    assert ((ds.lengths >= 1) & (ds.lengths <= w.max_steps)).all()
    # A timeout lasts exactly max_steps; a goal can end an episode earlier.
    assert (ds.lengths[ds.outcomes == 0] == w.max_steps).all()
    for i in range(0, 400, 37):
        cells = w.cells(int(ds.variants[i]))
        expect = np.moveaxis(PALETTE[cells], -1, 0) * ds.masks[i]
        np.testing.assert_array_equal(ds.images[i], expect)
        # The start window is always seen; the seen set is one connected walk of windows, so
        # at least 21 cells and at most the whole grid.
        assert ds.masks[i][w.start] == 1 and 21 <= ds.masks[i].sum() <= 28 * 28


def test_seeds_differ_and_batch_size_does_not_matter() -> None:
    a = collect("bw-h", 60, 3)
    b = collect("bw-h", 60, 3, batch_size=7)
    c = collect("bw-h", 60, 4)
    for k in KEYS:
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes(), k
    assert a.images.tobytes() != c.images.tobytes()
    # A prefix of a longer collection is the shorter collection.
    d = collect("bw-h", 20, 3)
    np.testing.assert_array_equal(d.images, a.images[:20])


class _Recorder(BatchedGridEnv):
    """Records every step's rewards and positions so that the test can see each collected action."""

    log: list[dict[str, Any]] = []

    def step(self, actions: Any) -> Any:
        out = super().step(actions)
        _Recorder.log.append({"reward": out[1].copy(), "pos": self.pos.copy(), "ret": self.episode_return.copy()})
        return out


@pytest.mark.parametrize("walled", [False, True])
def test_no_collected_action_bumps(walled: bool, make_world: Callable[..., Path],
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    w = load_world(make_world({"v.txt": SMALL, "world.toml": "max_steps = 60\n"})) if walled else get_world("bw-h")
    _Recorder.log = []
    monkeypatch.setattr(collect_mod, "BatchedGridEnv", _Recorder)
    ds = collect(w, 40, 1, batch_size=16)
    assert _Recorder.log
    H, W = w.shape
    for rec in _Recorder.log:
        assert not (rec["reward"] == BUMP_REWARD).any()
        assert ((rec["pos"] >= 0) & (rec["pos"] < [H, W])).all()
        assert np.isin(rec["ret"], [-1.0, 0.0, 1.0]).all()  # no -0.2 component in any return
        assert not (w.variants[0][rec["pos"][:, 0], rec["pos"][:, 1]] == 2).any()  # never on a wall
    assert ((ds.lengths >= 1) & (ds.lengths <= w.max_steps)).all()


# ----------------------------------------------------------------------------- broken files


def _one_line_data_error(path: Path, *match: str) -> None:
    with pytest.raises(DataError) as ei:
        load_dataset(path)
    msg = str(ei.value)
    assert "\n" not in msg and str(path) in msg
    for m in match:
        assert m in msg, msg


def test_broken_dataset_files(cli_dataset: Path, tmp_path: Path) -> None:
    raw = cli_dataset.read_bytes()
    _one_line_data_error(tmp_path / "missing.npz", "not found", "mtrlx collect")
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    _one_line_data_error(tmp_path / "trunc.npz", "truncated")
    (tmp_path / "garbage.npz").write_bytes(b"\x00garbage" * 100)
    _one_line_data_error(tmp_path / "garbage.npz")
    (tmp_path / "empty.npz").write_bytes(b"")
    _one_line_data_error(tmp_path / "empty.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    _one_line_data_error(tmp_path / "other.npz", "not an mtrlx dataset")
    # A well-formed zip whose members are damaged.
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for k in KEYS + ("meta",):
            z.writestr(f"{k}.npy", b"\x93NUMPY junk")
    (tmp_path / "badmembers.npz").write_bytes(buf.getvalue())
    _one_line_data_error(tmp_path / "badmembers.npz")


def test_inconsistent_or_mismatched_dataset(tmp_path: Path) -> None:
    ds = collect("bw-h", 5, 0)
    good = tmp_path / "good.npz"
    save_dataset(ds, good)
    assert len(load_dataset(good, get_world("bw-h"))) == 5
    with pytest.raises(DataError, match="world quad"):
        load_dataset(good, load_world(WORLDS / "quad"))
    bad = tmp_path / "bad.npz"
    np.savez(bad, images=ds.images, masks=ds.masks[:3], variants=ds.variants, lengths=ds.lengths,
             outcomes=ds.outcomes, meta=np.array(json.dumps(ds.meta)))
    _one_line_data_error(bad, "inconsistent")
    np.savez(bad, images=ds.images, masks=ds.masks, variants=np.int64(3), lengths=ds.lengths,
             outcomes=ds.outcomes, meta=np.array(json.dumps(ds.meta)))
    _one_line_data_error(bad)
    np.savez(bad, images=ds.images.astype(np.float64), masks=ds.masks, variants=ds.variants,
             lengths=ds.lengths, outcomes=ds.outcomes, meta=np.array(json.dumps(ds.meta)))
    _one_line_data_error(bad, "images is float64")
    np.savez(bad, images=ds.images, masks=ds.masks, variants=ds.variants, lengths=ds.lengths,
             outcomes=ds.outcomes, meta=np.array("{not json"))
    _one_line_data_error(bad, "metadata")


def test_cli_collect_bad_world_is_one_line(runner: CliRunner, tmp_path: Path) -> None:
    res = runner.invoke(app, ["collect", "--world", "nope", "--episodes", "3", "--runs", str(tmp_path)])
    assert res.exit_code == 2 and "unknown world 'nope'" in res.stderr and "Traceback" not in res.output
    res = runner.invoke(app, ["collect", "--world", "bw-h", "--episodes", "0", "--runs", str(tmp_path)])
    assert res.exit_code == 2 and "episodes" in res.stderr


def test_persistent_walk_sees_marker_and_goal_together_far_more_often() -> None:
    # Why the default collector keeps its last action (CollectConfig docstring): a uniform walk
    # almost never shows BW-H's marker and a goal in one episode, so no model can tie them.
    from mtrlx.data.collect import collect
    from mtrlx.registry import get_world
    from mtrlx.worlds.world import MARKERS

    w = get_world("bw-h")
    diff = w.distinguishing_mask()
    marker = diff & np.isin(w.variants[0], MARKERS)
    goal = diff & ~marker

    def both(persistence: float) -> float:
        ds = collect(w, 600, 3, persistence=persistence)
        m = ds.masks.astype(bool)
        return float(((m & marker).any((1, 2)) & (m & goal).any((1, 2))).mean())

    uniform, persistent = both(0.0), both(0.8)
    assert uniform < 0.05 and persistent > 0.2


def test_persistence_out_of_range_is_refused() -> None:
    from mtrlx.data.collect import collect
    from mtrlx.errors import DataError

    with pytest.raises(DataError, match="persistence"):
        collect("bw-h", 2, 0, persistence=1.0)


def test_two_processes_needing_the_same_missing_output_make_it_once(tmp_path: Path) -> None:
    """The pattern of ``ensure_models``: under ``io_utils.file_lock`` the second process waits, then
    finds the output made and reuses it."""
    import subprocess
    import sys

    out, log = tmp_path / "model.bin", tmp_path / "made.log"
    code = (
        "import os, sys, time\n"
        "from pathlib import Path\n"
        "from mtrlx.io_utils import file_lock\n"
        f"out, log = Path({str(out)!r}), Path({str(log)!r})\n"
        f"with file_lock(Path({str(tmp_path / '.lock')!r})):\n"
        "    if not out.exists():\n"
        "        time.sleep(1.0)  # a slow training\n"
        "        out.write_text('trained')\n"
        "        with open(log, 'a') as f: f.write(f'{os.getpid()}\\n')\n"
    )
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(2)]
    assert [p.wait(timeout=60) for p in procs] == [0, 0]
    assert out.read_text() == "trained" and len(log.read_text().splitlines()) == 1


def test_runs_files_are_refused_by_size_before_decoding(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A dataset (npz) whose members would decode past MTRLX_MAX_RUNS_BYTES is one line, found from
    the zip's directory; so is a file simply too large."""
    import zipfile

    big = tmp_path / "dataset_seed0.npz"
    with zipfile.ZipFile(big, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("images.npy", b"\0" * 2_000_000)  # deflates to a few KB
    monkeypatch.setenv("MTRLX_MAX_RUNS_BYTES", "1000000")
    assert big.stat().st_size < 1_000_000
    with pytest.raises(DataError, match=r"dataset_seed0.npz: dataset \(decoded\) of .* larger than the limit"):
        load_dataset(big)
    monkeypatch.setenv("MTRLX_MAX_RUNS_BYTES", "100")
    with pytest.raises(DataError, match=r"larger than the limit .*MTRLX_MAX_RUNS_BYTES"):
        load_dataset(big)
