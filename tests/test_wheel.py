"""The wheel a user installs carries its worlds and experiment files and works from any folder.

Builds the wheel from this checkout, installs it (no dependencies: they come from the environment
running the tests) into a fresh virtual environment, and runs the documented first commands in an
empty folder, far from the checkout.

The dependencies are the running interpreter's, not the base interpreter's: where pytest runs in a
virtual environment, ``system_site_packages`` would show the new one the base Python's packages
(without gymnasium, say), so instead a ``.pth`` file lists the running interpreter's site-packages
folders. A path line adds the folder but runs none of its ``.pth`` files, so this checkout's own
editable install (a ``.pth`` hook there) stays out, and the wheel is what imports.
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from conftest import REPO


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    wheels = tmp / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels)],
        capture_output=True, text=True, cwd=tmp,
    )
    if build.returncode != 0:
        pytest.fail(f"wheel build failed: {build.stderr[-2000:]}")
    env_dir = tmp / "venv"
    venv.create(env_dir, system_site_packages=False, with_pip=True)
    py = env_dir / "bin" / "python"
    own = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, check=True).stdout.strip()
    (Path(own) / "_mtrlx_test_deps.pth").write_text("".join(f"{p}\n" for p in _site_dirs()))
    (whl,) = wheels.glob("mtrlx-*.whl")
    # --ignore-installed: the running environment's editable mtrlx is visible through the .pth, and
    # pip would otherwise call the wheel "already satisfied" and install nothing
    inst = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--ignore-installed", str(whl)],
                          capture_output=True, text=True)
    assert inst.returncode == 0, inst.stderr[-2000:]
    return env_dir


def _site_dirs() -> list[str]:
    """The running interpreter's site-packages folders (its venv's, and any it sees beyond it)."""
    import sysconfig

    paths = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    paths += [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages")]
    return [p for p in dict.fromkeys(paths) if Path(p).is_dir()]


def _run(env_dir: Path, cwd: Path, *args: str, timeout: int = 300) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MTRLX_WORLDS")}
    env["MTRLX_THREADS"] = "1"
    return subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True, env=env, timeout=timeout)


def test_the_installed_package_is_the_wheel_not_the_checkout(installed: Path, tmp_path: Path) -> None:
    p = _run(installed, tmp_path, installed / "bin" / "python", "-c", "import mtrlx; print(mtrlx.__file__)")
    assert p.returncode == 0, p.stderr
    assert str(installed) in p.stdout and str(REPO / "mtrlx") not in p.stdout


def test_worlds_and_gym_ids_from_an_empty_folder(installed: Path, tmp_path: Path) -> None:
    mtrlx = installed / "bin" / "mtrlx"
    p = _run(installed, tmp_path, mtrlx, "worlds", "list")
    assert p.returncode == 0, p.stderr
    names = {line.split()[0] for line in p.stdout.splitlines()[1:] if line.strip()}
    assert {"bw-e", "bw-h", "quad"} <= names
    code = "import gymnasium as gym, mtrlx; o, i = gym.make('mtrlx/BW-H-v0').reset(seed=0); print(o['image'].shape)"
    p = _run(installed, tmp_path, installed / "bin" / "python", "-c", code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "(3, 28, 28)"


def test_collect_evaluate_and_quick_reproduce_from_an_empty_folder(installed: Path, tmp_path: Path) -> None:
    mtrlx = installed / "bin" / "mtrlx"
    p = _run(installed, tmp_path, mtrlx, "collect", "--world", "bw-e", "--episodes", "30", "--seed", "0")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "runs" / "bw-e" / "dataset_seed0.npz").is_file()
    p = _run(installed, tmp_path, mtrlx, "evaluate", "--agent", "oracle", "--world", "bw-e", "--episodes", "20")
    assert p.returncode == 0, p.stderr
    csv = (tmp_path / "results" / "episodes" / "bw-e__oracle__seed0.csv").read_text().splitlines()
    assert len(csv) == 21 and ",success," in csv[1]
    # the committed quick experiment, cut to one world, two rows and tiny budgets: what is tested is
    # that the installed package finds its experiment file and runs it end to end, not the numbers
    p = _run(installed, tmp_path, mtrlx, "reproduce", "--quick", "--workers", "1", "--worlds", "bw-e",
             "--agents", "oracle,mtrl0", "--set", "episodes=3", "--set", "vae.epochs=1", "--set", "rbm.epochs=2",
             "--set", "collect.episodes=100", "--no-figures", timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert list((tmp_path / "results" / "quick" / "episodes").glob("*.csv"))
