"""report: statistics on hand-made CSVs with known answers, the written files, and refusal of bad CSVs."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mtrlx.errors import DataError
from mtrlx.report import BOOTSTRAP_RESAMPLES, bootstrap_ci, read_episode_csv, report

HEADER = "world,agent,seed,episode,variant,variant_name,steps,outcome,final_reward,return,epsilon"


def write_group(d: Path, world: str, agent: str, seed: int, outcomes: list[str], steps: list[int]) -> Path:
    fr = [{"success": 1.0, "failure": -1.0, "timeout": 0.0}[o] for o in outcomes]
    df = pd.DataFrame({
        "world": world, "agent": agent, "seed": seed, "episode": range(len(outcomes)), "variant": 0,
        "variant_name": "A", "steps": steps, "outcome": outcomes, "final_reward": fr,
        "return": [f - 0.2 for f in fr], "epsilon": 0.1,
    })
    p = d / f"{world}__{agent}__seed{seed}.csv"
    d.mkdir(parents=True, exist_ok=True)
    df.to_csv(p, index=False)
    return p


# Per seed: 4 episodes with known success counts and lengths.
SEEDS = {0: (["success"] * 4, [40, 40, 40, 40]),
         1: (["success", "success", "failure", "timeout"], [50, 30, 20, 200]),
         2: (["success", "failure", "failure", "timeout"], [60, 10, 10, 200])}


@pytest.fixture
def episodes(tmp_path: Path) -> Path:
    d = tmp_path / "episodes"
    for world in ("bw-e", "bw-h"):
        for agent in ("random", "mtrl0", "bayes"):
            for s, (o, st) in SEEDS.items():
                if agent == "random":
                    o, st = ["timeout"] * 4, [200] * 4
                if agent == "bayes":
                    o, st = ["success"] * 4, [30] * 4
                write_group(d, world, agent, s, o, st)
    return d


def exact_bootstrap_quantiles(x: np.ndarray, q: tuple[float, float]) -> tuple[float, float]:
    """Quantiles of the exact bootstrap distribution of the mean (all n^n ordered resamples)."""
    n = len(x)
    means = np.sort([np.mean(c) for c in itertools.product(x, repeat=n)])
    return tuple(float(np.quantile(means, qq, method="inverted_cdf")) for qq in q)  # type: ignore[return-value]


def test_known_means_and_intervals(episodes: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    r = report(episodes, out)
    s = pd.read_csv(out / "summary.csv").set_index(["world", "agent"])
    row = s.loc[("bw-h", "mtrl0")]
    assert row["episodes"] == 12 and row["seeds"] == 3 and row["ci_method"] == "seeds (3)"
    seed_success = np.array([1.0, 0.5, 0.25])
    seed_reward = np.array([1.0, 0.25, -0.25])
    seed_len = np.array([40.0, 75.0, 70.0])
    assert row["success_rate"] == pytest.approx(seed_success.mean(), abs=1e-6)
    assert row["final_reward"] == pytest.approx(seed_reward.mean(), abs=1e-6)
    assert row["length"] == pytest.approx(seed_len.mean(), abs=1e-6)
    assert row["return"] == pytest.approx(seed_reward.mean() - 0.2, abs=1e-6)
    assert row["failure_rate"] + row["success_rate"] + row["timeout_rate"] == pytest.approx(1.0)
    # With 3 seeds, the all-minimum resample alone has probability 1/27 > 2.5%: the exact 95%
    # percentile interval is [min, max] of the seed means.
    for m, x in (("success_rate", seed_success), ("final_reward", seed_reward), ("length", seed_len)):
        assert (row[f"{m}_lo"], row[f"{m}_hi"]) == pytest.approx((x.min(), x.max()), abs=1e-6)
        assert exact_bootstrap_quantiles(x, (0.025, 0.975)) == pytest.approx((x.min(), x.max()))
    # Tables: rows are worlds, columns are agents.
    t = pd.read_csv(out / "table_reward.csv", index_col="world")
    assert list(t.index) == ["bw-e", "bw-h"] and list(t.columns) == ["random", "mtrl0", "bayes"]
    assert t.loc["bw-e", "mtrl0"] == pytest.approx(seed_reward.mean(), abs=1e-6)
    tl = pd.read_csv(out / "table_length.csv", index_col="world")
    assert tl.loc["bw-h", "random"] == 200 and tl.loc["bw-h", "bayes"] == 30
    # Scores: random 0, bayes 1, by definition.
    assert row["score_reward"] == pytest.approx((seed_reward.mean() - 0.0) / (1.0 - 0.0), abs=1e-6)
    assert row["score_length"] == pytest.approx((200 - seed_len.mean()) / (200 - 30), abs=1e-6)
    assert s.loc[("bw-e", "random"), "score_reward"] == 0 and s.loc[("bw-e", "bayes"), "score_length"] == 1
    assert r.summary.shape[0] == 6


def test_bootstrap_matches_exact_distribution() -> None:
    x = np.array([0.1, 0.9, 0.4, 0.7, 0.2])
    lo, hi = bootstrap_ci(x[:, None], seed=0)
    elo, ehi = exact_bootstrap_quantiles(x, (0.025, 0.975))
    # 10 000 draws of a 3 125-point distribution: the percentiles land within a small tolerance.
    assert lo[0] == pytest.approx(elo, abs=0.03) and hi[0] == pytest.approx(ehi, abs=0.03)
    assert BOOTSTRAP_RESAMPLES == 10_000
    # the same seed gives the same interval; another seed a (slightly) different one
    assert bootstrap_ci(x[:, None], seed=0) == (lo, hi)


def test_byte_reproducible_and_independent_of_other_groups(episodes: Path, tmp_path: Path) -> None:
    report(episodes, tmp_path / "a")
    report(episodes, tmp_path / "b")
    for name in ("summary.csv", "table_reward.csv", "table_length.csv", "REPORT.md"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    # Drop a whole world: the other world's intervals are unchanged (fresh rng per group).
    only = tmp_path / "only"
    only.mkdir()
    for p in episodes.glob("bw-h__*.csv"):
        (only / p.name).write_bytes(p.read_bytes())
    full = pd.read_csv(tmp_path / "a" / "summary.csv")
    part = report(only, tmp_path / "c").summary
    pd.testing.assert_frame_equal(
        full[full["world"] == "bw-h"].reset_index(drop=True), pd.read_csv(tmp_path / "c" / "summary.csv"))
    assert len(part) == 3


def test_one_seed_falls_back_to_episode_bootstrap(tmp_path: Path) -> None:
    d = tmp_path / "ep"
    write_group(d, "bw-h", "strl", 0, ["success", "failure", "timeout", "success"] * 5, [10, 20, 200, 30] * 5)
    r = report(d, tmp_path)
    row = r.summary.iloc[0]
    assert row["seeds"] == 1 and row["ci_method"] == "episodes (1 seed)"
    assert row["success_rate"] == pytest.approx(0.5)
    assert row["success_rate_lo"] < 0.5 < row["success_rate_hi"]
    text = (tmp_path / "REPORT.md").read_text()
    assert "single seed" in text and "episodes (1 seed)" in text


def test_report_markdown_contents(episodes: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "bw-h_variants.png").write_bytes(b"\x89PNG")
    (out / "figures" / "rollout.gif").write_bytes(b"GIF89a")
    (out / "provenance.json").write_text('{"seeds": [0, 1, 2], "software": {"git_commit": "abc123"}}')
    report(episodes, out)
    md = (out / "REPORT.md").read_text()
    assert "paper 0.92" in md and "paper 54.00" in md and "paper 0.99" in md  # SPEC section 7 numbers
    assert "![bw-h_variants](figures/bw-h_variants.png)" in md and "(figures/rollout.gif)" in md
    assert "abc123" in md and "epsilon=0.1" in md and "bw-h__mtrl0__seed2.csv" in md
    assert "score (reward)" in md and "bayes" in md


def test_cli_report(episodes: Path, tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    from mtrlx.cli import app

    res = runner.invoke(app, ["report", "--episodes-dir", str(episodes), "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "o" / "REPORT.md").exists()
    res = runner.invoke(app, ["report", "--episodes-dir", str(tmp_path / "none"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no such episodes folder" in res.output


GOOD = [HEADER, "bw-h,strl,0,0,0,A,12,success,1.0,0.8,0.1", "bw-h,strl,0,1,1,B,200,timeout,0.0,-0.4,0.1"]


@pytest.mark.parametrize(
    "lines, message",
    [
        ([], "empty file"),
        (["   "], "empty file"),
        ([HEADER], "no episode rows"),
        (["a,b,c", "1,2,3"], "missing columns world, agent"),
        ([HEADER.replace(",steps", ",length")] + GOOD[1:], "missing column steps"),
        (GOOD + ["bw-h,strl,0,2,0,A,abc,success,1.0,1.0,0.1"], "line 4: 'steps' must be a non-negative integer, got 'abc'"),
        (GOOD + ["bw-h,strl,0,2,0,A,12,won,1.0,1.0,0.1"], "line 4: outcome must be one of success, failure, timeout"),
        (GOOD + ["bw-h,strl,0,2,0,A,12,success,nan,1.0,0.1"], "line 4: 'final_reward' must be a finite number"),
        (GOOD + ["bw-h,strl,0,2,0,A,12,success,-1.0,1.0,0.1"], "line 4: final_reward '-1.0' contradicts outcome"),
        (GOOD + ["bw-h,strl,0,2,0,A,12,success,1.0"], "line 4: 'return' must be a finite number, got ''"),
        (GOOD + ["bw-h,strl,0,2,0,A,12,success,1.0,1.0,0.1,extra"], "line 4: expected 11 fields, saw 12"),
        (GOOD[:2] + ["", GOOD[2]], "line 3: empty 'world'"),
        (GOOD + ["bw-h,strl,0,1.5,0,A,12,success,1.0,1.0,0.1"], "line 4: 'episode' must be a non-negative integer"),
        (GOOD + ["bw-h,strl,-1,3,0,A,12,success,1.0,1.0,0.1"], "line 4: 'seed' must be a non-negative integer"),
    ],
)
def test_malformed_csv_refused(tmp_path: Path, lines: list[str], message: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("\n".join(lines) + ("\n" if lines else ""))
    with pytest.raises(DataError) as ei:
        read_episode_csv(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: ") and message in msg and "\n" not in msg
    # report() on the folder gives the same one-line error
    with pytest.raises(DataError, match="bad.csv"):
        report(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out" / "REPORT.md").exists()


def test_binary_and_duplicate_files_refused(tmp_path: Path) -> None:
    p = tmp_path / "bin.csv"
    p.write_bytes(HEADER.encode() + b"\n\xff\xfe\x00garbage\n")
    with pytest.raises(DataError, match=r"bin.csv: line 2: not UTF-8"):
        read_episode_csv(p)
    d = tmp_path / "dup"
    d.mkdir()
    (d / "a.csv").write_text("\n".join(GOOD) + "\n")
    (d / "b.csv").write_text("\n".join(GOOD) + "\n")
    with pytest.raises(DataError, match=r"b.csv: line 2: episode 0 of bw-h/strl seed 0 also appears in .*a.csv line 2"):
        report(d, tmp_path / "out")
    (tmp_path / "none").mkdir()
    with pytest.raises(DataError, match="no episode CSV files"):
        report(tmp_path / "none", tmp_path / "out")
