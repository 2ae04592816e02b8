"""The documented limits on what a user may hand over, checked before any expensive work.

Every limit has a default that covers the paper's worlds and the project's generated families with
room to spare, and a reason (below). A power user raises one deliberately with an environment
variable (``MTRLX_MAX_SIDE=512 mtrlx ...``); nothing raises one by accident. Values are read at each
check, not at import, so a variable set later (or by a test) applies. A malformed value is itself a
one-line ``MtrlxError``. README "Limits" lists them; keep the two in step.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from mtrlx.errors import MtrlxError, WorldError

#: A world's rows and columns, each. 256 is 9 x the paper's 28 and above the 112 x 112 generated
#: family; the env, the models and value iteration all grow with H x W.
DEFAULT_MAX_SIDE = 256
#: Variants per world: a family of layouts (``worlds generate --layouts``) needs hundreds. 256 of the
#: largest world are 16 MiB of cells; loading checks every pair of variants (O(V^2) row compares,
#: ~0.1 s at 256 x 28 x 28). The belief planners hold at most 62 hypotheses (int64 bitmasks) and
#: refuse more in one line (``bayes`` on a larger family needs another planner).
DEFAULT_MAX_VARIANTS = 256
#: Bytes per cell of the largest world that one variant file may take: a 256 x 256 ASCII variant is
#: 66 KB, an uncompressed 16-bit RGBA PNG of it 0.5 MB; 16 bytes per cell (1 MiB) leaves room for
#: metadata chunks and follows MTRLX_MAX_SIDE when that is raised.
BYTES_PER_CELL = 16
#: A multi-variant file (``variants.grids``, mtrlx.worlds.grids): one byte per cell plus a newline per
#: row and a header line per variant, for MTRLX_MAX_VARIANTS variants of the largest side (17 MiB at
#: the defaults); it follows both limits when they are raised.
GRIDS_HEADER_BYTES = 128
#: world.toml and experiment files: a few keys, a description, one weight per variant.
DEFAULT_MAX_TOML_BYTES = 256 * 1024
#: An episode CSV: ~100 bytes per episode, so 16 MiB is ~150,000 episodes in one file.
DEFAULT_MAX_CSV_BYTES = 16 * 1024 * 1024
#: A file of runs/ (dataset, checkpoint, policy), and the decoded size of a zip's (npz's) members:
#: the largest dataset of the generated families (112 x 112, 16,000 episodes, images + masks) is
#: about 0.8 GB; 4 GiB leaves room and still refuses a file that would exhaust memory when loaded.
DEFAULT_MAX_RUNS_BYTES = 4 << 30
#: max_steps <= STEPS_PER_CELL x H x W (but always at least MIN_STEPS_BOUND): a depth-first walk
#: visits every cell of a connected grid and returns in under 2 x H x W moves, so twice that leaves
#: room for epsilon-greedy noise and bumps; a longer episode only costs memory (the collector draws
#: its random numbers per step up front) and time. The floor keeps the paper's 200 (and generous
#: values) legal on tiny test worlds.
STEPS_PER_CELL = 4
MIN_STEPS_BOUND = 1000
#: Views up to this side are always allowed, whatever the world's size (a tiny test world may use
#: any usual view).
MIN_VIEW_BOUND = 9

ENV_SIDE = "MTRLX_MAX_SIDE"
ENV_VARIANTS = "MTRLX_MAX_VARIANTS"
ENV_FILE_BYTES = "MTRLX_MAX_FILE_BYTES"
ENV_TOML_BYTES = "MTRLX_MAX_TOML_BYTES"
ENV_CSV_BYTES = "MTRLX_MAX_CSV_BYTES"
ENV_STEPS = "MTRLX_MAX_STEPS"
ENV_RUNS_BYTES = "MTRLX_MAX_RUNS_BYTES"


def _env_int(name: str, default: int) -> int:
    """A positive integer from the environment, or ``default`` when unset or empty."""
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    try:
        value = int(raw.replace("_", ""))
    except ValueError:
        raise MtrlxError(f"environment variable {name}={raw[:40]!r} is not a positive integer") from None
    if value < 1:
        raise MtrlxError(f"environment variable {name}={raw[:40]!r} is not a positive integer")
    return value


def max_side() -> int:
    return _env_int(ENV_SIDE, DEFAULT_MAX_SIDE)


def max_variants() -> int:
    return _env_int(ENV_VARIANTS, DEFAULT_MAX_VARIANTS)


def max_file_bytes() -> int:
    """Cap on one variant file: BYTES_PER_CELL per cell of the largest allowed world."""
    return _env_int(ENV_FILE_BYTES, max(1 << 20, BYTES_PER_CELL * max_side() ** 2))


def max_grids_bytes() -> int:
    """Cap on a multi-variant ``variants.grids`` file (GRIDS_HEADER_BYTES above): derived from the
    variant and side limits, so it is raised by raising them (MTRLX_MAX_VARIANTS, MTRLX_MAX_SIDE)."""
    side = max_side()
    return max_variants() * (side * (side + 2) + GRIDS_HEADER_BYTES)


def max_toml_bytes() -> int:
    return _env_int(ENV_TOML_BYTES, DEFAULT_MAX_TOML_BYTES)


def max_csv_bytes() -> int:
    return _env_int(ENV_CSV_BYTES, DEFAULT_MAX_CSV_BYTES)


def max_runs_bytes() -> int:
    return _env_int(ENV_RUNS_BYTES, DEFAULT_MAX_RUNS_BYTES)


def max_steps_bound(height: int, width: int) -> int:
    """The largest ``max_steps`` a world of this size may ask for (MTRLX_MAX_STEPS replaces it)."""
    return _env_int(ENV_STEPS, max(MIN_STEPS_BOUND, STEPS_PER_CELL * height * width))


def max_view(height: int, width: int) -> int:
    """The largest view: the smallest odd window that, corners clipped, sees the whole world from any
    cell (2 max(H, W) + 1). A larger one sees nothing more but costs its area in every step, so
    there is nothing to raise."""
    return max(MIN_VIEW_BOUND, 2 * max(height, width) + 1)


@dataclass(frozen=True)
class Limit:
    """One row of the README table (``limits_table()`` prints them)."""

    what: str
    default: str
    how_to_raise: str


def limits_table() -> list[Limit]:
    return [
        Limit("world rows and columns, each", str(DEFAULT_MAX_SIDE), ENV_SIDE),
        Limit("variants per world", str(DEFAULT_MAX_VARIANTS), ENV_VARIANTS),
        Limit("bytes per variant file", f"{BYTES_PER_CELL} x max side^2 (1 MiB)", ENV_FILE_BYTES),
        Limit("bytes per multi-variant file (variants.grids)", "variants x (side x (side + 2) + 128) (17 MiB)",
              ENV_VARIANTS),
        Limit("bytes per TOML file", f"{DEFAULT_MAX_TOML_BYTES // 1024} KiB", ENV_TOML_BYTES),
        Limit("bytes per episode CSV", f"{DEFAULT_MAX_CSV_BYTES >> 20} MiB", ENV_CSV_BYTES),
        Limit("max_steps", f"max({MIN_STEPS_BOUND}, {STEPS_PER_CELL} x H x W)", ENV_STEPS),
        Limit("bytes per runs/ file (dataset, checkpoint, policy; zip members decoded)",
              f"{DEFAULT_MAX_RUNS_BYTES >> 30} GiB", ENV_RUNS_BYTES),
        Limit("view_size", f"odd, max({MIN_VIEW_BOUND}, 2 max(H, W) + 1)", "-"),
    ]


# ----------------------------------------------------------------------------- checks


def check_size(source: str, height: int, width: int) -> None:
    """A world of ``height x width`` cells is within MTRLX_MAX_SIDE (checked from a header or a
    line count, before any cell is decoded)."""
    side = max_side()
    if height > side or width > side:
        raise WorldError(
            f"{source}: {height} x {width} cells, larger than the limit of {side} x {side} "
            f"(set {ENV_SIDE} to raise it)"
        )


def check_variant_count(source: str, count: int, *, at_least: bool = False) -> None:
    limit = max_variants()
    if count > limit:
        more = f"more than {limit}" if at_least else f"{count}, more than the limit of {limit}"
        raise WorldError(f"{source}: {more} variant files (set {ENV_VARIANTS} to raise the limit)")


def check_file_size(
    source: str, size: int, limit: int, env: str, what: str = "file", error: type[MtrlxError] = MtrlxError
) -> None:
    if size > limit:
        raise error(
            f"{source}: {what} of {_bytes(size)} is larger than the limit of {_bytes(limit)} "
            f"(set {env} to raise it)"
        )


def check_max_steps(source: str, value: object, height: int, width: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise WorldError(f"{source}: max_steps must be a positive integer, got {_short(value)}")
    bound = max_steps_bound(height, width)
    if value > bound:
        raise WorldError(
            f"{source}: max_steps = {_short(value)} is more than the limit of {bound} for a "
            f"{height} x {width} world (set {ENV_STEPS} to raise it)"
        )
    return value


def check_view(source: str, value: object, height: int, width: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1 or value % 2 == 0:
        raise WorldError(f"{source}: view_size must be a positive odd integer, got {_short(value)}")
    bound = max_view(height, width)
    if value > bound:
        raise WorldError(
            f"{source}: view_size = {_short(value)} is wider than a {height} x {width} world needs: "
            f"{bound} already sees every cell from anywhere"
        )
    return value


def check_weights(source: str, values: list[object]) -> list[float]:
    """Finite non-negative numbers whose sum is finite and positive (1e308 + 1e308 is not)."""
    out = []
    for v in values:
        ok = not isinstance(v, bool) and isinstance(v, (int, float))
        try:
            f = float(v) if ok else math.nan  # type: ignore[arg-type]
        except OverflowError:  # an integer beyond float range
            f = math.inf
        if not math.isfinite(f) or f < 0:
            raise WorldError(f"{source}: weights must be finite non-negative numbers, got {_short(v)}")
        out.append(f)
    total = sum(out)
    if not math.isfinite(total):
        raise WorldError(f"{source}: weights sum to more than the largest float (overflow); scale them down")
    if total <= 0:
        raise WorldError(f"{source}: weights sum to zero")
    return out


def _short(v: object) -> str:
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


def _bytes(n: int) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} bytes"
