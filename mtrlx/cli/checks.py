"""Checks of command-line values, run by every command before it does any work.

Each check raises ``MtrlxError`` with one line naming the flag and the value (``cli.friendly``
prints it, exit code 2), so that a bad value never costs a progress bar, a half-written file or a
traceback after minutes of work. Paths are checked for what the command will do with them: an
output file must not be a folder and must lie under a writable folder (or one that can be made);
a folder must not be a file.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from mtrlx.errors import MtrlxError


def at_least(flag: str, value: int | float | None, low: int | float) -> None:
    """``value >= low`` (``None``: not given, the default applies)."""
    if value is not None and not value >= low:
        raise MtrlxError(f"{flag} must be >= {low}, got {value}")


def one_of(flag: str, value: str | None, allowed: Iterable[str]) -> None:
    """One of the named values (``None``: not given)."""
    allowed = tuple(allowed)
    if value is not None and value not in allowed:
        raise MtrlxError(f"{flag} must be one of {', '.join(allowed)}, got {value!r}")


def seed(flag: str, value: int | None) -> None:
    """Seeds are non-negative (numpy's seeding refuses negative ones); 0 is the default."""
    at_least(flag, value, 0)


def seeds(flag: str, values: Iterable[int]) -> None:
    for v in values:
        seed(flag, v)


def positive(flag: str, value: int | float | None) -> None:
    """A finite number > 0 (counts, learning rates, scales)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise MtrlxError(f"{flag} must be > 0, got {value}")


def probability(flag: str, value: float | None, *, below_one: bool = False) -> None:
    """In [0, 1] (or [0, 1) with ``below_one``)."""
    if value is None:
        return
    ok = math.isfinite(value) and 0 <= value and (value < 1 if below_one else value <= 1)
    if not ok:
        raise MtrlxError(f"{flag} must be in [0, {'1)' if below_one else '1]'}, got {value}")


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p.parent != p:
        p = p.parent
    return p


def _creatable(flag: str, shown: Path, folder: Path) -> None:
    """``folder`` exists as a writable folder or can be made (its nearest existing ancestor is one)."""
    anc = _nearest_existing(folder)
    if not anc.is_dir():
        raise MtrlxError(f"{flag} {shown}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise MtrlxError(f"{flag} {shown}: {anc} is not writable")
    # os.access says yes to root everywhere (/proc included): try it, with a file removed at once
    try:
        fd, probe = tempfile.mkstemp(prefix=".mtrlx-probe.", dir=anc)
    except OSError as e:
        raise MtrlxError(f"{flag} {shown}: cannot write in {anc} ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(probe)


def out_file(flag: str, path: Path | None, suffixes: tuple[str, ...] = ()) -> None:
    """A file the command will write: not a folder, right suffix, under a writable folder."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise MtrlxError(f"{flag} {p}: is a folder, expected a file name")
    if suffixes and p.suffix.lower() not in suffixes:
        raise MtrlxError(f"{flag} {p}: expected a {' or '.join(suffixes)} file")
    if p.exists() and not os.access(p, os.W_OK):
        raise MtrlxError(f"{flag} {p}: is not writable")
    _creatable(flag, p, p.parent)


def out_dir(flag: str, path: Path | None) -> None:
    """A folder the command will write into (made if missing)."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise MtrlxError(f"{flag} {p}: is a file, expected a folder")
    _creatable(flag, p, p)


def in_dir(flag: str, path: Path | None, *, must_exist: bool = False) -> None:
    """A folder the command reads from: not a file (and present, with ``must_exist``)."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise MtrlxError(f"{flag} {p}: is a file, expected a folder")
    if must_exist and not p.exists():
        raise MtrlxError(f"{flag} {p}: no such folder")


def threads_from_env(value: int | None, env: str = "MTRLX_THREADS", default: int = 1) -> int:
    """``--threads`` if given, else ``$MTRLX_THREADS``, else ``default``; each must be >= 1."""
    if value is not None:
        at_least("--threads", value, 1)
        return int(value)
    raw = os.environ.get(env, "").strip()
    if not raw:
        return default
    try:
        n = int(raw)
    except ValueError:
        raise MtrlxError(f"${env} must be a positive integer, got {raw!r}") from None
    if n < 1:
        raise MtrlxError(f"${env} must be a positive integer, got {raw!r}")
    return n


__all__ = ["at_least", "in_dir", "out_dir", "out_file", "positive", "probability", "seed", "seeds",
           "threads_from_env"]
