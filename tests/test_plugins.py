"""Model plugins: examples/plugin-demo registered through the registry's entry points (faked, as
tests/test_registry.py does, with the package on sys.path), trained and evaluated via the CLI."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import mtrlx.registry as reg
from mtrlx.cli.app import app
from mtrlx.errors import MtrlxError

DEMO = Path(__file__).resolve().parent.parent / "examples" / "plugin-demo"
DEMO_EP = metadata.EntryPoint(name="demo", value="mtrlx_demo:register", group="mtrlx.plugins")


def _isolate(monkeypatch: pytest.MonkeyPatch, eps: dict[str, list[metadata.EntryPoint]]) -> None:
    for r in (reg.worlds, reg.agents, reg.models):
        monkeypatch.setattr(r, "_items", dict(r._items))
        monkeypatch.setattr(r, "_lazy", dict(r._lazy))
        monkeypatch.setattr(r, "_plugins_loaded", False)
    monkeypatch.setattr(reg, "_hooks_loaded", False)
    monkeypatch.setattr(reg, "_plugin_errors", {})
    monkeypatch.setattr(reg, "_entry_points", lambda group: eps.get(group, []))


@pytest.fixture
def demo(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The demo package importable and declared as a ``mtrlx.plugins`` entry point."""
    monkeypatch.syspath_prepend(str(DEMO))
    for m in [m for m in sys.modules if m == "mtrlx_demo" or m.startswith("mtrlx_demo.")]:
        monkeypatch.delitem(sys.modules, m)
    _isolate(monkeypatch, {"mtrlx.plugins": [DEMO_EP]})
    yield


def _ok(res: object) -> None:
    assert res.exit_code == 0, res.output  # type: ignore[attr-defined]


def test_demo_appears_in_every_listing(demo: None, runner: CliRunner) -> None:
    for kind, name in (("worlds", "demo-cross"), ("agents", "demo-frontier"), ("models", "demo-templates")):
        res = runner.invoke(app, [kind, "list"])
        _ok(res)
        assert name in res.stdout
    res = runner.invoke(app, ["models", "list"])
    assert "vae-rbm" in res.stdout and "hypotheses, settle" in res.stdout


def test_collect_train_evaluate_with_the_demo_model(demo: None, runner: CliRunner, tmp_path: Path) -> None:
    runs, out = tmp_path / "runs", tmp_path / "ep"
    base = ["--world", "demo-cross", "--seed", "0", "--runs", str(runs)]
    _ok(runner.invoke(app, ["collect", *base, "--episodes", "300"]))
    res = runner.invoke(app, ["train", "--model", "demo-templates", *base])
    _ok(res)
    assert (runs / "demo-cross" / "templates_seed0.npz").exists()
    recipe = json.loads((runs / "demo-cross" / "model_demo-templates_seed0.json").read_text())
    assert recipe["model"] == "demo-templates" and recipe["config"]["cell_noise"] == 1e-3

    # The fitted templates are the world's variants (start as empty), with a prior near uniform.
    from mtrlx.models.plugin import load_model

    w = reg.get_world("demo-cross")
    cells, prior = load_model("demo-templates", w, runs, 0).hypotheses()  # type: ignore[attr-defined]
    truth = {w.cells(v).astype(np.int64).tobytes() for v in range(w.n_variants)}
    assert {c.astype(np.int64).tobytes() for c in cells} == truth
    assert abs(prior.sum() - 1) < 1e-9 and prior.min() > 0.2

    def evaluate(agent: str, *opts: str) -> pd.DataFrame:
        csv = out / f"{agent}.csv"
        args = ["evaluate", "--agent", agent, *base, "--episodes", "30", "--out", str(csv)]
        _ok(runner.invoke(app, [*args, *[x for o in opts for x in ("--option", o)]]))
        return pd.read_csv(csv)

    for agent in ("mtrl0", "mtrl-info"):
        df = evaluate(agent, "model=demo-templates")
        assert (df["model"] == "demo-templates").all()  # the option goes to the CSV like every option
        assert (df["outcome"] == "success").mean() >= 0.8, agent
    if "mtrl-bayes" in reg.agents.names():
        df = evaluate("mtrl-bayes", "model=demo-templates")
        assert (df["outcome"] == "success").mean() >= 0.8
    df = evaluate("demo-frontier")
    assert len(df) == 30 and (df["outcome"] == "success").any()

    # mtrl-alpha needs the Jacobian, which the demo model lacks: one line naming agent, model, capability.
    res = runner.invoke(app, ["evaluate", "--agent", "mtrl-alpha", *base, "--episodes", "2", "--out",
                              str(out / "a.csv"), "--option", "model=demo-templates"])
    assert res.exit_code == 2 and "Traceback" not in res.output
    errors = [x for x in res.stderr.splitlines() if "error" in x]
    line = errors[-1]
    assert len(errors) == 1 and "mtrl-alpha" in line and "demo-templates" in line and "'jacobian'" in line


def test_missing_artifact_names_the_train_command(demo: None, tmp_path: Path) -> None:
    from mtrlx.agents.mtrl import MTRL0Agent

    with pytest.raises(MtrlxError, match="mtrlx train --model demo-templates --world demo-cross --seed 3"):
        MTRL0Agent("demo-cross", runs=tmp_path, seed=3, model="demo-templates")
    with pytest.raises(MtrlxError, match="unknown model 'nope'"):
        MTRL0Agent("demo-cross", runs=tmp_path, seed=3, model="nope")


