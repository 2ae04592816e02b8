"""report: statistics on hand-made CSVs with known answers, the written files, and refusal of bad CSVs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mtrlx.analysis.report import report
from mtrlx.errors import DataError
from mtrlx.evaluate.episodes import read_episode_csv
from mtrlx.evaluate.stats import mean_interval

HEADER = "world,agent,seed,episode,variant,variant_name,steps,outcome,final_reward,return,epsilon"


def write_group(d: Path, world: str, agent: str, seed: int, outcomes: list[str], steps: list[int],
                name: str | None = None, **options: object) -> Path:
    fr = [{"success": 1.0, "failure": -1.0, "timeout": 0.0}[o] for o in outcomes]
    df = pd.DataFrame({
        "world": world, "agent": agent, "seed": seed, "episode": range(len(outcomes)), "variant": 0,
        "variant_name": "A", "steps": steps, "outcome": outcomes, "final_reward": fr,
        "return": [f - 0.2 for f in fr], **({"epsilon": 0.1} if agent != "random" else {}), **options,
    })
    p = d / (name or f"{world}__{agent}__seed{seed}.csv")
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


def test_known_means_and_intervals(episodes: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    r = report(episodes, out)
    s = pd.read_csv(out / "summary.csv").set_index(["world", "agent"])
    row = s.loc[("bw-h", "mtrl0")]
    assert row["episodes"] == 12 and row["seeds"] == 3 and row["interval"].startswith("t over 3 seed means")
    seed_success = np.array([1.0, 0.5, 0.25])
    seed_reward = np.array([1.0, 0.25, -0.25])
    seed_len = np.array([40.0, 75.0, 70.0])
    assert row["success_rate"] == pytest.approx(seed_success.mean(), abs=1e-6)
    assert row["final_reward"] == pytest.approx(seed_reward.mean(), abs=1e-6)
    assert row["length"] == pytest.approx(seed_len.mean(), abs=1e-6)
    assert row["return"] == pytest.approx(seed_reward.mean() - 0.2, abs=1e-6)
    assert row["failure_rate"] + row["success_rate"] + row["timeout_rate"] == pytest.approx(1.0)
    # The interval is over the three seed means (not the 12 episodes), clipped to the metric's range.
    for m, x, bounds in (("success_rate", seed_success, (0, 1)), ("final_reward", seed_reward, (-1, 1)),
                         ("length", seed_len, (0, 200))):  # bw-h: max_steps 200
        _, lo, hi = mean_interval(x)
        assert (row[f"{m}_lo"], row[f"{m}_hi"]) == pytest.approx(tuple(np.clip([lo, hi], *bounds)), abs=1e-6)
    # Tables: rows are agent specs, columns are worlds.
    t = pd.read_csv(out / "table_reward.csv", index_col="agent")
    assert list(t.columns) == ["bw-e", "bw-h"] and list(t.index) == ["random", "mtrl0", "bayes"]
    assert t.loc["mtrl0", "bw-e"] == pytest.approx(seed_reward.mean(), abs=1e-6)
    tl = pd.read_csv(out / "table_length.csv", index_col="agent")
    assert tl.loc["random", "bw-h"] == 200 and tl.loc["bayes", "bw-h"] == 30
    # Scores: random 0, bayes 1, by definition.
    assert row["score_reward"] == pytest.approx((seed_reward.mean() - 0.0) / (1.0 - 0.0), abs=1e-6)
    assert row["score_length"] == pytest.approx((200 - seed_len.mean()) / (200 - 30), abs=1e-6)
    assert s.loc[("bw-e", "random"), "score_reward"] == 0 and s.loc[("bw-e", "bayes"), "score_length"] == 1
    assert r.summary.shape[0] == 6
    # bayes succeeded in all 12 episodes: no spread over seeds; the table says what the bound is over.
    md = (out / "REPORT.md").read_text()
    assert "1.00 [1.00, 1.00]" not in md and "1.000 [1.000, 1.000]" not in md
    assert "1.00 (≥0.470†)" in md and "Clopper-Pearson" in md  # 2 * 0.025^(1/12) - 1 = 0.4707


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


def test_one_seed_falls_back_to_episode_interval(tmp_path: Path) -> None:
    d = tmp_path / "ep"
    write_group(d, "bw-h", "strl", 0, ["success", "failure", "timeout", "success"] * 5, [10, 20, 200, 30] * 5)
    r = report(d, tmp_path)
    row = r.summary.iloc[0]
    assert row["seeds"] == 1 and row["interval"] == "episodes (1 seed): within-model only"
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
    # the paper's Tables 1 and 2 beside the paper's agents; no design notes in the report
    assert "| `mtrl0` | " in md and " | 0.92 |" in md and " | 54.00 |" in md and "SPEC" not in md
    assert "![bw-h_variants](figures/bw-h_variants.png)" in md and "(figures/rollout.gif)" in md
    assert "abc123" in md and "epsilon=0.1" in md and "bw-h__mtrl0__seed2.csv" in md
    assert "score (reward)" in md and "bayes" in md


def test_cli_report(episodes: Path, tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    from mtrlx.cli.app import app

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


def test_rows_are_agent_specs_from_columns_not_file_names(tmp_path: Path) -> None:
    """Two runs of one agent with different options are two rows, whatever the files are called."""
    d = tmp_path / "ep"
    for s in range(3):
        write_group(d, "bw-h", "mtrl0", s, ["success"] * 4, [40 + s] * 4, name=f"a{s}.csv")
        # same file-name pattern an old run would use, but a non-default option in the columns
        write_group(d, "bw-h", "mtrl0", s, ["success", "failure"] * 2, [60] * 4, name=f"bw-h__mtrl0__seed{s}.csv",
                    epsilon=0.3)
        write_group(d, "bw-h", "strl", s, ["timeout"] * 4, [200] * 4)
    r = report(d, tmp_path / "out")
    assert list(r.summary["agent"]) == ["strl", "mtrl0", "mtrl0 [epsilon=0.3]"]
    s = r.summary.set_index("agent")
    assert s.loc["mtrl0", "success_rate"] == 1.0 and s.loc["mtrl0 [epsilon=0.3]", "success_rate"] == 0.5
    assert s.loc["mtrl0 [epsilon=0.3]", "agent_name"] == "mtrl0" and s.loc["mtrl0", "options"] != s.loc[
        "mtrl0 [epsilon=0.3]", "options"]
    md = (tmp_path / "out" / "REPORT.md").read_text()
    # the paper's BW-H numbers (Tables 1, 2) only beside the paper's agent run as written
    assert "| `mtrl0` | 1.00 (≥0.470†) | 0.92 |" in md  # 2 * 0.025^(1/12) - 1 over 12 episodes
    assert "| `mtrl0 [epsilon=0.3]` | 0.00 (all equal†) | – |" in md


def _stamp(csv: Path, code: str | None) -> None:
    d = {"step": "evaluate"} if code is None else {"step": "evaluate", "code": code}
    csv.with_name(csv.name + ".stamp.json").write_text(json.dumps(d))


def test_warns_when_tables_mix_code_versions(episodes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = sorted(episodes.glob("*.csv"))
    report(episodes, tmp_path / "none")  # no stamps: nothing to warn
    assert "warning" not in capsys.readouterr().err and "different versions" not in (
        tmp_path / "none" / "REPORT.md").read_text()
    for f in files:
        _stamp(f, "c0ffee" * 4)
    _stamp(files[0], None)  # a stamp without a code says nothing either way
    r = report(episodes, tmp_path / "same")
    assert r.warnings == [] and "warning" not in capsys.readouterr().err
    _stamp(files[3], "deadbeef" * 3)
    r = report(episodes, tmp_path / "mixed")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2 different versions of the code" in err[0] and files[3].name in err[0]
    md = (tmp_path / "mixed" / "REPORT.md").read_text()
    assert err[0] in md and err[0] in (tmp_path / "mixed" / "claims.md").read_text()
    files[5].with_name(files[5].name + ".stamp.json").write_text("{not json")
    with pytest.raises(DataError, match=r"stamp.json: unreadable stamp"):
        report(episodes, tmp_path / "bad")


def _runs(d: Path, world: str, agent: str, per_seed_steps: list[int], outcomes: list[list[str]] | None = None,
          episodes: int = 50) -> None:
    for s, st in enumerate(per_seed_steps):
        o = outcomes[s] if outcomes else ["success"] * episodes
        write_group(d, world, agent, s, o, [st] * len(o))


def test_claims_are_paired_over_seeds(tmp_path: Path) -> None:
    """The issue's case: 4 of 5 seeds shorter, one longer. Pooled episodes would make it look certain;
    over seeds it is p = 0.041, which does not survive Holm's correction over the report's claims,
    and the reward claim, not significant, fails."""
    d = tmp_path / "ep"
    base = [50, 50, 50, 50, 50]
    alpha = [51.05, 45.59, 45.83, 46.25, 44.90]
    alpha_steps = [round(x * 100) for x in alpha]  # integer steps: scale lengths by 100 to keep the decimals
    _runs(d, "bw-h", "mtrl0", [b * 100 for b in base])
    _runs(d, "bw-h", "mtrl-alpha", alpha_steps)
    fails = [["success"] * 49 + ["failure"]] * 4 + [["success"] * 50]
    _runs(d, "bw-h", "strl", [190] * 5, [["timeout"] * 40 + ["success"] * 10] * 5)
    _runs(d, "bw-h", "bayes", [20] * 5, fails)  # bayes shorter than everyone: the floor holds
    r = report(d, tmp_path / "out")
    c = pd.read_csv(tmp_path / "out" / "claims.csv").set_index("claim")
    short = c.loc["BW-H: mtrl-alpha shorter than mtrl0 (paper 45.8 vs 54.0)"]
    assert short["seeds"] == 5 and short["test"] == "paired t over seeds"
    assert short["per_seed"] == "+105 -441 -417 -375 -510"
    assert short["each_way"] == "1 longer, 4 shorter, 0 tied" and 0.03 < short["p"] < 0.05
    # p = 0.041 alone would hold at 5%; among the report's claims, Holm's correction takes it away
    assert short["p_holm"] >= 0.05 and short["verdict"] == "fails" and "Holm-adjusted" in short["why"]
    assert short["p_signflip"] == pytest.approx(4 / 32)
    reward = c.loc["BW-H: mtrl-alpha reward above mtrl0 (paper 0.99 vs 0.92)"]
    assert reward["verdict"] == "fails" and "not significant" in reward["why"]  # all 1.00: no difference
    far = c.loc["BW-H: strl reward below mtrl0 by more than 0.25 (paper: 0.21-0.23 vs 0.92-0.99)"]
    assert far["verdict"] == "holds" and far["hi"] < -0.25
    floor = c.loc["BW-H: no agent that is not told the variant is shorter than bayes"]
    assert floor["verdict"] == "holds"
    # the paper's length 54.0: 50 x 100 steps is far above it, and it says so
    above = c.loc["BW-H: mtrl0 length not above the paper's 54.00"]
    assert above["verdict"] == "fails" and "wholly above" in above["why"]
    assert set(r.claims["verdict"]) <= {"holds", "fails", "inconclusive", "untestable"}
    assert (c["p_holm"].dropna() >= c["p"].dropna().reindex(c["p_holm"].dropna().index)).all()
    md = (tmp_path / "out" / "claims.md").read_text()
    assert "**fails**" in md and "**holds**" in md and "pooled" in md and "paired" in md


def test_claims_with_one_seed_are_untestable(tmp_path: Path) -> None:
    d = tmp_path / "ep"
    _runs(d, "bw-h", "mtrl0", [50])
    _runs(d, "bw-h", "mtrl-alpha", [45])
    r = report(d, tmp_path / "out")
    c = r.claims.set_index("claim")
    assert c.loc["BW-H: mtrl-alpha shorter than mtrl0 (paper 45.8 vs 54.0)", "verdict"] == "untestable"
    assert "rest on 1 seeds" in (tmp_path / "out" / "claims.md").read_text()


def test_foreign_columns_refused(tmp_path: Path) -> None:
    p = tmp_path / "foreign.csv"
    p.write_text(HEADER + ",\n" + "bw-h,strl,0,0,0,A,12,success,1.0,0.8,0.1,7\n")
    with pytest.raises(DataError, match=r"foreign.csv: line 1: column 12 has no name"):
        read_episode_csv(p)
    q = tmp_path / "other.csv"
    q.write_text("name,score\nalice,3\n")
    with pytest.raises(DataError) as ei:
        report(tmp_path, tmp_path / "out")
    assert "\n" not in str(ei.value) and ("foreign.csv" in str(ei.value) or "other.csv" in str(ei.value))


def test_claims_per_option_set_and_unknown_agents(tmp_path: Path) -> None:
    """A claim about mtrl-alpha vs mtrl0 is made for each option set both ran with; an agent this
    installation does not know is labelled by the options that vary between its runs."""
    d = tmp_path / "ep"
    for eps in (0.1, 0.2):
        for s in range(3):
            for agent, steps in (("mtrl0", 50 + s), ("mtrl-alpha", 45 + s)):
                write_group(d, "bw-h", agent, s, ["success"] * 4, [steps] * 4,
                            name=f"{agent}_{eps}_{s}.csv", epsilon=eps)
            write_group(d, "bw-h", "plug-in", s, ["success"] * 4, [60] * 4, name=f"p{eps}_{s}.csv", epsilon=eps)
    r = report(d, tmp_path / "out")
    claims = set(r.claims["claim"])
    assert "BW-H: mtrl-alpha shorter than mtrl0 (paper 45.8 vs 54.0)" in claims
    assert "BW-H: mtrl-alpha [epsilon=0.2] shorter than mtrl0 [epsilon=0.2] (paper 45.8 vs 54.0)" in claims
    assert not any("mtrl-alpha [epsilon=0.2] shorter than mtrl0 (" in c for c in claims)
    assert {"plug-in [epsilon=0.1]", "plug-in [epsilon=0.2]"} <= set(r.summary["agent"])


def test_evaluate_with_options_writes_its_own_file_and_report_shows_both(
    tmp_path: Path, runner, monkeypatch: pytest.MonkeyPatch,  # type: ignore[no-untyped-def]
) -> None:
    from mtrlx.cli.app import app

    monkeypatch.chdir(tmp_path)
    base = ["evaluate", "--agent", "oracle", "--world", "bw-e", "--episodes", "6"]
    assert runner.invoke(app, base).exit_code == 0
    default = tmp_path / "results" / "episodes" / "bw-e__oracle__seed0.csv"
    first = default.read_bytes()
    r = runner.invoke(app, [*base, "--option", "epsilon=0.5"])
    assert r.exit_code == 0, r.stderr
    variant = tmp_path / "results" / "episodes" / "bw-e__oracle[epsilon=0.5]__seed0.csv"
    assert variant.is_file() and default.read_bytes() == first  # the default run is untouched
    # an option equal to the default is the default run, by the same name
    assert runner.invoke(app, [*base, "--option", "epsilon=0.1"]).exit_code == 0
    assert sorted(p.name for p in (tmp_path / "results" / "episodes").glob("*.csv")) == [
        "bw-e__oracle[epsilon=0.5]__seed0.csv", "bw-e__oracle__seed0.csv"]
    res = report(tmp_path / "results" / "episodes", tmp_path / "out", quiet=True)
    assert {"oracle", "oracle [epsilon=0.5]"} <= set(res.table_reward.index.astype(str))


def test_holm_adjustment_by_hand() -> None:
    from mtrlx.analysis.multiplicity import holm

    adj = holm([0.01, 0.04, 0.03, float("nan"), 0.005])
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1, then running maximum
    assert adj[[4, 0, 2, 1]] == pytest.approx([0.02, 0.03, 0.06, 0.06]) and np.isnan(adj[3])


def test_claim_inconclusive_when_the_two_intervals_disagree_and_identical_runs_merged(tmp_path: Path) -> None:
    """Seed lengths 54, 56, 57, 57, 57 against the paper's 54.0: the skewness-corrected interval
    [50.2, 57.3] contains it, the plain t [54.6, 57.8] does not: neither verdict is shown alone.
    mtrl0 with the likelihood posterior ran the very same per-seed values: one row, not two."""
    d = tmp_path / "ep"
    _runs(d, "bw-h", "mtrl0", [54, 56, 57, 57, 57])
    for s, st in enumerate([54, 56, 57, 57, 57]):
        write_group(d, "bw-h", "mtrl0", s, ["success"] * 50, [st] * 50, name=f"bw-h__mtrl0[lik]__seed{s}.csv",
                    posterior="likelihood")
    r = report(d, tmp_path / "out")
    c = r.claims.set_index("claim")
    rows = [k for k in c.index if "length not above the paper's 54.00" in k]
    assert rows == ["BW-H: mtrl0 = mtrl0 [posterior=likelihood] (identical per-seed values) length not above "
                    "the paper's 54.00"]
    row = c.loc[rows[0]]
    assert row["verdict"] == "inconclusive" and "plain t interval [54.581" in row["why"]
    assert 0 < row["p"] < 0.05
