"""Episode pictures: paths on the map, the Jacobian bonus over the map, and animated GIFs.

- :func:`run_episode` plays one episode and keeps what each step showed the agent (seen map,
  position, and for the model agents the last plan's sample mean and bonus);
- :func:`path_figure` draws it as a path on the true map (the paper's "suboptimal/optimal path");
- :func:`bonus_figure` draws ``B(s) = alpha * tanh(eps + ||dz/dx_s||)`` over the map at the start
  observation, one panel per world (the paper's "final Jacobian bonus" figure);
- :func:`episode_gif` animates seen map | samples' mean | bonus side by side;
- :func:`render_episode` is the one call the CLI and the report use (``.gif`` or ``.png`` by suffix).

Episode ``e`` of seed ``s`` here is exactly episode ``e`` of ``mtrlx evaluate --seed s --batch-size 1``
(same env seed and agent random stream); with larger batches the agent's draws are grouped
differently, so only the variant is guaranteed to match.

PNGs go through matplotlib's Agg backend; GIF frames are built with numpy and written by pillow.
Every file is written atomically.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtrlx.env import BatchedGridEnv, resolve_world
from mtrlx.errors import MtrlxError
from mtrlx.io_utils import atomic_path
from mtrlx.worlds.world import PALETTE, START, World

AGENT_COLOUR = (255, 140, 0)
#: Unseen cells in the GIF's seen-map panel: dark slate, so "unseen" differs from "seen empty" (black).
UNSEEN_RGB = (38, 42, 58)
PATH_COLOUR = "#ff8c00"
#: Brightness of unseen cells in pictures of what the agent saw.
UNSEEN_DIM = 0.3


@dataclass
class EpisodeTrace:
    """What one episode showed the agent, step by step (T steps, T + 1 observations)."""

    world: World
    agent: str
    seed: int
    episode: int
    variant: int
    positions: np.ndarray  # (T + 1, 2)
    masks: np.ndarray  # (T + 1, H, W) bool
    actions: np.ndarray  # (T,)
    means: np.ndarray | None = None  # (T, 3, H, W) the samples' mean of the plan each action used
    bonus: np.ndarray | None = None  # (T, H, W) the bonus of that plan
    outcome: str = "timeout"
    steps: int = 0
    options: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "world": self.world.name, "agent": self.agent, "seed": self.seed, "episode": self.episode,
            "variant": self.world.variant_names[self.variant], "steps": self.steps, "outcome": self.outcome,
        }


def run_episode(
    world: World | str,
    agent_name: str,
    *,
    seed: int = 0,
    episode: int = 0,
    runs: Path = Path("runs"),
    options: Mapping[str, Any] | None = None,
    agent: Any = None,
) -> EpisodeTrace:
    """Play episode ``episode`` of ``seed`` with a registry agent (or a ready ``agent``) and trace it."""
    from mtrlx.evaluate.runner import agent_rng, episode_seed, make_agent

    w = resolve_world(world)
    if agent is None:
        agent = make_agent(w, agent_name, runs=runs, seed=seed, options=options)
    if hasattr(agent, "record_trace"):
        agent.record_trace = True
    env = BatchedGridEnv(w, 1)
    obs, info = env.reset(seed=[episode_seed(seed, episode)])
    agent.reset(1, agent_rng(seed, episode))
    positions, masks, actions, means, bonus = [obs["position"][0].copy()], [obs["mask"][0] > 0], [], [], []
    while not env.done[0]:
        a = np.asarray(agent.act(obs, info, ~env.done), dtype=np.int64)
        trace = getattr(agent, "trace", None) or {}
        if "mean" in trace:
            means.append(trace["mean"][0].copy())
            bonus.append(trace["bonus"][0].copy())
        actions.append(int(a[0]))
        obs, _, _, _, info = env.step(a)
        positions.append(obs["position"][0].copy())
        masks.append(obs["mask"][0] > 0)
    fr = env.final_reward[0]
    return EpisodeTrace(
        world=w, agent=agent_name, seed=seed, episode=episode, variant=int(env.variant[0]),
        positions=np.array(positions), masks=np.array(masks), actions=np.array(actions, dtype=np.int64),
        means=np.array(means) if means else None, bonus=np.array(bonus) if bonus else None,
        outcome="success" if fr > 0 else "failure" if fr < 0 else "timeout", steps=int(env.t[0]),
        options=dict(agent.options()) if hasattr(agent, "options") else {},
    )


# ----------------------------------------------------------------------------- matplotlib figures


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(ax: Any, H: int, W: int) -> None:
    ax.set_xticks(np.arange(-0.5, W, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, H, 1), minor=True)
    ax.grid(which="minor", color=(0.25, 0.25, 0.25), linewidth=0.3)
    ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)


def _save(fig: Any, path: Path, dpi: int = 110) -> None:
    plt = _plt()
    # Fixed metadata so that the same figure gives the same bytes.
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)


def _legend(ax: Any, *, extra: Sequence[tuple[str, tuple[float, float, float]]] = (), dark: bool = False) -> None:
    """A small legend under the map: the axes' labelled artists plus ``(label, colour)`` patches."""
    from matplotlib.patches import Patch

    handles, labels = ax.get_legend_handles_labels()
    for lab, col in extra:
        handles.append(Patch(facecolor=col, edgecolor="black", linewidth=0.5))
        labels.append(lab)
    leg = ax.legend(handles, labels, fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.01),
                    ncol=min(len(labels), 4), frameon=False, handlelength=1.5)
    if dark:  # white artists need a grey key to be visible on the white page
        leg.get_frame().set_facecolor((0.3, 0.3, 0.3))
        leg.set_frame_on(True)


