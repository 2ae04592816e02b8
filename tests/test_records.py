"""Per-episode record columns (what ran, not what was asked): ``planner_used``, ``sweeps_used`` and
``fallback`` in the CSV, kept out of the agent's spec, and the paper rows' episodes unchanged."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import pytest

from mtrlx.agents.base import RECORDS, Agent, batch_records
from mtrlx.agents.mtrl_bayes import MTRLBayesAgent
from mtrlx.errors import MtrlxError
from mtrlx.evaluate.episodes import option_columns, read_episodes, record_columns
from mtrlx.evaluate.runner import evaluate, write_csv
from mtrlx.planning.horizon import resolve_iters, world_reach
from mtrlx.registry import get_world
from mtrlx.worlds.cells import BLUE, RED
from mtrlx.worlds.world import World, load_world

EPISODES = Path(__file__).resolve().parent.parent / "results" / "episodes"

# 7 x 11, view 5: the marker two cells below the start says which top corner is the goal.
A = ["R.........B", "...........", "...........", ".....S.....", "...........", ".....G.....", "..........."]
B = [r.replace("R", "x").replace("B", "R").replace("x", "B").replace("G", "Y") for r in A]


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> World:
    folder = tmp_path_factory.mktemp("w") / "small"
    folder.mkdir()
    (folder / "a_green.txt").write_text("\n".join(A) + "\n")
    (folder / "b_yellow.txt").write_text("\n".join(B) + "\n")
    (folder / "world.toml").write_text("max_steps = 100\n")
    return load_world(folder)


@pytest.mark.parametrize("agent", ["random", "oracle", "strl", "bayes"])
def test_paper_rows_keep_their_episodes(agent: str, tmp_path: Path) -> None:
    """The committed reproduction's CSV, re-run as its stamp says: every column it had is unchanged
    (records only add columns after them)."""
    csv = EPISODES / f"bw-h__{agent}__seed0.csv"
    if not csv.exists():
        pytest.skip("no committed reproduction CSV")
    cfg = json.loads(csv.with_name(csv.name + ".stamp.json").read_text())["config"]
    df = evaluate(cfg["world"], agent, episodes=cfg["episodes"], seed=cfg["seed"], batch_size=cfg["batch_size"],
                  options=cfg["options"])
    write_csv(df, tmp_path / csv.name)
    old, new = pd.read_csv(csv, dtype=str), pd.read_csv(tmp_path / csv.name, dtype=str)
    assert set(old.columns) <= set(new.columns)
    pd.testing.assert_frame_equal(old, new[list(old.columns)])
    recs = record_columns(new)
    assert list(new.columns[len(new.columns) - len(recs):]) == recs  # records come last


def test_records_are_columns_not_options(tmp_path: Path) -> None:
    df = evaluate("bw-h", "bayes", episodes=6, seed=1, batch_size=4)
    assert (df["planner"] == "auto").all() and (df["planner_used"] == "exact").all()
    assert df.columns[-1] == "planner_used" and "sweeps_used" not in df  # bayes has no option iters
    ap = evaluate("bw-h", "bayes", episodes=3, seed=1, options={"planner": "approx"})
    assert (ap["planner_used"] == "approx").all()
    write_csv(df, tmp_path / "a.csv")
    write_csv(ap, tmp_path / "b.csv")
    back = read_episodes([tmp_path / "a.csv", tmp_path / "b.csv"])
    # bayes with its defaults stays the row "bayes", whichever planner auto chose
    assert set(back["spec"]) == {"bayes", "bayes [planner=approx]"}
    assert "planner_used" in record_columns(back) and "planner_used" not in option_columns(back)


def test_sweeps_used_is_the_resolved_iters() -> None:
    w = get_world("bw-e")
    auto = evaluate(w, "oracle", episodes=3, seed=0, options={"iters": "auto"})
    assert (auto["iters"] == "auto").all() and (auto["sweeps_used"] == resolve_iters("auto", world_reach(w))).all()
    fixed = evaluate(w, "strl", episodes=3, seed=0, options={"iters": 7})
    assert (fixed["sweeps_used"] == 7).all()


def test_fallback_marks_the_episodes_whose_model_was_wrong(small: World) -> None:
    cells = np.stack([small.cells(v) for v in range(small.n_variants)]).astype(np.int64)
    a = cells[0]
    cells[0] = np.where(a == RED, BLUE, np.where(a == BLUE, RED, a))  # variant a's goals swapped
    agent = MTRLBayesAgent(small, hypotheses=(cells, np.ones(2)))
    df = evaluate(small, "mtrl-bayes", episodes=40, seed=3, batch_size=15, agent=agent)
    assert set(df["fallback"]) <= {0, 1}
    assert (df.loc[df["variant"] == 0, "fallback"] == 1).all()  # the model is wrong about variant a only
    assert (df.loc[df["variant"] == 1, "fallback"] == 0).all()
    assert (df["planner_used"] == "exact").all()
    right = evaluate(small, "mtrl-bayes", episodes=10, seed=3, options={"posterior": "exact"})
    assert (right["fallback"] == 0).all()
    assert list(df.columns[-2:]) == ["planner_used", "fallback"]


class _Recorder(Agent):
    name: ClassVar[str] = "recorder"
    record_names: ClassVar[tuple[str, ...]] = ("mine",)

    def __init__(self, world: Any, value: Any) -> None:
        super().__init__(world)
        self.value = value

    def records(self) -> dict[str, Any]:
        return {"mine": self.value}

    def act(self, obs: Any, info: Any, active: np.ndarray) -> np.ndarray:
        return np.zeros(len(active), dtype=np.int64)


def test_batch_records_shapes() -> None:
    assert set(RECORDS) == {"planner_used", "sweeps_used", "fallback"}
    np.testing.assert_array_equal(batch_records(_Recorder("bw-e", 4), "recorder", 3)["mine"], [4, 4, 4])
    np.testing.assert_array_equal(batch_records(_Recorder("bw-e", np.arange(3)), "recorder", 3)["mine"], [0, 1, 2])
    with pytest.raises(MtrlxError, match="record 'mine' has shape"):
        batch_records(_Recorder("bw-e", np.arange(2)), "recorder", 3)
    assert batch_records(object(), "x", 2) == {}  # an agent without records has none
    clash = _Recorder("bw-e", 0)
    clash.records = lambda: {"steps": 0}  # type: ignore[method-assign]
    with pytest.raises(MtrlxError, match="record name 'steps' clashes with a CSV column"):
        evaluate("bw-e", "recorder", episodes=2, agent=clash)


def test_a_plugin_agents_records_stay_out_of_its_spec(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from mtrlx.registry import agents

    monkeypatch.setitem(agents._items, "recorder", _Recorder)
    rec = _Recorder("bw-e", np.array([3, 5]))
    df = evaluate("bw-e", "recorder", episodes=2, batch_size=2, agent=rec)
    assert df["mine"].tolist() == [3, 5]
    write_csv(df, tmp_path / "r.csv")
    back = read_episodes([tmp_path / "r.csv"])
    assert set(back["spec"]) == {"recorder"} and record_columns(back) == ["mine"]
