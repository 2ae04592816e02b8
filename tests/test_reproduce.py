"""reproduce: resume logic with injected fast fake steps, plus one real ``--quick`` run end to end."""

from __future__ import annotations

import csv
import hashlib
import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from conftest import WORLDS

import mtrlx.experiments as rp
import mtrlx.experiments.runner as rp_runner
from mtrlx.errors import MtrlxError
from mtrlx.experiments import ReproduceConfig, Task, reproduce
from mtrlx.experiments import fingerprint as fp
from mtrlx.io_utils import atomic_path, atomic_write_text

CALLS: Counter[str] = Counter()


class Boom(Exception):
    pass


def _key(task: Task) -> str:
    return task.label()


def fake_collect(task: Task, cfg: ReproduceConfig) -> dict[str, Any]:
    CALLS[_key(task)] += 1
    atomic_write_text(task.output, f"dataset {task.world} {task.seed} {task.config['episodes']}\n")
    return {}


def fake_train(task: Task, cfg: ReproduceConfig) -> dict[str, Any]:
    CALLS[_key(task)] += 1
    # The output depends on the inputs' content, like a real trainer's.
    digest = hashlib.sha256(b"".join(Path(p).read_bytes() for p in task.inputs)).hexdigest()
    atomic_write_text(task.output, f"{task.step} {json.dumps(dict(task.config), sort_keys=True)} {digest}\n")
    return {}


FAIL_ON: dict[str, Any] = {}