def map_picture(world: World, variant: int, seen: np.ndarray | None = None) -> np.ndarray:
    """``(H, W, 3)`` uint8 true map (start white); unseen cells dimmed when ``seen`` is given."""
    img = PALETTE[world.variants[variant]].astype(np.float32)
    if seen is not None:
        img[~np.asarray(seen, dtype=bool)] *= UNSEEN_DIM
    return img.astype(np.uint8)


def path_figure(trace: EpisodeTrace, path: Path, *, title: str | None = None) -> Path:
    """The episode's path on the true map; cells never seen are dimmed."""
    plt = _plt()
    w = trace.world
    H, W = w.shape
    fig, ax = plt.subplots(figsize=(4.2, 4.5))
    ax.imshow(map_picture(w, trace.variant, trace.masks[-1]), interpolation="nearest")
    p = trace.positions
    ax.plot(p[:, 1], p[:, 0], color=PATH_COLOUR, linewidth=1.6, alpha=0.9, label="agent's path")
    ax.plot(p[0, 1], p[0, 0], "o", color="white", markersize=5, markeredgecolor="black", label="start")
    ax.plot(p[-1, 1], p[-1, 0], "s", color=PATH_COLOUR, markersize=5, markeredgecolor="black", label="end")
    _grid(ax, H, W)
    dim = 0.8 * UNSEEN_DIM
    _legend(ax, extra=[("never seen (dimmed)", (dim, dim, dim))])
    s = trace.summary()
    ax.set_title(title or f"{s['world']} {s['agent']}: variant {s['variant']}, {s['steps']} steps, {s['outcome']}",
                 fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    return path


def start_observation(world: World) -> tuple[np.ndarray, np.ndarray]:
    """``(1, 3, H, W)`` image and ``(1, H, W)`` mask of what the agent sees before its first action.

    The start window is the same in every variant of the paper's worlds; variant 0 is used.
    """
    env = BatchedGridEnv(world, 1)
    obs, _ = env.reset(seed=0, variants=[0])
    return obs["image"], obs["mask"]


def bonus_map(world: World, sampler: Any, alpha: float = 1.0, *, images: np.ndarray | None = None,
              masks: np.ndarray | None = None) -> np.ndarray:
    """``(H, W)`` Jacobian bonus at an observation (default: the start observation)."""
    from mtrlx.agents.bonus import JACOBIAN_EPS, jacobian_bonus

    if images is None or masks is None:
        images, masks = start_observation(world)
    return jacobian_bonus(sampler.jacobian_norm(images, masks), alpha, JACOBIAN_EPS)[0]


def bonus_figure(
    panels: Sequence[tuple[World, np.ndarray]], path: Path, *, alpha: float = 1.0, title: str | None = None
) -> Path:
    """One heat map per ``(world, bonus (H, W))``; yellow-green = high, like the paper's figure."""
    plt = _plt()
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.7), squeeze=False)
    for ax, (w, b) in zip(axes[0], panels, strict=True):
        H, W = w.shape
        # Scaled to the panel's own maximum, so the most salient cells are yellow as in the paper.
        im = ax.imshow(b, cmap="viridis", vmin=0.0, vmax=max(float(b.max()), 1e-9), interpolation="nearest")
        # Outline the decisive cells (they differ between variants) and mark the start.
        dm = w.distinguishing_mask().astype(float)
        ax.contour(dm, levels=[0.5], colors="white", linewidths=0.6)
        ax.plot(w.start[1], w.start[0], "o", color="white", markersize=4, markeredgecolor="black", label="start")
        _grid(ax, H, W)
        ax.plot([], [], color="white", linewidth=0.8, label="cells that differ between variants")
        _legend(ax, dark=True)
        ax.set_title(f"{w.name}: Jacobian bonus at the start (alpha={alpha:g})", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    return path


# ----------------------------------------------------------------------------- GIF


def _upscale(img: np.ndarray, scale: int) -> np.ndarray:
    return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)


