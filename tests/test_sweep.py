"""Experiment files, agent specs, grid expansion and ``mtrlx sweep`` (real steps, agents without models)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
import pytest

import mtrlx.experiments as ex
from mtrlx.errors import MtrlxError
from mtrlx.experiments.agents import AgentSpec, split_specs
from mtrlx.experiments.spec import from_dict, load_experiment


def test_agent_specs_and_labels() -> None:
    s = AgentSpec.parse("mtrl0 [posterior=likelihood, samples=3]")
    assert s.name == "mtrl0" and s.opts == {"posterior": "likelihood", "samples": 3}
    assert s.label == "mtrl0[posterior=likelihood,samples=3]" and s.display == "mtrl0 [posterior=likelihood, samples=3]"
    assert AgentSpec.parse("mtrl0[samples=3,posterior=likelihood]") == s  # order does not matter
    odd = AgentSpec.make("strl", {"note": "a b/c"})
    assert odd.label.startswith("strl[h") and "/" not in odd.label and " " not in odd.label
    assert split_specs("strl, mtrl0[a=1,b=2],bayes") == ["strl", "mtrl0[a=1,b=2]", "bayes"]
    for bad in ("mtrl0 [samples]", "[x=1]", "mtrl0 [a=1", "a=b"):
        with pytest.raises(MtrlxError):
            AgentSpec.parse(bad)


def test_default_values_are_no_options_and_cells_merge() -> None:
    exp = from_dict({"worlds": ["bw-e"], "agents": [
        {"name": "strl", "vary": {"persist": [1, 3, 5], "epsilon": [0.0, 0.1]}}, "strl [epsilon=0.2]"]})
    exp.validate()
    labels = [s.label for s in exp.specs]
    # persist 3 and epsilon 0.1 are strl's defaults: both cells are plain `strl`, sweeping both options
    assert labels == ["strl[persist=1]", "strl", "strl[persist=5]", "strl[epsilon=0.0]", "strl[epsilon=0.2]"]
    assert dict((s.label, s.swept) for s in exp.specs)["strl"] == ("persist", "epsilon")
    grid = from_dict({"agents": [{"name": "bayes", "grid": {"epsilon": [0.0, 0.2], "persist": [1, 2, 4]}}]})
    grid.validate()
    assert len(grid.specs) == 6 and all(s.swept == ("epsilon", "persist") for s in grid.specs)


def test_committed_ablations_share_one_model_per_world_and_seed() -> None:
    exp = load_experiment("ablations", ["seeds=2", "episodes=3"])
    chains, finals = ex.plan(exp, "sweep")
    steps = [t.step for c in chains for t in c]
    assert steps.count("train-vae") == steps.count("train-rbm") == 2 * 2  # worlds x seeds, not x cells
    assert steps.count("evaluate") == 2 * 2 * len(exp.specs)
    swept = {k for s in exp.specs for k in s.swept}
    assert swept == {"alpha", "samples", "persist", "epsilon"}
    assert {t.output.name for t in finals} == {"sweep.csv", "SWEEP.md"} | {f"ablation_{k}.png" for k in swept}
    vals = {(s.name, k): s.opts.get(k) for s in exp.specs for k in s.swept}
    assert ("mtrl0", "samples") in vals and ("mtrl-info", "alpha") in vals and ("bayes", "epsilon") in vals
    assert exp.seed_list() == [10, 11]  # apart from the reproduction's seeds


BAD_FILES = [
    ("worlds = [\"bw-e\"]\nepisods = 3\n", "episods: unknown key"),
    ("agents = [\"nobody\"]\n", "agents[0]"),
    ("agents = [\"strl [samples=3]\"]\n", "has no option 'samples'"),
    ("agents = [{name = \"strl\", vary = {epsilon = [1.5]}}]\n", "epsilon"),
    ("seeds = 0\n", "seeds: must be"),
    ("episodes = -4\n", "episodes: must be"),
    ("worlds = [\"nowhere\"]\n", "worlds[0]"),
    ("[vae]\nepochs = 0\n", "vae"),
    ("agents = [{name = \"strl\", vary = {persist = []}}]\n", "vary.persist"),
    ("seeds = [\n", "invalid TOML"),
    ("extends = \"missing.toml\"\n", "extends"),
]


@pytest.mark.parametrize(("text", "msg"), BAD_FILES)
def test_bad_experiment_files_are_one_line_exit_2(tmp_path: Path, runner: Any, text: str, msg: str) -> None:
    from mtrlx.cli.app import app

    f = tmp_path / "bad.toml"
    f.write_text(text)
    res = runner.invoke(app, ["sweep", str(f), "--set", f"results={tmp_path / 'res'}",
                              "--set", f"runs={tmp_path / 'runs'}"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.output
    assert str(f) in res.output.replace("\n", "") and msg in res.output.replace("\n", ""), res.output
    assert not (tmp_path / "res").exists() and not (tmp_path / "runs").exists()  # found before any work


def test_tiny_sweep_end_to_end_and_resume(tmp_path: Path, runner: Any) -> None:
    from mtrlx.cli.app import app

    f = tmp_path / "tiny.toml"
    f.write_text(f"""
worlds = ["bw-e"]
seeds = 2
episodes = 6
runs = "{tmp_path / 'runs'}"
results = "{tmp_path / 'res'}"
agents = [
  "random",
  {{ name = "bayes", vary = {{ epsilon = [0.0, 0.2] }} }},
  {{ name = "strl", vary = {{ persist = [1, 3] }} }},
]
""")
    res = runner.invoke(app, ["sweep", str(f), "--workers", "1"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "res"
    table = pd.read_csv(out / "sweep.csv")
    assert len(table) == 2 * 5 and set(table["seed"]) == {0, 1}
    assert set(table["row"]) == {"random", "bayes[epsilon=0.0]", "bayes[epsilon=0.2]", "strl[persist=1]", "strl"}
    assert {"epsilon", "persist"} <= set(table.columns)
    ep = table.set_index(["row", "seed"])
    assert ep.loc[("bayes[epsilon=0.0]", 0), "epsilon"] == 0.0 and ep.loc[("strl", 1), "persist"] == 3
    assert (out / "episodes" / "bw-e__bayes[epsilon=0.0]__seed1.csv").exists()
    for name in ("ablation_epsilon.png", "ablation_persist.png"):
        assert (out / "figures" / name).read_bytes()[:4] == b"\x89PNG"
    md = (out / "SWEEP.md").read_text()
    assert "## epsilon" in md and "## persist" in md and "bayes (reference)" in md
    # Resume: nothing to do; a lost episode file is the only evaluation redone.
    recs = ex.sweep(load_experiment(f, workers=1), progress=None)
    assert {r["status"] for r in recs} == {"skipped"}
    (out / "episodes" / "bw-e__strl[persist=1]__seed0.csv").unlink()
    recs = ex.sweep(load_experiment(f, workers=1), progress=None)
    assert [r["agent"] for r in recs if r["status"] == "done" and r["step"] == "evaluate"] == ["strl[persist=1]"]
    assert pd.read_csv(out / "sweep.csv").equals(table)