def fake_evaluate(task: Task, cfg: ReproduceConfig) -> dict[str, Any]:
    CALLS[_key(task)] += 1
    n = int(task.config["episodes"])
    rng = np.random.default_rng([int(task.seed or 0), len(str(task.agent))])
    outcome = rng.choice(["success", "failure", "timeout"], n)
    fr = np.where(outcome == "success", 1.0, np.where(outcome == "failure", -1.0, 0.0))
    df = pd.DataFrame({
        "world": task.world, "agent": task.agent, "seed": task.seed, "episode": np.arange(n),
        "variant": rng.integers(0, 2, n), "variant_name": "A", "steps": rng.integers(10, 200, n),
        "outcome": outcome, "final_reward": fr, "return": fr - 0.2,
    })
    with atomic_path(task.output) as tmp:
        # Half a file, then (maybe) an interruption: the atomic write must leave nothing behind.
        tmp.write_text(df.iloc[: n // 2].to_csv(index=False))
        if FAIL_ON.get("label") == _key(task) and FAIL_ON.get("left", 0) > 0:
            FAIL_ON["left"] -= 1
            raise FAIL_ON["exc"]
        tmp.write_text(df.to_csv(index=False))
    return {}


def fake_figures(task: Task, cfg: ReproduceConfig) -> dict[str, Any]:
    CALLS[_key(task)] += 1
    with atomic_path(task.output) as tmp:
        tmp.write_bytes(b"\x89PNG fake")
    return {}


FAKES = {"collect": fake_collect, "train-vae": fake_train, "train-rbm": fake_train, "evaluate": fake_evaluate,
         "figures": fake_figures}
AGENTS = ("random", "strl", "mtrl0", "bayes")


@pytest.fixture(autouse=True)
def _reset(monkeypatch: pytest.MonkeyPatch) -> None:
    CALLS.clear()
    FAIL_ON.clear()
    # The git commit is part of provenance.json (so of the report's input): a commit landing
    # between two runs of a test would rightly redo the report. Pin it.
    pinned = lambda: {"git_commit": "pinned", "mtrlx": "test"}  # noqa: E731
    monkeypatch.setattr(rp_runner, "provenance", pinned)


def cfg(tmp_path: Path, **kw: Any) -> ReproduceConfig:
    base: dict[str, Any] = dict(worlds=("bw-e", "bw-h"), agents=AGENTS, seeds=2, episodes=12, workers=1,
                                runs=tmp_path / "runs", results=tmp_path / "results")
    base.update(kw)
    return ReproduceConfig(**base)


def n_tasks(c: ReproduceConfig) -> int:
    chains, finals = rp.plan(c)
    return sum(map(len, chains)) + len(finals)


def statuses(records: list[dict[str, Any]]) -> Counter[str]:
    return Counter(r["status"] for r in records)


def done_labels(records: list[dict[str, Any]]) -> set[str]:
    out = set()
    for r in records:
        if r["status"] == "done":
            parts = [r["step"], r["world"]] + ([f"seed {r['seed']}"] if r["seed"] is not None else []) + \
                ([r["agent"]] if r["agent"] else []) + ([Path(r["output"]).name] if r["step"] == "figures" else [])
            out.add(" ".join(parts))
    return out


def test_plan_shape(tmp_path: Path) -> None:
    c = cfg(tmp_path)
    chains, finals = rp.plan(c)
    assert len(chains) == 2 * 2  # worlds x seeds
    assert [t.step for t in chains[0]] == ["collect", "train-vae", "train-rbm"] + ["evaluate"] * len(AGENTS)
    assert [t.output.name for t in finals] == [
        "bw-e_variants.png", "bonus_bw-e.png", "bw-h_variants.png", "bonus_bw-h.png", "path_bw-h_mtrl0.png",
        "REPORT.md"]
    mtrl0 = next(t for t in chains[0] if t.agent == "mtrl0")
    assert finals[1].inputs == mtrl0.inputs  # model figures use the first seed's models
    ev = {t.agent: t for t in chains[0] if t.step == "evaluate"}
    assert ev["mtrl0"].inputs and not ev["random"].inputs  # only model agents depend on training
    # Seeds are seed .. seed + seeds - 1, and every agent of a chain shares its seed.
    c2 = cfg(tmp_path, seed=10, seeds=3)
    assert sorted({t.seed for ch in rp.plan(c2)[0] for t in ch}) == [10, 11, 12]


def test_run_then_rerun_skips_everything(tmp_path: Path) -> None:
    c = cfg(tmp_path)
    recs = reproduce(c, progress=None, steps=FAKES)
    total = n_tasks(c)
    assert statuses(recs) == {"done": total}
    assert all(v == 1 for v in CALLS.values())
    res = tmp_path / "results"
    for name in ("REPORT.md", "summary.csv", "table_reward.csv", "table_length.csv", "timings.csv",
                 "provenance.json"):
        assert (res / name).exists(), name
    report_bytes = (res / "REPORT.md").read_bytes()
    CALLS.clear()
    recs = reproduce(c, progress=None, steps=FAKES)
    assert statuses(recs) == {"skipped": total}
    assert not CALLS
    assert (res / "REPORT.md").read_bytes() == report_bytes
    rows = list(csv.DictReader((res / "timings.csv").open()))
    assert len(rows) == total + 1 and rows[-1]["step"] == "total"
    assert {r["status"] for r in rows[:-1]} == {"skipped"}
    # a skipped step still shows what it cost when it was done
    assert all(float(r["original_seconds"]) >= 0 for r in rows[:-1])
    prov = json.loads((res / "provenance.json").read_text())
    assert prov["seeds"] == [0, 1] and prov["config"]["agents"] == list(AGENTS)
    assert "git_commit" in prov["software"] and set(prov["world_digests"]) == {"bw-e", "bw-h"}


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), Boom("disk on fire")])
def test_interrupt_loses_nothing_and_redoes_nothing(tmp_path: Path, exc: BaseException) -> None:
    c = cfg(tmp_path)
    victim = "evaluate bw-h seed 0 mtrl0"
    FAIL_ON.update(label=victim, left=1, exc=exc)
    with pytest.raises(type(exc)):
        reproduce(c, progress=None, steps=FAKES)
    out = rp.episodes_csv_path(c.results, "bw-h", "mtrl0", 0)
    assert not out.exists() and not rp.stamp_path(out).exists()  # nothing half-written
    assert not list(tmp_path.rglob("*.tmp"))
    finished_before = {k for k, v in CALLS.items() if k != victim}
    # timings.csv of the interrupted run lists what finished
    rows = list(csv.DictReader((c.results / "timings.csv").open()))
    assert rows[-1]["status"].startswith("interrupted") and len(rows) - 1 == len(finished_before)
    CALLS.clear()
    recs = reproduce(c, progress=None, steps=FAKES)
    # The rerun does exactly what was left: the victim and everything after it; nothing twice.
    assert CALLS[victim] == 1
    assert not (set(CALLS) & finished_before)
    assert all(v == 1 for v in CALLS.values())
    assert len(CALLS) + len(finished_before) == n_tasks(c) - 1  # the report step is not a fake
    assert statuses(recs)["done"] == len(CALLS) + 1
    assert len(pd.read_csv(out)) == c.episodes


def _changed(tmp_path: Path, **kw: Any) -> set[str]:
    reproduce(cfg(tmp_path), progress=None, steps=FAKES)
    CALLS.clear()
    recs = reproduce(cfg(tmp_path, **kw), progress=None, steps=FAKES)
    assert done_labels(recs) - {"report all"} == set(CALLS)
    return set(CALLS)


