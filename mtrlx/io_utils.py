"""Atomic writes, provenance, and bounded reading: every output goes through a temp file and a
rename; every file a user hands over is read with a size cap (refused by its size alone)."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import stat
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mtrlx.errors import MtrlxError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temp path beside ``path``; rename it over ``path`` only if the block succeeds."""
    path = Path(path)
    try:  # a folder that cannot be made or written is the user's path, not a crash: one line
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise MtrlxError(f"{path}: cannot write there ({e.strerror or e})") from None
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes 0600 files; outputs should get the usual umask-respecting mode
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def file_lock(path: str | os.PathLike[str], what: str = "") -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (``filelock``: a lock file, released if the holder dies)
    for the block. Two processes that need the same missing output take turns: the second waits,
    then finds the output made and reuses it instead of making it again."""
    from filelock import FileLock

    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MtrlxError(f"{p}: cannot make the lock's folder ({e.strerror or e})") from None
    with FileLock(str(p)):
        yield


def remove_partial(path: str | os.PathLike[str]) -> int:
    """Delete the temp files ``atomic_path`` left beside ``path`` when its writer was killed
    (a SIGKILL or a broken process pool runs no cleanup); returns how many. Called before a
    task is run again, so an interrupted run leaves nothing behind once it is resumed."""
    p = Path(path)
    n = 0
    for tmp in p.parent.glob(f".{p.name}.*.tmp"):
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
            n += 1
    return n


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def git_commit() -> str:
    """The current commit of the source tree (with ``-dirty`` if modified), or ``unknown``.

    Outputs (``results/``, ``runs/``) do not count as modifications: a reproduce rewrites committed
    results (stamps, tables), which said nothing about the code that made them (``reproduce`` also
    reads this once, before writing anything).
    """
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)results", ":(exclude)runs"],
            cwd=root, capture_output=True, text=True, timeout=5,
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def builtin_dir(kind: str) -> Path | None:
    """The folder of the committed ``worlds`` or ``experiments``: inside the installed package
    (``mtrlx/_data/<kind>``, copied there by the wheel's build) or, in a checkout (an editable
    install), the repository's top-level folder. ``None`` if neither exists."""
    from importlib import resources

    packaged = Path(str(resources.files("mtrlx") / "_data" / kind))
    if packaged.is_dir():
        return packaged
    checkout = Path(__file__).resolve().parent.parent / kind
    return checkout if checkout.is_dir() else None


def provenance() -> dict[str, str]:
    """Package versions and git commit, stored beside every result."""
    import numpy

    info = {"python": platform.python_version(), "numpy": numpy.__version__, "git_commit": git_commit()}
    for mod in ("torch", "pandas", "gymnasium"):
        try:
            info[mod] = __import__(mod).__version__
        except ImportError:  # pragma: no cover
            info[mod] = "missing"
    from mtrlx import __version__

    info["mtrlx"] = __version__
    return info


# ----------------------------------------------------------------------------- bounded reading


def read_bounded(
    path: str | os.PathLike[str],
    limit: int,
    env: str,
    *,
    what: str = "file",
    error: type[MtrlxError] = MtrlxError,
) -> bytes:
    """The bytes of ``path``, refused by its size alone when over ``limit`` (stat before read).

    ``env`` names the variable that raises the limit (for the message). Only regular files are read
    (a FIFO or a device would block or never end); the read itself stops at ``limit + 1`` bytes, so a
    file that grows, or lies about its size (``/proc``), still costs no more than the limit.
    """
    from mtrlx.limits import check_file_size

    p = Path(path)
    try:
        st = os.stat(p)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{p}: not a regular file")
        check_file_size(str(p), st.st_size, limit, env, what, error)
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise error(f"{p}: unreadable ({e.strerror or e})") from None
    if len(data) > limit:
        raise error(f"{p}: {what} is larger than the limit of {limit} bytes (set {env} to raise it)")
    return data


def check_stored(path: str | os.PathLike[str], what: str, error: type[MtrlxError] = MtrlxError) -> None:
    """Refuse a file of ``runs/`` before it is decoded: not a regular file, larger than
    ``MTRLX_MAX_RUNS_BYTES``, or (a zip: ``.npz`` datasets, policy files) members whose decoded
    sizes, read from the zip's directory, add up to more (a small file can inflate to gigabytes)."""
    import zipfile

    from mtrlx.limits import ENV_RUNS_BYTES, check_file_size, max_runs_bytes

    p = Path(path)
    limit = max_runs_bytes()
    try:
        st = os.stat(p)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{p}: not a regular file")
        check_file_size(str(p), st.st_size, limit, ENV_RUNS_BYTES, what, error)
        if zipfile.is_zipfile(p):
            with zipfile.ZipFile(p) as z:
                total = sum(i.file_size for i in z.infolist())
            check_file_size(str(p), total, limit, ENV_RUNS_BYTES, f"{what} (decoded)", error)
    except OSError as e:
        raise error(f"{p}: unreadable ({e.strerror or e})") from None
    except zipfile.BadZipFile:
        raise error(f"{p}: unreadable or truncated {what}") from None


def read_toml_bounded(
    path: str | os.PathLike[str],
    *,
    limit: int | None = None,
    error: type[MtrlxError] = MtrlxError,
) -> dict[str, Any]:
    """Parse a TOML file read with :func:`read_bounded` (MTRLX_MAX_TOML_BYTES by default).

    Every fault is one line naming the file: too large, not UTF-8, invalid TOML (with tomllib's line
    and column), or nested too deeply for the parser (tomllib recurses per level).
    """
    from mtrlx.limits import ENV_TOML_BYTES, max_toml_bytes

    p = Path(path)
    raw = read_bounded(p, max_toml_bytes() if limit is None else limit, ENV_TOML_BYTES, what="TOML file", error=error)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise error(f"{p}: line {line}: not UTF-8 text (byte {e.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{p}: invalid TOML ({e})") from None
    except RecursionError:
        raise error(f"{p}: invalid TOML (nested too deeply)") from None


def csv_columns(raw: bytes, *, max_line: int = 64 * 1024) -> list[str]:
    """The column names on the first line of a CSV's bytes, without parsing the rest, so that a
    foreign file is refused by its header before a parser spends time and memory on its body."""
    import csv

    first = raw[:max_line].split(b"\n", 1)[0].rstrip(b"\r").decode("utf-8", errors="replace")
    return next(csv.reader([first]), [])
