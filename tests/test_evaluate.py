"""Evaluation runs, the per-episode CSV and its summary, and the `mtrlx evaluate` command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from mtrlx.cli.app import app
from mtrlx.errors import DataError, MtrlxError
from mtrlx.evaluate.runner import (
    BASE_COLUMNS,
    episodes_path,
    evaluate,
    format_cell,
    read_csv,
    summarize,
    write_csv,
)


def test_columns_and_options() -> None:
    df = evaluate("bw-h", "oracle", episodes=7, seed=2, batch_size=3, options={"epsilon": 0.2})
    assert tuple(df.columns) == (*BASE_COLUMNS, "epsilon", "persist", "iters", "sweeps_used")  # options, then records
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
    """One seed: the rates get Clopper-Pearson intervals over episodes, the rest a t interval over episodes."""
    from scipy import stats as st

    df = pd.DataFrame(
        {
            "world": "w", "agent": "x", "seed": 0, "episode": range(4),
            "outcome": ["success", "success", "failure", "timeout"],
            "final_reward": [1.0, 1.0, -1.0, 0.0],
            "steps": [10, 20, 5, 200],
            "return": [1.0, 0.8, -1.0, -0.4],
        }
    )
    s = summarize(df).iloc[0]
    assert s["episodes"] == 4 and s["seeds"] == 1 and s["agent"] == "x" and "1 seed" in s["interval"]
    assert (s["success_rate"], s["failure_rate"], s["timeout_rate"]) == (0.5, 0.25, 0.25)
    cp = st.binomtest(2, 4).proportion_ci(method="exact")
    assert (s["success_rate_lo"], s["success_rate_hi"]) == pytest.approx((cp.low, cp.high), abs=1e-9)
    assert s["final_reward"] == pytest.approx(0.25)
    assert s["length"] == pytest.approx(58.75)
    assert s["return"] == pytest.approx(0.1)
    assert s["length_lo"] < 58.75 < s["length_hi"]


def test_summarize_over_seeds_and_specs() -> None:
    """Seeds are the unit: t interval over seed means; runs with other options are their own rows."""
    from scipy import stats as st

    rows = []
    for seed, steps in enumerate(([40, 42], [50, 52], [44, 46], [60, 62], [41, 43])):
        for eps in (0.1, 0.2):
            for i, n in enumerate(steps):
                rows.append({"world": "bw-h", "agent": "mtrl0", "seed": seed, "episode": i, "outcome": "success",
                             "final_reward": 1.0, "steps": n, "return": 1.0, "epsilon": eps})
    s = summarize(pd.DataFrame(rows)).set_index("agent")
    assert list(s.index) == ["mtrl0", "mtrl0 [epsilon=0.2]"]
    r = s.loc["mtrl0"]
    means = np.array([41.0, 51.0, 45.0, 61.0, 42.0])
    assert r["seeds"] == 5 and r["episodes"] == 10 and r["length"] == pytest.approx(means.mean())
    t = st.t.interval(0.95, 4, loc=means.mean(), scale=st.sem(means))
    # skewed seed means: the corrected interval is longer on the long (upper) side than Student's
    assert r["length_lo"] > t[0] - 2 and r["length_hi"] > t[1]
    # every episode succeeded: no spread over seeds; the honest bound is over the pooled episodes
    assert r["success_rate_lo"] == r["success_rate_hi"] == 1.0
    assert r["success_rate_cp_lo"] == pytest.approx(0.025 ** (1 / 10))
    assert format_cell(r.to_dict(), "success_rate", 2) == "1.00 (≥0.691†)"
    assert format_cell(r.to_dict(), "length", 1).startswith("48.0 [")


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