def test_changed_vae_config_redoes_training_and_model_agents_only(tmp_path: Path) -> None:
    redone = _changed(tmp_path, vae={"epochs": 7})
    expect = {f"{s} {w} seed {k}" for s in ("train-vae", "train-rbm") for w in ("bw-e", "bw-h") for k in (0, 1)}
    expect |= {f"evaluate {w} seed {k} mtrl0" for w in ("bw-e", "bw-h") for k in (0, 1)}
    # and the model figures (drawn from the first seed's models)
    expect |= {"figures bw-e seed 0 bonus_bw-e.png", "figures bw-h seed 0 bonus_bw-h.png",
               "figures bw-h seed 0 mtrl0 path_bw-h_mtrl0.png"}
    assert redone == expect


def test_changed_episodes_redoes_evaluation_only(tmp_path: Path) -> None:
    redone = _changed(tmp_path, episodes=13)
    assert redone == {f"evaluate {w} seed {k} {a}" for w in ("bw-e", "bw-h") for k in (0, 1) for a in AGENTS}


def test_changed_agent_options_redo_that_agent_only(tmp_path: Path) -> None:
    agents = tuple("strl[epsilon=0.2]" if a == "strl" else a for a in AGENTS)
    redone = _changed(tmp_path, agents=agents)
    # A row with options is its own file (and an option equal to the default is no option at all).
    assert redone == {f"evaluate {w} seed {k} strl[epsilon=0.2]" for w in ("bw-e", "bw-h") for k in (0, 1)}
    assert (tmp_path / "results" / "episodes" / "bw-e__strl[epsilon=0.2]__seed0.csv").exists()
    CALLS.clear()
    reproduce(cfg(tmp_path, agents=tuple("strl[epsilon=0.1]" if a == "strl" else a for a in AGENTS)),
              progress=None, steps=FAKES)
    assert not CALLS  # strl [epsilon=0.1] is strl


def test_more_seeds_and_fewer_agents(tmp_path: Path) -> None:
    redone = _changed(tmp_path, seeds=3)
    assert {lab.split(" seed ")[1][0] for lab in redone} == {"2"}
    CALLS.clear()
    recs = reproduce(cfg(tmp_path, seeds=3, agents=("random", "bayes")), progress=None, steps=FAKES)
    assert not CALLS  # a subset of what exists: nothing to do, and no training when no agent needs it
    assert {r["step"] for r in recs} == {"evaluate", "figures", "report"}
    # the report covers exactly this config's files, not the older ones in the same folder
    summary = pd.read_csv(tmp_path / "results" / "summary.csv")
    assert set(summary["agent"]) == {"random", "bayes"} and set(summary["seeds"]) == {3}


def test_force_and_exact_posterior(tmp_path: Path) -> None:
    reproduce(cfg(tmp_path), progress=None, steps=FAKES)
    CALLS.clear()
    reproduce(cfg(tmp_path, force=("train-vae",)), progress=None, steps=FAKES)
    # forced training reproduces the same bytes (the fakes are deterministic): downstream stays
    assert {k.split(" ")[0] for k in CALLS} == {"train-vae"} and len(CALLS) == 4
    with pytest.raises(MtrlxError, match="unknown step"):
        reproduce(cfg(tmp_path, force=("trian",)), progress=None, steps=FAKES)
    # a model agent on the exact posterior needs no training
    c = cfg(tmp_path, agents=("mtrl0[posterior=exact]",))
    assert {t.step for ch in rp.plan(c)[0] for t in ch} == {"evaluate"}


def test_tampered_output_is_redone_and_downstream_follows_content(tmp_path: Path) -> None:
    c = cfg(tmp_path, worlds=("bw-e",), seeds=1)
    reproduce(c, progress=None, steps=FAKES)
    ds = c.runs / "bw-e" / "dataset_seed0.npz"
    original = ds.read_text()
    # Same content rewritten by the step: only that step reruns (downstream identity unchanged).
    ds.write_text("garbage\n")
    CALLS.clear()
    reproduce(c, progress=None, steps=FAKES)
    assert set(CALLS) == {"collect bw-e seed 0"} and ds.read_text() == original
    # A removed stamp (e.g. killed between output and stamp) reruns that step alone, too.
    rp.stamp_path(c.runs / "bw-e" / "vae_seed0.pt").unlink()
    CALLS.clear()
    reproduce(c, progress=None, steps=FAKES)
    assert set(CALLS) == {"train-vae bw-e seed 0"}


