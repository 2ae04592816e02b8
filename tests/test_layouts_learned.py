"""The learned baselines on a family of layouts with held-out layouts: `train-policy` (one-shot and
run to the end) never steps a test layout, its policy file carries the train split's digest, and
`evaluate --split test` runs it on the held-out layouts alone (benchmarks/layouts_learned.py)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from mtrlx.cli.app import app
from mtrlx.identity import train_digest, world_digest
from mtrlx.worlds.world import load_world

runner = CliRunner()




def _ok(args: list[str]) -> None:
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output


@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size")  # SB3, at this tiny budget
@pytest.mark.parametrize("algo, extra", [
    pytest.param("ppo", [], marks=pytest.mark.skipif(
        __import__("importlib.util").util.find_spec("stable_baselines3") is None, reason="needs the `rl` extra")),
    ("rl2", []),
    ("varibad", []),
    ("rl2", ["--config", "experiments/learning.toml"]),  # run to the end: its evaluations too
])
def test_layouts_policy_trains_on_train_layouts_and_evaluates_on_test(
        tmp_path: Path, env_worlds: list, monkeypatch: pytest.MonkeyPatch, algo: str, extra: list[str]) -> None:
    from mtrlx.evaluate import runner as ev

    splits: list[str] = []
    orig = ev.evaluate

    def spy(*a, **k):  # type: ignore[no-untyped-def]
        splits.append(k.get("split", "all"))
        return orig(*a, **k)

    monkeypatch.setattr(ev, "evaluate", spy)
    d, runs = tmp_path / "lay20", tmp_path / "runs"
    _ok(["worlds", "generate", "--layouts", "10", "--test", "2", "--size", "20", "--seed", "3", "--out", str(d)])
    w = load_world(d)
    held = set(w.test)
    assert len(held) == 2 and train_digest(w) != world_digest(w)
    _ok(["train-policy", "--algo", algo, "--world", str(d), "--steps", "256", "--num-envs", "8",
         "--seed", "4", "--runs", str(runs), *extra])
    # the trainer's env (built first) holds the train layouts alone; one-shot, it is the only one
    assert env_worlds and set(env_worlds[0]) == set(w.variant_names) - held
    if not extra:
        assert len(env_worlds) == 1, env_worlds
    else:  # run to the end: its stopping rule is scored on the train layouts, never on held-out ones
        assert splits and set(splits) == {"train"}, splits
    policy = runs / w.name / f"policy_{algo}_seed4.zip"
    with zipfile.ZipFile(policy) as z:
        recipe = json.loads(z.read("recipe.json"))
    assert recipe["world_digest"] == train_digest(w) == world_digest(w.train_world())
    out = tmp_path / "ep.csv"
    _ok(["evaluate", "--agent", algo, "--world", str(d), "--seed", "4", "--episodes", "6", "--split", "test",
         "--runs", str(runs), "--out", str(out)])
    df = pd.read_csv(out)
    assert len(df) == 6 and set(df["split"]) == {"test"} and set(df["variant_name"]) <= held


def test_layouts_benchmark_report_pairs_with_bayes(tmp_path: Path) -> None:
    """The report's table from hand-made CSVs: x bayes is the paired ratio, the gap is train - test."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ll", Path(__file__).parents[1] / "benchmarks" / "layouts_learned.py")
    ll = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(ll)
    rows = []
    for seed, (b_tr, b_te, r_tr, r_te) in zip((11, 12, 13), ((40, 50, 80, 150), (42, 50, 84, 100), (40, 48, 60, 96)),
                                              strict=True):
        for agent, split, steps in (("bayes", "train", b_tr), ("bayes", "test", b_te), ("rl2", "train", r_tr),
                                    ("rl2", "test", r_te)):
            for ep in range(4):
                ok = not (agent == "rl2" and split == "test" and ep == 0)
                rows.append({"world": "lay28", "agent": agent, "seed": seed, "episode": ep, "split": split,
                             "steps": steps if ok else 200, "outcome": "success" if ok else "timeout"})
    t = ll.table(pd.DataFrame(rows), costs={})
    r = t.set_index(["agent", "split"])
    assert r.loc[("bayes", "test"), "x_bayes"] == pytest.approx(1.0)
    # seed 11 test: (3 x 150 + 200) / 4 / 50
    want = ((3 * 150 + 200) / 4 / 50 + (3 * 100 + 200) / 4 / 50 + (3 * 96 + 200) / 4 / 48) / 3
    assert r.loc[("rl2", "test"), "x_bayes"] == pytest.approx(want, abs=1e-4)
    assert r.loc[("rl2", "test"), "success"] == pytest.approx(0.75)
    assert r.loc[("rl2", "test"), "held_out_drop"] == pytest.approx(0.25)
    assert r.loc[("rl2", "train"), "x_bayes_lo"] <= r.loc[("rl2", "train"), "x_bayes"] <= r.loc[("rl2", "train"), "x_bayes_hi"]
    md = ll.markdown(t, pd.DataFrame(rows).assign(variant_name="l0"), {}, "?")
    assert "| rl2 | test | 0.750 [" in md and "**rl2** (3 policies)" in md and "0 of 3 policies keep success >= 0.95" in md
    assert "| l0 | 1.00 | 1.00 | 1.00 |" not in md and "| l0 | 0.75 | 0.75 | 0.75 |" in md  # per held-out layout