def _viridis(x: np.ndarray, vmax: float) -> np.ndarray:
    from matplotlib import colormaps

    v = np.clip(np.asarray(x, dtype=np.float64) / max(vmax, 1e-9), 0.0, 1.0)
    return (colormaps["viridis"](v)[..., :3] * 255).astype(np.uint8)


def episode_frames(trace: EpisodeTrace, *, scale: int = 8) -> list[np.ndarray]:
    """One ``(h, w, 3)`` uint8 frame per step: seen map | samples' mean | bonus (when the agent has them)."""
    from PIL import Image, ImageDraw

    w = trace.world
    cells = w.variants[trace.variant].copy()
    cells[cells == START] = 0  # as the agent sees it
    truth = PALETTE[cells].astype(np.float32)
    bmax = float(trace.bonus.max()) if trace.bonus is not None and trace.bonus.size else 1.0
    frames = []
    gap = np.full((w.shape[0] * scale, 4, 3), 255, dtype=np.uint8)
    T = len(trace.actions)
    for t in range(T + 1):
        seen = trace.masks[t]
        img = np.where(seen[..., None], truth, np.asarray(UNSEEN_RGB, dtype=np.float32))
        img[tuple(trace.positions[t])] = AGENT_COLOUR
        panels = [_upscale(img.astype(np.uint8), scale)]
        k = min(t, T - 1)  # the plan behind action t (the last frame repeats the last plan)
        if trace.means is not None and T > 0:
            mean = np.moveaxis(trace.means[k], 0, -1) * 255.0
            panels.append(_upscale(np.clip(mean, 0, 255).astype(np.uint8), scale))
        if trace.bonus is not None and T > 0:
            panels.append(_upscale(_viridis(trace.bonus[k], bmax), scale))
        body = np.concatenate([p for pair in zip(panels, [gap] * len(panels), strict=True) for p in pair][:-1], axis=1)
        head = np.full((14, body.shape[1], 3), 255, dtype=np.uint8)
        frame = Image.fromarray(np.concatenate([head, body], axis=0))
        labels = ["seen", "samples' mean", "bonus"][: len(panels)]
        draw = ImageDraw.Draw(frame)
        pw = w.shape[1] * scale + gap.shape[1]
        for i, lab in enumerate(labels):
            draw.text((i * pw + 2, 1), f"{lab}" + (f"  t={t}" if i == 0 else ""), fill=(0, 0, 0))
        frames.append(np.asarray(frame))
    return frames