def test_world_change_redoes_its_world(tmp_path: Path) -> None:
    import shutil

    wdir = tmp_path / "mine"
    shutil.copytree(WORLDS / "bw-e", wdir)
    c = cfg(tmp_path, worlds=(str(wdir),), seeds=1, agents=("random",), figures=False)
    reproduce(c, progress=None, steps=FAKES)
    assert set(CALLS) == {"evaluate mine seed 0 random"}
    CALLS.clear()
    reproduce(c, progress=None, steps=FAKES)
    assert not CALLS
    f = sorted(wdir.glob("*.txt"))[0]
    lines = f.read_text().splitlines()
    lines[10] = "#" + lines[10][1:]  # a wall: the episodes change
    f.write_text("\n".join(lines) + "\n")
    reproduce(c, progress=None, steps=FAKES)
    assert set(CALLS) == {"evaluate mine seed 0 random"}


def test_rich_progress_and_validation(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    c = cfg(tmp_path, worlds=("bw-h",), seeds=1, agents=("random",))
    events: list[dict[str, Any]] = []
    reproduce(c, progress=events.append, steps=FAKES)
    assert [e["status"] for e in events[:2]] == ["start", "done"] and events[1]["seconds"] >= 0
    reproduce(c, progress="rich", steps=FAKES)
    err = capsys.readouterr().err
    assert "evaluate" in err and "skipped" in err and "bw-h" in err
    for bad in (dict(seeds=0), dict(episodes=0), dict(workers=-1), dict(agents=("random", "random"))):
        with pytest.raises(MtrlxError):
            reproduce(cfg(tmp_path, **bad), progress=None, steps=FAKES)


def test_parallel_workers_through_joblib(tmp_path: Path) -> None:
    import sys

    try:
        import cloudpickle  # what joblib's loky backend uses (joblib >= 1.5)
    except ImportError:  # pragma: no cover - older joblib vendors it
        from joblib.externals import cloudpickle  # type: ignore[no-redef]

    # Workers cannot import this test module by name; ship its fakes by value.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        c = cfg(tmp_path, seeds=2, workers=2, agents=("random", "mtrl0"))
        # A failure inside a worker: the finished steps of every chain are kept (and timed) ...
        FAIL_ON.update(label="evaluate bw-h seed 1 mtrl0", left=1, exc=Boom("in a worker"))
        with pytest.raises(Boom):
            reproduce(c, progress=None, steps=FAKES)
        FAIL_ON.clear()
        rows = list(csv.DictReader((c.results / "timings.csv").open()))
        finished = len(rows) - 1
        assert rows[-1]["status"].startswith("interrupted") and finished >= 4
        # ... and the rerun does only the rest.
        events: list[dict[str, Any]] = []
        recs = reproduce(c, progress=events.append, steps=FAKES)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert statuses(recs)["skipped"] == finished and statuses(recs)["done"] == n_tasks(c) - finished
    assert len({r["pid"] for r in recs if r["step"] == "evaluate" and r["status"] == "done"}) >= 1
    done_events = sum(e["status"] in ("done", "skipped") for e in events)
    assert done_events == n_tasks(c)  # worker events reached the parent
    recs = reproduce(c, progress=None, steps=FAKES)
    assert statuses(recs) == {"skipped": n_tasks(c)}


def test_cli_reproduce_with_fake_steps(tmp_path: Path, runner: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    from mtrlx.cli.app import app

    for k, fn in FAKES.items():
        monkeypatch.setitem(rp.STEPS, k, fn)
    args = ["reproduce", "--worlds", "bw-e", "--agents", "random,mtrl0", "--seeds", "1", "--episodes", "5",
            "--runs", str(tmp_path / "r"), "--results", str(tmp_path / "res"), "--workers", "1", "--seed", "3"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "res" / "episodes" / "bw-e__mtrl0__seed3.csv").exists()
    res = runner.invoke(app, args[:-2] + ["--seed", "x"])
    assert res.exit_code != 0
    res = runner.invoke(app, ["reproduce", "--worlds", "nope", "--results", str(tmp_path / "res")])
    assert res.exit_code == 2 and "nope" in res.output


def test_edited_agent_source_redoes_its_evaluations_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    # The stamps hash the package's sources: point the fingerprints at a copy we may edit.
    pkg = tmp_path / "src" / "mtrlx"
    shutil.copytree(fp.PACKAGE_DIR, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(fp, "PACKAGE_DIR", pkg)
    c = cfg(tmp_path, agents=("random", "strl", "mtrl0", "mtrl-alpha", "bayes"))
    reproduce(c, progress=None, steps=FAKES)
    CALLS.clear()
    reproduce(c, progress=None, steps=FAKES)
    assert not CALLS
    with (pkg / "agents" / "strl.py").open("a") as f:
        f.write("\n# an edit\n")
    reproduce(c, progress=None, steps=FAKES)
    assert set(CALLS) == {f"evaluate {w} seed {k} strl" for w in ("bw-e", "bw-h") for k in (0, 1)}
    CALLS.clear()
    with (pkg / "agents" / "mtrl.py").open("a") as f:  # mtrl-alpha subclasses mtrl0: both, nothing else
        f.write("\n# an edit\n")
    reproduce(c, progress=None, steps=FAKES)
    # (and the model figures: render draws the bonus with mtrl's code; the variant figures stay)
    assert {k for k in CALLS if not k.startswith("figures")} == {
        f"evaluate {w} seed {k} {a}" for w in ("bw-e", "bw-h") for k in (0, 1) for a in ("mtrl0", "mtrl-alpha")}
    assert not any(k.endswith("_variants.png") for k in CALLS)
    CALLS.clear()
    with (pkg / "models" / "rbm.py").open("a") as f:  # the RBM's trainer and what samples from it
        f.write("\n# an edit\n")
    reproduce(c, progress=None, steps=FAKES)
    assert {k.rsplit(" seed", 1)[0] for k in CALLS if not k.startswith("figures")} == {
        f"{s} {w}" for w in ("bw-e", "bw-h") for s in ("train-vae", "train-rbm", "evaluate")}
    assert not any(k.endswith((" strl", " random", " bayes")) for k in CALLS)
    st = json.loads(rp.stamp_path(rp.episodes_csv_path(c.results, "bw-e", "strl", 0)).read_text())
    assert st["code"] == fp.tree_fingerprint() and st["code_deps"].startswith("mtrlx-")
    assert st["world_digest"] and st["worker"]["pid"] > 0


def test_edited_world_cell_redoes_that_world_only(tmp_path: Path) -> None:
    import shutil

    wdir = tmp_path / "mine"
    shutil.copytree(WORLDS / "bw-e", wdir)
    c = cfg(tmp_path, worlds=(str(wdir), "bw-h"), seeds=1, agents=("random", "mtrl0"), figures=False)
    reproduce(c, progress=None, steps=FAKES)
    CALLS.clear()
    f = sorted(wdir.glob("*.txt"))[0]
    lines = f.read_text().splitlines()
    lines[10] = "#" + lines[10][1:]  # one cell becomes a wall
    f.write_text("\n".join(lines) + "\n")
    reproduce(c, progress=None, steps=FAKES)
    # The dataset changes, so training and both evaluations follow; bw-h is untouched.
    assert set(CALLS) == {"collect mine seed 0", "train-vae mine seed 0", "train-rbm mine seed 0",
                          "evaluate mine seed 0 random", "evaluate mine seed 0 mtrl0"}


def test_committed_outputs_are_named_and_fresh_ignores_them(tmp_path: Path) -> None:
    import subprocess

    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    c = cfg(tmp_path, worlds=("bw-e",), seeds=1, agents=("random", "bayes"), figures=False)
    reproduce(c, progress=None, steps=FAKES)
    git("add", "results")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "results")
    events: list[dict[str, Any]] = []
    CALLS.clear()
    reproduce(c, progress=events.append, steps=FAKES)
    notes = [e["message"] for e in events if e["status"] == "note"]
    assert len(notes) == 1 and "reusing" in notes[0] and "2 evaluate" in notes[0] and "--fresh" in notes[0]
    assert not CALLS
    reproduce(cfg(tmp_path, worlds=("bw-e",), seeds=1, agents=("random", "bayes"), figures=False, fresh=True),
              progress=None, steps=FAKES)
    assert set(CALLS) == {"evaluate bw-e seed 0 random", "evaluate bw-e seed 0 bayes"}


def test_provenance_is_read_before_outputs_are_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []

    def counting() -> dict[str, str]:
        calls.append(len(list((tmp_path / "results").rglob("*.csv"))) if (tmp_path / "results").exists() else 0)
        return {"git_commit": "pinned", "mtrlx": "test"}

    monkeypatch.setattr(rp_runner, "provenance", counting)
    reproduce(cfg(tmp_path, worlds=("bw-e",), seeds=1, agents=("random",)), progress=None, steps=FAKES)
    assert calls == [0]  # once, before the first output


def _real_modules_available() -> bool:
    import importlib

    try:
        for m in ("mtrlx.evaluate.runner", "mtrlx.models.vae", "mtrlx.models.rbm", "mtrlx.models.checkpoint",
                  "mtrlx.agents.mtrl"):
            importlib.import_module(m)
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _real_modules_available(), reason="models / agents / evaluate not built yet")
def test_quick_end_to_end(tmp_path: Path) -> None:
    # The real steps, every agent, on one world (the CLI's --quick does both worlds).
    agents = rp.DEFAULT_AGENTS
    c = ReproduceConfig.quick_preset(runs=tmp_path / "runs", results=tmp_path / "results", episodes=4,
                                     worlds=("bw-h",), vae={"epochs": 10}, workers=1)
    recs = reproduce(c, progress=None)
    assert statuses(recs) == {"done": n_tasks(c)}
    res = tmp_path / "results"
    summary = pd.read_csv(res / "summary.csv")
    assert set(summary["world"]) == {"bw-h"} and set(summary["agent"]) == set(agents)
    assert summary["episodes"].eq(4).all()
    figs = {p.name for p in (res / "figures").iterdir() if not p.name.endswith(".stamp.json")}
    assert figs == {"bw-h_variants.png", "bonus_bw-h.png", "path_bw-h_mtrl0.png", "path_bw-h_mtrl-alpha.png",
                    "path_bw-h_mtrl-info.png", "performance_profile.png",
                    "episode_bw-h_mtrl-alpha.gif", "episode_bw-h_mtrl-info.gif"}
    md = (res / "REPORT.md").read_text()
    assert "(figures/episode_bw-h_mtrl-info.gif)" in md and "quick smoke run" in md
    recs = reproduce(c, progress=None)
    assert statuses(recs) == {"skipped": n_tasks(c)}


def killing_evaluate(task: Task, cfg: ReproduceConfig) -> dict[str, Any]:
    """Dies the first time it runs one chosen task (its worker process exits), then works."""
    mark = Path(str(task.output) + ".died")
    if _key(task) == "evaluate bw-e seed 1 mtrl0" and not mark.exists():
        mark.parent.mkdir(parents=True, exist_ok=True)
        mark.write_text("x")
        os._exit(1)
    return fake_evaluate(task, cfg)


def test_a_dead_local_worker_loses_only_its_tasks(tmp_path: Path) -> None:
    import sys

    try:
        import cloudpickle
    except ImportError:  # pragma: no cover
        from joblib.externals import cloudpickle  # type: ignore[no-redef]

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        c = cfg(tmp_path, seeds=2, workers=2, agents=("random", "mtrl0"))
        events: list[dict[str, Any]] = []
        recs = reproduce(c, progress=events.append, steps={**FAKES, "evaluate": killing_evaluate})
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    retried = [e for e in events if str(e["status"]).startswith("retry")]
    assert retried and any(e["agent"] == "mtrl0" and e["seed"] == 1 for e in retried)
    assert statuses(recs) == {"done": n_tasks(c)}
    csvs = sorted((c.results / "episodes").glob("*.csv"))
    assert len(csvs) == 2 * 2 * 2 and not list(c.results.rglob("*.tmp")), list(c.results.rglob("*.tmp"))
    assert (c.results / "episodes" / "bw-e__mtrl0__seed1.csv.died").exists()


def test_a_killed_writers_temp_file_is_removed_before_its_task_runs_again(tmp_path: Path) -> None:
    """A worker killed inside ``atomic_path`` (a broken pool kills its neighbours too) leaves its
    temp file; ``remove_partial`` clears exactly those beside the output, the output's stamp's
    included, and nothing else."""
    from mtrlx.io_utils import remove_partial

    out = tmp_path / "bw-h__mtrl0__seed1.csv"
    left = [tmp_path / ".bw-h__mtrl0__seed1.csv.ab12cd.tmp", tmp_path / ".bw-h__mtrl0__seed1.csv.stamp.json.x9.tmp"]
    keep = [tmp_path / ".bw-h__mtrl0__seed2.csv.zz.tmp", tmp_path / "bw-h__mtrl0__seed1.csv.died"]
    for p in left + keep:
        p.write_text("partial")
    assert remove_partial(out) == 2
    assert not any(p.exists() for p in left) and all(p.exists() for p in keep)
