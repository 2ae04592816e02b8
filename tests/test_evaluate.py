"""Evaluation runs, the per-episode CSV and its summary, and the `mtrlx evaluate` command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from mtrlx.cli import app
from mtrlx.errors import DataError, MtrlxError
from mtrlx.evaluate import BASE_COLUMNS, episodes_path, evaluate, read_csv, summarize, write_csv


def test_columns_and_options() -> None:
    df = evaluate("bw-h", "oracle", episodes=7, seed=2, batch_size=3, options={"epsilon": 0.2})
    assert tuple(df.columns) == (*BASE_COLUMNS, "epsilon", "persist", "iters")
    assert (df["epsilon"] == 0.2).all() and (df["persist"] == 3).all()
    assert set(df["world"]) == {"bw-h"} and set(df["agent"]) == {"oracle"} and set(df["seed"]) == {2}
    names = {0: "a_green", 1: "b_yellow"}
    assert all(names[v] == n for v, n in zip(df["variant"], df["variant_name"], strict=True))
    success = df["outcome"] == "success"
    assert (df.loc[success, "final_reward"] == 1).all()


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    paths = []
    for i, seed in enumerate((5, 5, 6)):
        df = evaluate("bw-e", "strl", episodes=6, seed=seed, batch_size=4)
        p = tmp_path / f"{i}.csv"
        write_csv(df, p)
        paths.append(p)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != paths[2].read_bytes()
    back = read_csv(paths[0])
    assert list(back.columns[: len(BASE_COLUMNS)]) == list(BASE_COLUMNS)


def test_variants_depend_on_seed_and_episode_only() -> None:
    a = evaluate("bw-h", "random", episodes=12, seed=1, batch_size=12)
    b = evaluate("bw-h", "random", episodes=12, seed=1, batch_size=5)
    np.testing.assert_array_equal(a["variant"], b["variant"])
    c = evaluate("bw-h", "random", episodes=40, seed=2, batch_size=40)
    assert set(c["variant"]) == {0, 1}


def test_summarize_by_hand() -> None:
    df = pd.DataFrame(
        {
            "world": "w", "agent": "x",
            "outcome": ["success", "success", "failure", "timeout"],
            "final_reward": [1.0, 1.0, -1.0, 0.0],
            "steps": [10, 20, 5, 200],
            "return": [1.0, 0.8, -1.0, -0.4],
        }
    )
    s = summarize(df).iloc[0]
    assert s["episodes"] == 4
    assert (s["success"], s["failure"], s["timeout"]) == (0.5, 0.25, 0.25)
    assert s["reward"] == pytest.approx(0.25)
    assert s["reward_ci95"] == pytest.approx(1.96 * np.std([1, 1, -1, 0], ddof=1) / 2)
    assert s["length"] == pytest.approx(58.75)
    assert s["return"] == pytest.approx(0.1)


def test_paths_and_errors(tmp_path: Path) -> None:
    assert episodes_path(Path("results"), "bw-h", "strl", 3) == Path("results/episodes/bw-h__strl__seed3.csv")
    with pytest.raises(MtrlxError, match="unknown agent"):
        evaluate("bw-h", "nope", episodes=2)
    with pytest.raises(MtrlxError, match="episodes"):
        evaluate("bw-h", "random", episodes=0)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(DataError, match="missing column"):
        read_csv(bad)


def test_cli_evaluate(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "e.csv"
    r = runner.invoke(app, ["evaluate", "--agent", "bayes", "--world", "bw-h", "-n", "6", "--out", str(out),
                            "--epsilon", "0.05", "--batch-size", "3"])
    assert r.exit_code == 0, r.output
    df = pd.read_csv(out)
    assert len(df) == 6 and (df["epsilon"] == 0.05).all()
    r = runner.invoke(app, ["evaluate", "--agent", "strl", "--world", "bw-h", "-n", "2", "--out", str(out),
                            "--option", "pseudo=reward", "--persist", "1"])
    assert r.exit_code == 0, r.output
    assert set(pd.read_csv(out)["pseudo"]) == {"reward"}
    r = runner.invoke(app, ["evaluate", "--agent", "strl", "--world", "bw-h", "-n", "2", "--alpha", "1"])
    assert r.exit_code == 2 and "no option 'alpha'" in r.output
    r = runner.invoke(app, ["evaluate", "--agent", "oracle", "--world", "bw-h", "-n", "2", "--option", "oops"])
    assert r.exit_code == 2 and "KEY=VALUE" in r.output
