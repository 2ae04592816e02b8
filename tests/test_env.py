"""The environment: gymnasium conformance for every registered world, the paper's environment semantics
hand-checked on small maps, and the batched core against B single envs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import WORLDS
from gymnasium.utils.env_checker import check_env

import mtrlx  # noqa: F401  (registers the gymnasium ids)
from mtrlx.env import BUMP_REWARD, BatchedGridEnv, GridWorldEnv
from mtrlx.errors import MtrlxError
from mtrlx.registry import get_world, worlds
from mtrlx.worlds.world import BLUE, PALETTE_F, RED, WALL, World, load_world

N, S, E, W_ = 0, 1, 2, 3  # north, south, east, west

# 5 x 9 with walls; start (2, 1); red (2, 6); blue (0, 8).
SMALL = "#.......B\n..#.#....\n.S#.#.R..\n..###....\n.........\n"


def mask_of(art: str) -> np.ndarray:
    return np.array([[ch == "x" for ch in row] for row in art.split()], dtype=np.int8)


def safe_action(env: GridWorldEnv) -> int:
    """An action that does not end the episode (a bump or a move onto a non-goal cell)."""
    r, c = (int(x) for x in env._obs()["position"])
    cells = env.world.cells(env._info()["variant"])
    for a, (dr, dc) in enumerate(((-1, 0), (1, 0), (0, 1), (0, -1))):
        rr, cc = r + dr, c + dc
        if not (0 <= rr < cells.shape[0] and 0 <= cc < cells.shape[1]) or cells[rr, cc] not in (RED, BLUE):
            return a
    raise AssertionError("boxed in by goals")


# ----------------------------------------------------------------------------- every registered world


@pytest.fixture(scope="module", params=worlds.names())
def world(request: pytest.FixtureRequest) -> World:
    return get_world(request.param)


def test_check_env(world: World) -> None:
    # Made through gymnasium.make so that it has a spec (check_env then also tries the render modes).
    env = gym.make("mtrlx/World-v0", world=str(world.path), render_mode="rgb_array").unwrapped
    assert isinstance(env, GridWorldEnv)
    check_env(env, skip_render_check=False)


def test_same_seed_same_rollout(world: World) -> None:
    acts = np.random.default_rng(1).integers(4, size=world.max_steps)

    def rollout(seed: int) -> list[tuple]:
        env = GridWorldEnv(world)
        obs, info = env.reset(seed=seed)
        out: list[tuple] = [(obs["image"].tobytes(), obs["mask"].tobytes(), tuple(obs["position"]), info["variant"])]
        for a in acts:
            obs, r, term, trunc, info = env.step(int(a))
            out.append((obs["image"].tobytes(), obs["mask"].tobytes(), tuple(obs["position"]), r, term, trunc))
            if term or trunc:
                break
        return out

    for seed in (0, 7):
        assert rollout(seed) == rollout(seed)


def test_truncation_at_max_steps(world: World) -> None:
    env = GridWorldEnv(world)
    env.reset(seed=3)
    assert env.max_steps == world.max_steps == 200
    for t in range(1, world.max_steps + 1):
        _, _, term, trunc, info = env.step(safe_action(env))
        assert not term
        assert trunc == (t == world.max_steps)
        assert info["steps"] == t
    with pytest.raises(MtrlxError, match="finished episode"):
        env.step(0)


def test_variant_frequencies_follow_weights(world: World) -> None:
    env = GridWorldEnv(world)
    n = 2000
    counts = np.bincount([env.reset(seed=s)[1]["variant"] for s in range(n)], minlength=world.n_variants)
    p = world.weights
    # Within 4.5 binomial standard deviations of n * p for every variant.
    assert np.all(np.abs(counts - n * p) <= 4.5 * np.sqrt(n * p * (1 - p)) + 1e-9), (counts, p)


def test_observation_layout(world: World) -> None:
    env = GridWorldEnv(world)
    obs, info = env.reset(seed=0)
    H, W = world.shape
    assert obs["image"].shape == (3, H, W) and obs["image"].dtype == np.float32
    assert 0.0 <= obs["image"].min() and obs["image"].max() <= 1.0
    assert obs["mask"].shape == (H, W) and obs["mask"].dtype == np.int8
    assert obs["position"].shape == (2,) and obs["position"].dtype == np.int64
    assert tuple(obs["position"]) == world.start
    assert obs["mask"].sum() == sum(
        0 <= world.start[0] + dr < H and 0 <= world.start[1] + dc < W for dr, dc in world.offsets
    )
    # The start cell is black in observations (white only in files), yet seen.
    assert obs["mask"][world.start] == 1 and (obs["image"][:, world.start[0], world.start[1]] == 0).all()
    # Seen cells carry their palette colour, unseen cells are 0.
    cells = world.cells(info["variant"])
    np.testing.assert_array_equal(obs["image"], np.moveaxis(PALETTE_F[cells], -1, 0) * obs["mask"])
    assert info["variant_name"] == world.variant_names[info["variant"]]


# ----------------------------------------------------------------------------- gymnasium ids


@pytest.mark.parametrize("env_id,name", [("mtrlx/BW-H-v0", "bw-h"), ("mtrlx/BW-E-v0", "bw-e")])
def test_gym_make_paper_worlds(env_id: str, name: str) -> None:
    env = gym.make(env_id)
    obs, info = env.reset(seed=0)
    assert env.unwrapped.world.name == name
    assert tuple(obs["position"]) == load_world(WORLDS / name).start
    env.step(0)
    env.close()


def test_gym_make_world_by_name_and_folder(make_world: Callable[..., Path]) -> None:
    env = gym.make("mtrlx/World-v0", world="quad")
    _, info = env.reset(seed=0)
    assert env.unwrapped.world.n_variants == 4 and info["variant_name"] in env.unwrapped.world.variant_names
    folder = make_world({"v.txt": SMALL})
    env = gym.make("mtrlx/World-v0", world=str(folder), render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (3, 5, 9)
    assert env.render().shape == (5 * 8, 9 * 8, 3)


# ----------------------------------------------------------------------------- hand-checked semantics


@pytest.fixture
def small(make_world: Callable[..., Path]) -> GridWorldEnv:
    return GridWorldEnv(load_world(make_world({"v.txt": SMALL})))


def test_view_revealed_at_reset_and_after_moves(small: GridWorldEnv) -> None:
    obs, info = small.reset(seed=0)
    assert info == {"variant": 0, "variant_name": "v", "steps": 0}
    # 5 x 5 minus corners around (2, 1); column -1 is off the grid and simply not seen.
    assert tuple(obs["position"]) == (2, 1)
    np.testing.assert_array_equal(obs["mask"], mask_of("""
        xxx......
        xxxx.....
        xxxx.....
        xxxx.....
        xxx......"""))
    assert obs["mask"].sum() == 18
    assert np.allclose(obs["image"][:, 0, 0], 128 / 255)  # the wall at (0, 0) is grey
    assert (obs["image"][:, 0, 3] == 0).all()  # a corner of the window: unseen

    obs, r, term, trunc, info = small.step(E)  # a wall: bump
    assert (tuple(obs["position"]), r, term, trunc, info["steps"]) == ((2, 1), BUMP_REWARD, False, False, 1)
    assert obs["mask"].sum() == 18

    obs, r, term, trunc, _ = small.step(N)  # onto (1, 1): (0, 3) comes into view
    assert (tuple(obs["position"]), r, term, trunc) == ((1, 1), 0.0, False, False)
    np.testing.assert_array_equal(obs["mask"], mask_of("""
        xxxx.....
        xxxx.....
        xxxx.....
        xxxx.....
        xxx......"""))

    obs, r, *_ = small.step(W_)
    assert tuple(obs["position"]) == (1, 0) and r == 0.0 and obs["mask"].sum() == 19
    obs, r, term, trunc, _ = small.step(W_)  # the border: bump, stays
    assert (tuple(obs["position"]), r, term, trunc) == ((1, 0), BUMP_REWARD, False, False)
    obs, r, *_ = small.step(N)  # onto (0, 0)? no: it is a wall
    assert tuple(obs["position"]) == (1, 0) and r == BUMP_REWARD

    # Walk east along row 4 and reveal the bottom of the map; positions are (row, col).
    for a in (S, S, S):
        obs, *_ = small.step(a)
    assert tuple(obs["position"]) == (4, 0)
    obs, *_ = small.step(E)
    assert tuple(obs["position"]) == (4, 1)
    assert obs["mask"][4, 3] == 1 and obs["mask"][2, 3] == 1 and obs["mask"][2, 4] == 0


def test_red_and_blue_end_the_episode(make_world: Callable[..., Path]) -> None:
    env = GridWorldEnv(load_world(make_world({"v.txt": "RSB\n"})))
    env.reset(seed=0)
    _, r, term, trunc, _ = env.step(N)
    assert (r, term, trunc) == (BUMP_REWARD, False, False)
    obs, r, term, trunc, _ = env.step(E)
    assert (r, term, trunc) == (1.0, True, False) and tuple(obs["position"]) == (0, 2)
    env.reset(seed=0)
    obs, r, term, trunc, _ = env.step(W_)
    assert (r, term, trunc) == (-1.0, True, False) and tuple(obs["position"]) == (0, 0)
    assert np.allclose(obs["image"][:, 0, 0], [1, 0, 0]) and np.allclose(obs["image"][:, 0, 2], [0, 0, 1])


def test_truncation_reports_truncated_not_terminated(make_world: Callable[..., Path]) -> None:
    folder = make_world({"v.txt": "RSB\n", "world.toml": "max_steps = 3\n"})
    env = GridWorldEnv(load_world(folder))
    env.reset(seed=0)
    flags = [env.step(N)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    # A goal reached on the last allowed step is a termination, not a truncation.
    env.reset(seed=0)
    env.step(N)
    env.step(N)
    assert env.step(E)[1:4] == (1.0, True, False)
    # The max_steps argument overrides the world's.
    env = GridWorldEnv(load_world(folder), max_steps=1)
    env.reset(seed=0)
    assert env.step(N)[2:4] == (False, True)


def test_forced_variant_and_bad_inputs(make_world: Callable[..., Path]) -> None:
    env = GridWorldEnv(load_world(make_world({"a.txt": "RSB\n", "b.txt": "BSR\n"})))
    for v in (0, 1, 1, 0):
        assert env.reset(seed=0, options={"variant": v})[1]["variant"] == v
    with pytest.raises(MtrlxError):
        env.reset(options={"variant": 2})
    env.reset(seed=0)
    with pytest.raises(MtrlxError):
        env.step(4)
    with pytest.raises(MtrlxError):
        GridWorldEnv("bw-h", render_mode="human")


def test_render_rgb_array(small: GridWorldEnv) -> None:
    small.render_mode = "rgb_array"
    small.reset(seed=0)
    img = small.render()
    assert img is not None and img.shape == (5 * 8, 9 * 8, 3) and img.dtype == np.uint8
    assert tuple(img[2 * 8 + 3, 1 * 8 + 3]) == (255, 140, 0)  # the agent
    assert GridWorldEnv("bw-h").render() is None


def test_observations_are_not_aliased(small: GridWorldEnv) -> None:
    obs0, _ = small.reset(seed=0)
    keep = {k: v.copy() for k, v in obs0.items()}
    small.step(N)
    for k in keep:
        np.testing.assert_array_equal(obs0[k], keep[k])


# ----------------------------------------------------------------------------- batched == B singles


def _compare_batched(world: World, B: int, seed: int, T: int, rng: np.random.Generator) -> set[int]:
    actions = rng.integers(4, size=(T, B))
    benv = BatchedGridEnv(world, B)
    bobs, binfo = benv.reset(seed=seed)
    singles = [GridWorldEnv(world) for _ in range(B)]
    sobs = []
    for i, e in enumerate(singles):
        o, inf = e.reset(seed=seed + i)
        sobs.append(o)
        assert binfo["variant"][i] == inf["variant"] and binfo["variant_name"][i] == inf["variant_name"]
    done = np.zeros(B, dtype=bool)
    ends = set()
    for t in range(T):
        for i in range(B):
            for k in ("image", "mask", "position"):
                np.testing.assert_array_equal(bobs[k][i], sobs[i][k], err_msg=f"t={t} i={i} {k}")
        bobs, br, bterm, btrunc, binfo = benv.step(actions[t])
        for i, e in enumerate(singles):
            if done[i]:  # frozen: unchanged, reward 0, no flags
                assert (br[i], bterm[i], btrunc[i]) == (0.0, False, False)
                continue
            o, r, term, trunc, inf = e.step(int(actions[t, i]))
            sobs[i] = o
            assert (br[i], bterm[i], btrunc[i]) == (r, term, trunc), (t, i)
            assert binfo["steps"][i] == inf["steps"] and binfo["variant"][i] == inf["variant"]
            if term or trunc:
                done[i] = True
                ends.add(t + 1)
        np.testing.assert_array_equal(benv.done, done)
    return ends


def test_batched_equals_singles_small_world(make_world: Callable[..., Path]) -> None:
    # Goals close to the start so that episodes end at many different times, some by truncation.
    near = "..R...\n.#S.B.\n..#R..\n.B....\n"
    swapped = near.replace("R", "x").replace("B", "R").replace("x", "B")
    folder = make_world({"a.txt": near, "b.txt": swapped, "world.toml": "max_steps = 12\n"})
    ends = _compare_batched(load_world(folder), B=16, seed=11, T=14, rng=np.random.default_rng(0))
    assert len(ends) >= 3  # episodes ended at several different times


@pytest.mark.parametrize("name", ["bw-h", "quad"])
def test_batched_equals_singles_registered(name: str) -> None:
    _compare_batched(get_world(name), B=4, seed=5, T=205, rng=np.random.default_rng(1))


def test_batched_reset_seed_list_and_variants() -> None:
    w = get_world("bw-h")
    benv = BatchedGridEnv(w, 3)
    _, info = benv.reset(seed=[10, 3, 99])
    for i, s in enumerate((10, 3, 99)):
        assert info["variant"][i] == GridWorldEnv(w).reset(seed=s)[1]["variant"]
    _, info = benv.reset(seed=0, variants=[1, 0, 1])
    assert info["variant"].tolist() == [1, 0, 1]
    with pytest.raises(MtrlxError):
        benv.reset(seed=[1, 2])
    with pytest.raises(MtrlxError):
        benv.reset(variants=[0, 0, 2])
    with pytest.raises(MtrlxError):
        benv.step([0, 1])
    with pytest.raises(MtrlxError):
        benv.step([0, 1, 7])


def test_batched_valid_actions_and_true_cells(make_world: Callable[..., Path]) -> None:
    w = load_world(make_world({"v.txt": SMALL}))
    benv = BatchedGridEnv(w, 2)
    benv.reset(seed=0)
    # From (2, 1): north (1, 1) ok, south (3, 1) ok, east (2, 2) wall, west (2, 0) ok.
    assert benv.valid_actions().tolist() == [[True, True, False, True]] * 2
    assert (benv.true_cells()[0] == w.cells(0)).all() and benv.true_cells()[0][0, 0] == WALL


def test_batched_copy_free_observations() -> None:
    w = get_world("bw-h")
    a, b = BatchedGridEnv(w, 4), BatchedGridEnv(w, 4, copy_obs=False)
    oa, _ = a.reset(seed=2)
    ob, _ = b.reset(seed=2)
    acts = np.random.default_rng(0).integers(4, size=(30, 4))
    for t in range(30):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        for k in ob:  # read-only views of the env's buffers
            with pytest.raises(ValueError):
                ob[k][0, ...] = 0
        oa, *_ = a.step(acts[t])
        ob, *_ = b.step(acts[t])


def test_unequal_weights_frequencies(make_world: Callable[..., Path]) -> None:
    w = load_world(make_world({"a.txt": "RSB\n", "b.txt": "BSR\n", "world.toml": "weights = [1, 3]\n"}))
    n = 2000
    env = GridWorldEnv(w)
    frac = np.mean([env.reset(seed=s)[1]["variant"] for s in range(n)])
    assert abs(frac - 0.75) < 4.5 * np.sqrt(0.75 * 0.25 / n)
    _, info = BatchedGridEnv(w, n).reset(seed=0)
    assert abs(info["variant"].mean() - 0.75) < 4.5 * np.sqrt(0.75 * 0.25 / n)


# A one-row or one-column map has a position Box with low == high on that axis; gymnasium warns.
@pytest.mark.filterwarnings("ignore:.*maximum and minimum values are equal")
@pytest.mark.parametrize("text,toml", [(SMALL, ""), ("SB\n", "view_size = 1\n"), ("S\nB\n", "view_size = 7\n")])
def test_check_env_any_size(text: str, toml: str, make_world: Callable[..., Path]) -> None:
    # Non-square, tiny, a view wider than the map: the loader and the env accept any size.
    files = {"v.txt": text, "world.toml": toml} if toml else {"v.txt": text}
    w = load_world(make_world(files))
    env = gym.make("mtrlx/World-v0", world=str(w.path), render_mode="rgb_array").unwrapped
    check_env(env, skip_render_check=False)
    _compare_batched(w, B=3, seed=0, T=30, rng=np.random.default_rng(2))


@pytest.mark.parametrize("env_id", ["mtrlx/BW-H-v0", "mtrlx/BW-E-v0"])
def test_make_vec_is_the_batched_core_and_matches_sync_vector_env(env_id: str) -> None:
    """gym.make_vec with the vector entry point gives, step for step, what SyncVectorEnv over the
    single env gives on the same seeds, autoresets included (random actions, 3 x max_steps)."""
    import gymnasium as gym

    from mtrlx.env.vector import GridVectorEnv

    n = 6
    fast = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    assert isinstance(fast.unwrapped, GridVectorEnv)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
    rng = np.random.default_rng(0)
    o1, i1 = fast.reset(seed=11)
    o2, i2 = sync.reset(seed=11)
    ends = 0
    for t in range(600):
        for k in ("image", "mask", "position"):
            assert np.array_equal(o1[k], o2[k]), (t, k)
        assert np.array_equal(i1["variant"], i2["variant"]), t
        a = rng.integers(0, 4, n)
        o1, r1, te1, tr1, i1 = fast.step(a)
        o2, r2, te2, tr2, i2 = sync.step(a)
        assert np.array_equal(r1, r2) and np.array_equal(te1, te2) and np.array_equal(tr1, tr2), t
        ends += int((te1 | tr1).sum())
    assert ends >= n  # every sub-env ended and was reset at least once on average
    assert fast.single_action_space == sync.single_action_space
    fast.close()
    sync.close()
