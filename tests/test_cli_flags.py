"""Every command refuses every bad flag value before any work: exit 2, a short message, no traceback,
no file written, no progress bar.

To cover a new command, add it to ``CASES``: the arguments that make the rest of the line valid, and
its bad values. ``test_every_command_is_in_the_table`` fails until it is there.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from mtrlx.cli.app import app

FILE = "<a file>"  # an existing file where a folder (or a file of another kind) is expected
DIR = "<a folder>"  # an existing folder where a file is expected
UNDER_FILE = "<below a file>"  # a path that can never be made: its parent is a file
#: a folder no one can make, not even root (for whom os.access says yes everywhere): below /proc
IMPOSSIBLE = "/proc/nonexistent/x"

COMMON = [("--seed", "-1"), ("--seed", "abc"), ("--bogus-flag",)]
THREADS = [("--threads", "0"), ("--threads", "-2")]

#: command -> (arguments that make the line otherwise valid, bad (flag, value) pairs).
CASES: dict[str, tuple[list[str], list[tuple[str, ...]]]] = {
    "collect": ([], COMMON + [
        ("--episodes", "0"), ("--episodes", "-5"), ("--persistence", "1"), ("--persistence", "-0.1"),
        ("--runs", FILE), ("--runs", UNDER_FILE), ("--out", DIR), ("--out", UNDER_FILE), ("--out", "data.txt"), ("--out", IMPOSSIBLE + ".npz"),
        ("--world", "no-such-world"), ("--world", "./no/such/folder")]),
    "train-vae": ([], COMMON + THREADS + [
        ("--epochs", "0"), ("--epochs", "-1"), ("--lr", "0"), ("--lr", "nan"), ("--batch-size", "0"),
        ("--latent-dim", "0"), ("--recon-sigma", "-1"), ("--runs", FILE), ("--world", "no-such-world"),
        ("--directed", "sometimes")]),
    "train-rbm": ([], COMMON + THREADS + [
        ("--epochs", "0"), ("--lr", "-1"), ("--sigma", "0"), ("--hidden", "0"), ("--hidden", "17"),
        ("--cd-k", "0"), ("--restarts", "0"), ("--runs", FILE)]),
    "evaluate": (["--agent", "random", "--world", "bw-h"], COMMON + THREADS + [
        ("--episodes", "0"), ("--episodes", "-5"), ("--epsilon", "1.5"), ("--persist", "0"), ("--samples", "0"),
        ("--alpha", "-1"), ("--batch-size", "0"), ("--record", "-1"), ("--out", DIR), ("--out", UNDER_FILE),
        ("--out", "episodes.txt"), ("--out", IMPOSSIBLE + ".csv"), ("--runs", FILE), ("--agent", "no-such-agent"), ("--option", "no-equals"),
        ("--option", "no_such_option=1"), ("--world", "no-such-world"), ("--directed", "never"),
        ("--split", "none"), ("--split", "test")]),  # bw-h holds nothing out: --split test is refused in one line
    "render": (["--agent", "random", "--world", "bw-h"], COMMON + THREADS + [
        ("--episode", "-1"), ("--scale", "0"), ("--out", DIR), ("--out", "episode.bmp"), ("--out", UNDER_FILE),
        ("--runs", FILE), ("--agent", "no-such-agent")]),
    "report": ([], COMMON + [("--episodes-dir", FILE), ("--episodes-dir", "no-such-folder"), ("--out", FILE)]),
    "reproduce": ([], COMMON + THREADS + [
        ("--seeds", "0"), ("--episodes", "0"), ("--collect-episodes", "0"), ("--vae-epochs", "0"),
        ("--workers", "-1"), ("--runs", FILE), ("--results", FILE), ("--results", UNDER_FILE),
        ("--results", IMPOSSIBLE)]),
    "sweep": (["experiments/ablations.toml"], COMMON + THREADS + [
        ("--workers", "-1"), ("--runs", FILE), ("--results", FILE), ("--results", UNDER_FILE)]),
    "model-quality": ([], [("--seeds", "-1"), ("--bogus-flag",), ("--out", DIR), ("--out", "q.txt"),
                           ("--runs", FILE), ("--directed", "no"), *THREADS]),
    "model-figures": ([], COMMON + THREADS + [("--out", FILE), ("--runs", FILE)]),
    "worlds list": ([], [("--bogus-flag",)]),
    "worlds show": (["bw-h"], [("--scale", "0"), ("--png", DIR), ("--png", "w.gif"), ("--variant", "9"),
                               ("--bogus-flag",)]),
    "worlds export": (["bw-h"], [("--format", "bmp"), ("--out", FILE), ("--bogus-flag",)]),
    "worlds generate": (["--out", "generated"], COMMON + [
        ("--out", FILE), ("--out", UNDER_FILE), ("--size", "0"), ("--size", "-28"), ("--variants", "1"),
        ("--variants", "17"), ("--marker", "nowhere"), ("--walls", "-2"), ("--max-steps", "0"),
        ("--goal-size", "0")]),
    "agents list": ([], [("--bogus-flag",)]),
    "models list": ([], [("--bogus-flag",)]),
    "train": ([], COMMON + [("--runs", FILE), ("--runs", UNDER_FILE), ("--world", "no-such-world"),
                            ("--model", "no-such-model"), ("--config", "no-equals")]),
    "train-policy": (["--world", "bw-e"], COMMON + [
        ("--steps", "0"), ("--algo", "a2c"), ("--bonus", "rnd"), ("--beta", "-1"), ("--beta", "nan"),
        ("--num-envs", "0"), ("--obs", "pixels"), ("--runs", FILE), ("--world", "no-such-world")]),
}

#: Functions that do a command's work; replaced by a tripwire, so a check that comes too late fails
#: at once instead of running the work.
WORK = ["mtrlx.data.collect:collect", "mtrlx.models.train:train_vae_for", "mtrlx.models.train:train_rbm_for",
        "mtrlx.evaluate.runner:evaluate", "mtrlx.analysis.render:render_episode", "mtrlx.analysis.report:report",
        "mtrlx.experiments:run", "mtrlx.models.quality:quality_rows", "mtrlx.worlds.world:export_world",
        "mtrlx.analysis.figures:world_figure", "mtrlx.models.plugin:train_model", "mtrlx.learned.train:train_policy"]


def _import_the_package() -> None:
    """Import every module of mtrlx before any tripwire is set: a module first imported while one is
    set (``models.ensure`` does ``from mtrlx.data.collect import collect``) would keep the tripwire
    as its own name for the work after the test, and the next test file to use it would fail."""
    import importlib
    import pkgutil

    import mtrlx

    for m in pkgutil.walk_packages(mtrlx.__path__, "mtrlx."):
        if m.name.endswith("__main__"):  # runs the command line
            continue
        try:
            importlib.import_module(m.name)
        except ImportError:  # a module of an extra that is not installed
            pass


_import_the_package()


def _commands(group: object, prefix: str = "") -> list[str]:
    out = []
    for name, cmd in getattr(group, "commands", {}).items():
        if getattr(cmd, "commands", None) is not None:
            out += _commands(cmd, f"{prefix}{name} ")
        else:
            out.append(f"{prefix}{name}")
    return out


def test_every_command_is_in_the_table() -> None:
    missing = sorted(set(_commands(typer.main.get_command(app))) - set(CASES))
    assert not missing, f"add {missing} to CASES in tests/test_cli_flags.py (with its bad flag values)"


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


CASE_LIST = [(cmd, bad) for cmd, (_, bads) in CASES.items() for bad in bads]


@pytest.mark.parametrize(("command", "bad"), CASE_LIST, ids=[f"{c}:{' '.join(b)}" for c, b in CASE_LIST])
def test_bad_flag_is_refused_before_any_work(
    command: str, bad: tuple[str, ...], runner: CliRunner, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    import importlib

    fx = tmp_path / "fixtures"
    fx.mkdir()
    (fx / "file.txt").write_text("not a folder\n")
    (fx / "folder").mkdir()
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)

    def tripwire(*a: object, **k: object) -> None:
        raise AssertionError(f"{command} {' '.join(bad)}: work started before the flags were checked")

    for target in WORK:
        mod, _, attr = target.partition(":")
        monkeypatch.setattr(importlib.import_module(mod), attr, tripwire)
    subst = {FILE: str(fx / "file.txt"), DIR: str(fx / "folder"), UNDER_FILE: str(fx / "file.txt" / "x" / "out.csv")}
    base, _ = CASES[command]
    args = [*command.split(), *base, *(subst.get(b, b) for b in bad)]
    before = _files(tmp_path)
    r = runner.invoke(app, args)
    err = r.stderr
    assert r.exit_code == 2, (args, r.exit_code, r.stdout, err, r.exception)
    assert "Traceback" not in err + r.stdout
    assert 1 <= len(err.strip().splitlines()) <= 3, err
    assert "error" in err.lower()
    assert "━" not in err, "a progress bar was drawn before the error"
    assert _files(tmp_path) == before, "a file was written"


def test_version_and_help_defaults(runner: CliRunner) -> None:
    import mtrlx
    from mtrlx.data.collect import CollectConfig
    from mtrlx.models.rbm import RBMConfig
    from mtrlx.models.vae import VAEConfig

    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.strip() == f"mtrlx {mtrlx.__version__}"
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    project = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())["project"]
    assert project["version"] == mtrlx.__version__
    collect_help = runner.invoke(app, ["collect", "--help"], terminal_width=200).stdout
    assert f"[default: {CollectConfig.episodes}]" in collect_help and "CollectConfig" not in collect_help
    vae, rbm = VAEConfig(), RBMConfig()
    vh = " ".join(runner.invoke(app, ["train-vae", "--help"], terminal_width=200).stdout.replace("│", " ").split())
    for v in (vae.epochs, vae.lr, vae.batch_size, vae.latent_dim, vae.recon_sigma):
        assert f"(default: {v})" in vh, v
    rh = " ".join(runner.invoke(app, ["train-rbm", "--help"], terminal_width=200).stdout.replace("│", " ").split())
    for v in (rbm.epochs, rbm.lr, rbm.sigma, rbm.k, rbm.restarts):
        assert f"(default: {v})" in rh, v


#: (extra, the modules it brings): made unimportable by ``_without`` below.
RL = ("stable_baselines3", "sb3_contrib")
DASK = ("distributed",)

#: A command that needs an extra, run without it: one line naming the extra, exit 2, before any work.
MISSING_EXTRA = [
    (RL, "rl", ["train-policy", "--algo", "ppo", "--world", "bw-e", "--steps", "64"]),
    (RL, "rl", ["train-policy", "--algo", "recurrent-ppo", "--world", "bw-e", "--steps", "64"]),
    (RL, "rl", ["evaluate", "--agent", "ppo", "--world", "bw-e", "--episodes", "2"]),
    (RL, "rl", ["evaluate", "--agent", "recurrent-ppo", "--world", "bw-e", "--episodes", "2"]),
    (RL, "rl", ["render", "--agent", "ppo", "--world", "bw-e"]),
    (RL, "rl", ["reproduce", "--quick", "--agents", "ppo", "--worlds", "bw-e"]),
    (RL, "rl", ["sweep", "experiments/quick.toml", "--set", "agents=recurrent-ppo", "--set", "worlds=bw-e"]),
    (DASK, "dask", ["reproduce", "--quick", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1"]),
    (DASK, "dask", ["sweep", "experiments/quick.toml", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1"]),
]


def _without(monkeypatch: pytest.MonkeyPatch, modules: tuple[str, ...]) -> None:
    """Make ``modules`` (and their submodules) unimportable, as on a machine without their extra:
    ``None`` in ``sys.modules`` makes ``import`` raise ImportError, whether or not they are installed."""
    import sys

    for name in list(sys.modules):
        if name.split(".")[0] in modules:
            monkeypatch.delitem(sys.modules, name)
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)


@pytest.mark.parametrize(("modules", "extra", "args"), MISSING_EXTRA, ids=[" ".join(a[:3]) for _, _, a in MISSING_EXTRA])
def test_a_missing_extra_is_one_line_naming_it(
    modules: tuple[str, ...], extra: str, args: list[str], runner: CliRunner, tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import importlib

    repo = Path(__file__).resolve().parent.parent
    args = [str(repo / a) if a.startswith("experiments/") else a for a in args]
    if args[0] in ("reproduce", "sweep"):
        args += ["--runs", str(tmp_path / "runs"), "--results", str(tmp_path / "results")]
    elif args[0] in ("train-policy", "evaluate", "render"):
        args += ["--runs", str(tmp_path / "runs")]
    monkeypatch.chdir(tmp_path)
    _without(monkeypatch, modules)

    def tripwire(*a: object, **k: object) -> None:
        raise AssertionError(f"{' '.join(args)}: work started before the missing extra was found")

    for target in WORK:
        mod, _, attr = target.partition(":")
        monkeypatch.setattr(importlib.import_module(mod), attr, tripwire)
    r = runner.invoke(app, args)
    err = r.stderr
    assert r.exit_code == 2, (args, r.exit_code, r.stdout, err, r.exception)
    assert "Traceback" not in err + r.stdout
    assert len(err.strip().splitlines()) == 1, err
    assert f"needs the {extra} extra" in err and f"mtrlx[{extra}]" in err, err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "results").exists()


def test_rl2_trains_and_evaluates_without_the_rl_extra(runner: CliRunner, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """RL² is the project's own loop on torch: it needs no stable-baselines3."""
    monkeypatch.chdir(tmp_path)
    _without(monkeypatch, RL)
    r = runner.invoke(app, ["train-policy", "--algo", "rl2", "--world", "bw-e", "--steps", "512", "--num-envs", "8"])
    assert r.exit_code == 0, (r.stdout, r.stderr, r.exception)
    assert (tmp_path / "runs" / "bw-e" / "policy_rl2_seed0.zip").is_file()
    r = runner.invoke(app, ["evaluate", "--agent", "rl2", "--world", "bw-e", "--episodes", "2"])
    assert r.exit_code == 0, (r.stdout, r.stderr, r.exception)
    assert (tmp_path / "results" / "episodes" / "bw-e__rl2__seed0.csv").is_file()