def episode_gif(trace: EpisodeTrace, path: Path, *, scale: int = 8, fps: int = 6) -> Path:
    """Animated GIF of the episode (loops; the last frame is held a little longer)."""
    from PIL import Image

    frames = [Image.fromarray(f) for f in episode_frames(trace, scale=scale)]
    durations = [int(1000 / fps)] * len(frames)
    durations[-1] = 1500
    with atomic_path(path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=durations, loop=0,
                       optimize=False)
    return path


def render_episode(
    world: World | str,
    agent_name: str,
    out: Path,
    *,
    seed: int = 0,
    episode: int = 0,
    runs: Path = Path("runs"),
    options: Mapping[str, Any] | None = None,
    scale: int = 8,
    agent: Any = None,
) -> dict[str, Any]:
    """Play one episode and write it as a GIF (``.gif``) or a path figure (``.png``); returns its summary.
    ``agent``: one already built for the same name, runs, seed and options (else made here)."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".png"):
        raise MtrlxError(f"{out}: render writes .gif (animation) or .png (path figure)")
    trace = run_episode(world, agent_name, seed=seed, episode=episode, runs=runs, options=options, agent=agent)
    if suffix == ".gif":
        episode_gif(trace, out, scale=scale)
    else:
        path_figure(trace, out)
    return {**trace.summary(), "out": str(out)}


def make_figures(
    out_dir: Path = Path("results/figures"),
    *,
    runs: Path = Path("runs"),
    seed: int = 0,
    episode: int = 0,
    alpha: float | None = None,
    worlds: Sequence[str] = ("bw-e", "bw-h"),
    path_world: str = "bw-h",
    gif_agents: Sequence[str] = ("mtrl-alpha", "mtrl-info"),
) -> list[Path]:
    """The paper's figures from the trained models of ``runs`` (seed ``seed``).

    ``bonus_<world>.png`` and ``bonus_worlds.png`` (the Jacobian bonus at the start observation,
    mtrl-alpha's alpha),
    ``path_<world>_mtrl0.png`` / ``path_<world>_mtrl-alpha.png`` (the same episode for both agents),
    ``episode_<world>_<agent>.gif``. Returns the paths written.
    """
    from mtrlx.agents.mtrl import MTRLAlphaAgent, load_sampler
    from mtrlx.registry import get_world

    a = float(MTRLAlphaAgent.defaults["alpha"] if alpha is None else alpha)
    out_dir = Path(out_dir)
    written: list[Path] = []
    panels: list[tuple[World, np.ndarray]] = []
    for name in worlds:
        w = get_world(name)
        b = bonus_map(w, load_sampler(w, runs, seed, "alg1"), a)
        panels.append((w, b))
        written.append(bonus_figure([(w, b)], out_dir / f"bonus_{w.name}.png", alpha=a))
    if len(panels) > 1:
        written.append(bonus_figure(panels, out_dir / "bonus_worlds.png", alpha=a))
    for agent in ("mtrl0", "mtrl-alpha"):
        t = run_episode(path_world, agent, seed=seed, episode=episode, runs=runs)
        written.append(path_figure(t, out_dir / f"path_{t.world.name}_{agent}.png"))
    for agent in gif_agents:
        t = run_episode(path_world, agent, seed=seed, episode=episode, runs=runs)
        written.append(episode_gif(t, out_dir / f"episode_{t.world.name}_{agent}.gif"))
    return written


__all__ = [
    "EpisodeTrace",
    "bonus_figure",
    "bonus_map",
    "episode_frames",
    "episode_gif",
    "make_figures",
    "map_picture",
    "path_figure",
    "render_episode",
    "run_episode",
    "start_observation",
]
