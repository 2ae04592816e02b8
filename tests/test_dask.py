"""The Dask executor on a real cluster: a ``distributed.LocalCluster`` of 2 worker processes.

A tiny sweep (one model chain plus agents without models) through the CLI gives the same CSVs as
the local executor, its tasks ran in the workers; a worker killed mid-sweep loses only its task.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# The `dask` extra; CI installs every extra, so this skips only on a machine without it.
pytest.importorskip("distributed", reason="needs the `dask` extra: pip install -e '.[dask]'")
from distributed import Client, LocalCluster  # noqa: E402

import mtrlx.experiments as ex
from mtrlx.experiments.spec import load_experiment


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    # Workers inherit this process's environment (PYTHONPATH included), so they import this tree.
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as c:
        yield c


def _experiment(tmp: Path, name: str, body: str) -> Path:
    f = tmp / f"{name}.toml"
    f.write_text(f'runs = "{tmp / (name + "_runs")}"\nresults = "{tmp / (name + "_res")}"\n' + body)
    return f


TINY = """
worlds = ["bw-e"]
seeds = 1
episodes = 4
figures = false
agents = [
  "random",
  "strl",
  "mtrl0 [samples=2]",
  { name = "bayes", vary = { epsilon = [0.0, 0.2] } },
]
[collect]
episodes = 20
[vae]
epochs = 2
[rbm]
epochs = 2
restarts = 1
"""


def _csvs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((folder / "episodes").glob("*.csv"))}


def test_dask_sweep_equals_local_and_runs_in_workers(cluster: LocalCluster, tmp_path: Path, runner: Any) -> None:
    from mtrlx.cli.app import app

    local = _experiment(tmp_path, "local", TINY)
    dask = _experiment(tmp_path, "dask", TINY)
    res = runner.invoke(app, ["sweep", str(local), "--workers", "1"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["sweep", str(dask), "--executor", "dask", "--scheduler", cluster.scheduler_address])
    assert res.exit_code == 0, res.output
    a, b = _csvs(tmp_path / "local_res"), _csvs(tmp_path / "dask_res")
    assert len(a) == 5 and a == b  # byte-identical episode CSVs
    assert (tmp_path / "local_res" / "sweep.csv").read_bytes() == (tmp_path / "dask_res" / "sweep.csv").read_bytes()
    with Client(cluster.scheduler_address) as client:
        pids = set(client.run(os.getpid).values())
    workers = set()
    for st in (tmp_path / "dask_res" / "episodes").glob("*.stamp.json"):
        w = ex.read_stamp(Path(str(st)[: -len(".stamp.json")]))["worker"]  # type: ignore[index]
        assert w["pid"] in pids and w["pid"] != os.getpid()
        workers.add(w["dask_worker"])
    train = ex.read_stamp(tmp_path / "dask_runs" / "bw-e" / "vae_seed0.pt")
    assert train is not None and train["worker"]["pid"] in pids
    assert workers  # named Dask workers ran the evaluations
    # Resuming on the cluster: everything is fresh, nothing is submitted.
    recs = ex.sweep(load_experiment(dask, executor="dask", scheduler=cluster.scheduler_address), progress=None)
    assert {r["status"] for r in recs} == {"skipped"}


KILL = """
worlds = ["bw-e"]
seeds = 2
episodes = 30
figures = false
agents = [{ name = "strl", vary = { persist = [1, 2, 3] } }]
"""


def test_killed_worker_loses_only_its_task(cluster: LocalCluster, tmp_path: Path) -> None:
    f = _experiment(tmp_path, "kill", KILL)
    exp = load_experiment(f, executor="dask", scheduler=cluster.scheduler_address)
    outcome: dict[str, Any] = {}

    def go() -> None:
        try:
            outcome["records"] = ex.sweep(exp, progress=None)
        except BaseException as e:  # noqa: BLE001 - reported below
            outcome["error"] = e

    th = threading.Thread(target=go)
    th.start()
    killed = None
    with Client(cluster.scheduler_address) as client:
        deadline = time.monotonic() + 60
        while killed is None and th.is_alive() and time.monotonic() < deadline:
            busy = [(w, k) for w, keys in client.processing().items() for k in keys if "evaluate" in str(k)]
            if busy:
                addr, key = busy[0]
                victim = str(key).split("mtrlx evaluate bw-e ", 1)[1].split(" (", 1)[0]  # "seed 1 strl[persist=2]"
                killed = client.run(os.getpid, workers=[addr])[addr]
                os.kill(killed, signal.SIGKILL)  # mid-task: the nanny starts a new worker
            else:
                time.sleep(0.05)
    th.join(120)
    assert killed is not None, "no task was seen running"
    assert not th.is_alive() and "error" not in outcome, outcome.get("error")
    out = tmp_path / "kill_res"
    csvs = sorted((out / "episodes").glob("*.csv"))
    assert len(csvs) == 2 * 3 and not list(out.rglob("*.tmp"))
    import pandas as pd

    table = pd.read_csv(out / "sweep.csv")
    assert len(table) == 6 and table["episodes"].eq(30).all()
    seed, label = victim.removeprefix("seed ").split(" ", 1)
    st = ex.read_stamp(out / "episodes" / f"bw-e__{label}__seed{seed}.csv")
    assert st is not None and st["worker"]["pid"] != killed  # the killed task was redone by another worker