def test_broken_plugins_are_one_line_and_listings_survive(
    monkeypatch: pytest.MonkeyPatch, runner: CliRunner, tmp_path: Path
) -> None:
    (tmp_path / "mtrlx_bad_sig.py").write_text("def register():\n    pass\nMODEL = object()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(DEMO))
    _isolate(monkeypatch, {
        "mtrlx.plugins": [
            metadata.EntryPoint(name="gone", value="no_such_module_xyz:register", group="mtrlx.plugins"),
            metadata.EntryPoint(name="badsig", value="mtrlx_bad_sig:register", group="mtrlx.plugins"),
            DEMO_EP,
        ],
        "mtrlx.models": [metadata.EntryPoint(name="notaplugin", value="mtrlx_bad_sig:MODEL", group="mtrlx.models")],
    })
    with pytest.warns(UserWarning):
        res = runner.invoke(app, ["models", "list"])
    _ok(res)
    assert "demo-templates" in res.stdout and "vae-rbm" in res.stdout and "gone" in res.stdout
    res = runner.invoke(app, ["agents", "list"])
    _ok(res)
    assert "demo-frontier" in res.stdout and "mtrl0" in res.stdout
    # a name a broken plugin would have given: one line naming the plugin and its entry point
    res = runner.invoke(app, ["train", "--model", "missing-one", "--world", "demo-cross"])
    assert res.exit_code == 2 and "Traceback" not in res.output
    err = res.stderr.strip()
    assert "\n" not in err and "plugin 'gone'" in err and "no_such_module_xyz:register" in err
    assert "mtrlx_bad_sig:register" in err  # wrong signature: register() takes no registries
    # an entry point that is not a ModelPlugin: one line naming it and its entry point
    res = runner.invoke(app, ["train", "--model", "notaplugin", "--world", "demo-cross"])
    assert res.exit_code == 2
    err = res.stderr.strip()
    assert "\n" not in err and "notaplugin" in err and "mtrlx_bad_sig:MODEL" in err and "ModelPlugin" in err


def test_reproduce_trains_the_model_an_agent_names(demo: None, tmp_path: Path) -> None:
    import mtrlx.experiments as ex

    c = ex.ReproduceConfig(worlds=("demo-cross",), agents=("mtrl0[model=demo-templates]", "random"), seeds=1,
                           episodes=5, collect_episodes=300, workers=1, figures=False,
                           runs=tmp_path / "runs", results=tmp_path / "results")
    chains, _ = ex.plan(c)
    steps = [t.step for t in chains[0]]
    assert steps == ["collect", "train-model", "evaluate", "evaluate"]  # no VAE or RBM to train
    train, ev = chains[0][1], chains[0][2]
    assert train.config["model"] == "demo-templates" and train.config["config"] == {"templates": None, "cell_noise": 1e-3}
    assert ev.inputs == (train.output,) and ev.config["options"] == {"model": "demo-templates"}
    recs = ex.reproduce(c)
    assert {r["step"] for r in recs if r["status"] == "done"} >= {"collect", "train-model", "evaluate"}
    assert train.output.exists()


def test_builtin_trains_and_loads_through_the_contract(tmp_path: Path, runner: CliRunner) -> None:
    from mtrlx.models.plugin import get_model, has, load_model
    from mtrlx.models.sampler import PosteriorSampler

    runs = tmp_path / "runs"
    base = ["--world", "bw-e", "--seed", "1", "--runs", str(runs)]
    _ok(runner.invoke(app, ["collect", *base, "--episodes", "120"]))
    res = runner.invoke(app, ["train", *base, "--config", 'vae={"epochs": 2}', "--config", 'rbm={"epochs": 3, "restarts": 1}'])
    _ok(res)
    recipe = json.loads((runs / "bw-e" / "model_vae-rbm_seed1.json").read_text())
    plugin = get_model("vae-rbm")
    # overrides go over the defaults one level deep: the recipe holds the whole config trained with
    assert recipe["config"]["vae"] == {**plugin.defaults["vae"], "epochs": 2}
    assert recipe["config"]["rbm"]["restarts"] == 1 and recipe["config"]["rbm"]["sigma"] == plugin.defaults["rbm"]["sigma"]
    assert [Path(f).name for f in recipe["files"]] == ["vae_seed1.pt", "vae_tuned_seed1.pt", "rbm_seed1.pt"]
    w = reg.get_world("bw-e")
    for post in ("alg1", "likelihood"):
        s = load_model("vae-rbm", w, runs, 1, post)
        assert isinstance(s, PosteriorSampler) and s.posterior == post
        assert all(has(s, c) for c in ("hypotheses", "settle", "jacobian"))
    with pytest.raises(MtrlxError, match="model vae-rbm has no posterior 'exact'"):
        load_model("vae-rbm", w, runs, 1, "exact")
    res = runner.invoke(app, ["train", *base, "--config", "nope=1"])
    assert res.exit_code == 2 and "unknown config key 'nope'" in res.stderr
