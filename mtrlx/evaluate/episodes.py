"""The per-episode CSV as the report reads it: checked reading, agent specs, code stamps.

``read_episode_csv`` checks one file (any fault is one ``DataError`` line naming the file and the
line); ``read_episodes`` concatenates files and refuses an episode present twice. ``agent_specs``
gives each row its *agent spec*, the row key of every table: the agent's name alone when it ran
with its registered defaults (``mtrl0``), else the name with the options that differ from them
(``mtrl0 [posterior=likelihood]``), decided from the option columns, never from file names, so two
runs of one agent with different options never merge into one row. Record columns
(``mtrlx.agents.base.RECORDS``: what an episode ran with, e.g. ``planner_used``, ``fallback``) are data,
never options: they do not enter the spec, so ``bayes`` with its defaults is the row ``bayes``
whichever planner ``planner=auto`` chose. ``code_stamps`` reads the
``"code"`` fingerprint that ``reproduce`` writes beside each CSV (``<csv>.stamp.json``).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mtrlx.errors import DataError
from mtrlx.io_utils import csv_columns, read_bounded
from mtrlx.limits import ENV_CSV_BYTES, max_csv_bytes

REQUIRED_COLUMNS = ("world", "agent", "seed", "episode", "variant", "steps", "outcome", "final_reward", "return")
INT_COLUMNS = ("seed", "episode", "variant", "steps")
FLOAT_COLUMNS = ("final_reward", "return")
OUTCOMES = ("success", "failure", "timeout")
#: Columns every evaluate CSV may carry that are not agent options.
NON_OPTION_COLUMNS = frozenset(REQUIRED_COLUMNS) | {"variant_name", "split"}
#: Values of the ``split`` column (present only on worlds with a held-out set).
SPLIT_VALUES = ("train", "test")
#: Columns the report adds to what it read (never options).
SPEC_COLUMNS = ("spec", "spec_options")


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_episode_csv(path: str | Path) -> pd.DataFrame:
    """Read and check one per-episode CSV; any fault is a one-line ``DataError`` naming the file.

    The result has the typed required columns, the option columns as strings, and ``_line`` (the
    line number in the file, header = 1) for later messages.
    """
    path = Path(path)
    # Bounded (mtrlx.limits): refused by its size alone over MTRLX_MAX_CSV_BYTES, a foreign file
    # by its header alone, before pandas spends time and memory on the body.
    raw = read_bounded(path, max_csv_bytes(), ENV_CSV_BYTES, what="episode CSV", error=DataError)
    head = csv_columns(raw)
    if raw.strip() and not any(c in head for c in REQUIRED_COLUMNS):
        raise DataError(f"{path}: not an mtrlx episode CSV (missing columns {', '.join(REQUIRED_COLUMNS)})")
    if not raw.strip():
        raise DataError(f"{path}: empty file, not an episode CSV")
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise DataError(f"{path}: line {line}: not UTF-8 text, not an episode CSV") from None
    try:
        # Everything as text first: type checks below then report the offending line and value.
        # Blank lines are kept (as empty rows) so that row i is line i + 2.
        df = pd.read_csv(io.BytesIO(raw), dtype=str, keep_default_na=False, skip_blank_lines=False)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty file, not an episode CSV") from None
    except pd.errors.ParserError as e:
        m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", str(e))
        if m:
            raise DataError(
                f"{path}: line {m.group(2)}: expected {m.group(1)} fields, saw {m.group(3)}"
            ) from None
        raise DataError(f"{path}: malformed CSV ({str(e).strip().splitlines()[-1]})") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(
            f"{path}: not an mtrlx episode CSV (missing column{'s' if len(missing) > 1 else ''} "
            f"{', '.join(missing)})"
        )
    unnamed = [i for i, c in enumerate(df.columns) if not str(c).strip() or str(c).startswith("Unnamed: ")]
    if unnamed:
        raise DataError(f"{path}: line 1: column {unnamed[0] + 1} has no name, not an mtrlx episode CSV")
    if df.columns.duplicated().any():
        dup = sorted(set(df.columns[df.columns.duplicated()]))
        raise DataError(f"{path}: line 1: duplicate column {', '.join(dup)}")
    # A trailing blank line is not a row; blank lines inside the data are faults reported below.
    while len(df) and (df.iloc[-1].fillna("") == "").all():
        df = df.iloc[:-1]
    if len(df) == 0:
        raise DataError(f"{path}: no episode rows (only a header)")
    df = df.fillna("")  # short rows give NaN; treat them like empty fields
    lines = np.arange(len(df)) + 2

    def fail(i: int, msg: str) -> None:
        raise DataError(f"{path}: line {int(lines[i])}: {msg}")

    out = pd.DataFrame(index=df.index)
    for col in ("world", "agent"):
        s = df[col].str.strip()
        bad = np.flatnonzero((s == "").to_numpy())
        if bad.size:
            fail(int(bad[0]), f"empty {col!r}")
        out[col] = s
    for col in INT_COLUMNS:
        v = pd.to_numeric(df[col].str.strip(), errors="coerce")
        arr = v.to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(arr) | (arr != np.round(arr)) | (arr < 0))
        if bad.size:
            fail(int(bad[0]), f"{col!r} must be a non-negative integer, got {df[col].iloc[int(bad[0])]!r}")
        out[col] = arr.astype(np.int64)
    o = df["outcome"].str.strip()
    bad = np.flatnonzero(~o.isin(OUTCOMES).to_numpy())
    if bad.size:
        fail(int(bad[0]), f"outcome must be one of {', '.join(OUTCOMES)}, got {df['outcome'].iloc[int(bad[0])]!r}")
    out["outcome"] = o
    for col in FLOAT_COLUMNS:
        arr = pd.to_numeric(df[col].str.strip(), errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            fail(int(bad[0]), f"{col!r} must be a finite number, got {df[col].iloc[int(bad[0])]!r}")
        out[col] = arr
    # The final reward must agree with the outcome, or the tables would mix two meanings of "reward".
    sign = np.sign(out["final_reward"].to_numpy())
    expect = out["outcome"].map({"success": 1.0, "failure": -1.0, "timeout": 0.0}).to_numpy()
    bad = np.flatnonzero(sign != expect)
    if bad.size:
        i = int(bad[0])
        fail(i, f"final_reward {df['final_reward'].iloc[i]!r} contradicts outcome {out['outcome'].iloc[i]!r}")
    for col in df.columns:
        if col not in NON_OPTION_COLUMNS:
            out[col] = df[col]
    if "variant_name" in df.columns:
        out["variant_name"] = df["variant_name"]
    if "split" in df.columns:  # only on worlds with a held-out set (World.test)
        bad = np.flatnonzero(~df["split"].isin(SPLIT_VALUES).to_numpy())
        if bad.size:
            fail(int(bad[0]), f"split must be train or test, got {df['split'].iloc[int(bad[0])]!r}")
        out["split"] = df["split"]
    out["_line"] = lines
    out["_file"] = str(path)
    return out.reset_index(drop=True)


def episode_files(episodes_dir: str | Path) -> list[Path]:
    """The ``*.csv`` files directly under ``episodes_dir``, sorted by name."""
    d = Path(episodes_dir)
    if not d.is_dir():
        raise DataError(f"{d}: no such episodes folder (make it with `mtrlx evaluate` or `mtrlx reproduce`)")
    files = sorted(p for p in d.glob("*.csv") if p.is_file())
    if not files:
        raise DataError(f"{d}: no episode CSV files (make them with `mtrlx evaluate` or `mtrlx reproduce`)")
    return files


def read_episodes(files: Iterable[str | Path]) -> pd.DataFrame:
    """Concatenate checked episode CSVs, with their agent specs (``with_specs``); an episode of one
    (world, spec, seed) present twice is refused, naming both places (with a ``split`` column, of one
    (world, spec, seed, split): a ``--split train`` and a ``--split test`` run of one seed go together)."""
    frames = [read_episode_csv(p) for p in files]
    if not frames:
        raise DataError("no episode CSV files given")
    # Specs first: runs of one agent with different options may share seeds and episode numbers.
    df = with_specs(pd.concat(frames, ignore_index=True, sort=False))
    key = ["world", "spec", "seed", "episode"] + (["split"] if "split" in df.columns else [])
    dup = df.duplicated(key, keep=False) if "split" not in df.columns else \
        df.assign(split=df["split"].fillna("")).duplicated(key, keep=False)
    dup = df.duplicated(key, keep=False)
    if dup.any():
        rows = df[dup].sort_values(key + ["_file", "_line"])
        a, b = rows.iloc[0], rows.iloc[1]
        raise DataError(
            f"{b['_file']}: line {b['_line']}: episode {b['episode']} of {b['world']}/{b['spec']} seed "
            f"{b['seed']} also appears in {a['_file']} line {a['_line']}"
        )
    return df



def by_split(df: pd.DataFrame) -> pd.DataFrame:
    """Episodes of worlds with a held-out set (a ``split`` column) as worlds of their own, ``<world>
    [train]`` and ``<world> [test]``, so that every table, summary row, score and claim is per split;
    the column is then dropped (idempotent). A frame without the column is returned as it is: the
    tables of worlds without a split are what they were."""
    if "split" not in df.columns:
        return df
    d = df.copy()
    has = d["split"].notna() & (d["split"].astype(str) != "")
    d.loc[has, "world"] = d.loc[has, "world"].astype(str) + " [" + d.loc[has, "split"].astype(str) + "]"
    return d.drop(columns="split")


# ----------------------------------------------------------------------------- agent specs


def record_columns(df: pd.DataFrame) -> list[str]:
    """The record columns of an episode frame: the built-in ``RECORDS`` and the ``record_names`` of
    the registered agents it holds (a plugin's own records), in the frame's order."""
    from mtrlx.agents.base import RECORDS  # here: reading a CSV needs the agents only when asked this

    names = set(RECORDS)
    if "agent" in df.columns:
        for agent in pd.unique(df["agent"]):
            names.update(_agent_attr(str(agent), "record_names") or ())
    return [c for c in df.columns if c in names]


def option_columns(df: pd.DataFrame) -> list[str]:
    """The agent-option columns of an episode frame (what evaluate adds after its own columns, less
    the record columns, ``record_columns``)."""
    skip = set(record_columns(df))
    return [c for c in df.columns if c not in NON_OPTION_COLUMNS and c not in SPEC_COLUMNS and c not in skip
            and not str(c).startswith("_")]


def _agent_attr(agent: str, attr: str) -> Any:
    """An attribute of the registered agent (its class), or None for an agent this installation
    does not know or that has no such attribute."""
    from mtrlx.errors import MtrlxError
    from mtrlx.registry import agents

    try:
        obj = agents.get(agent)
    except MtrlxError:
        return None
    return getattr(obj, attr, None)


def _agent_defaults(agent: str) -> Mapping[str, Any] | None:
    """The registered agent's defaults, or None for an agent this installation does not know."""
    d = _agent_attr(agent, "defaults")
    return d if isinstance(d, Mapping) else None


def _text(v: Any) -> str:
    """An option value as the CSV spells it (floats as ``%.6g``, so typed and re-read frames agree)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    return str(v).strip()


def _same(value: str, default: Any) -> bool:
    """Does a CSV option value equal the registered default? Numbers compare as numbers."""
    if isinstance(default, (bool, np.bool_)):
        return value.lower() == str(bool(default)).lower()
    if isinstance(default, (int, float, np.integer, np.floating)):
        try:
            return math.isclose(float(value), float(default), rel_tol=1e-5, abs_tol=1e-12)
        except ValueError:
            return False
    if default is None:
        return value in ("", "None")
    return value == str(default)


def spec_label(agent: str, options: Mapping[str, str]) -> str:
    """``mtrl0`` or ``mtrl0 [posterior=likelihood]``: the name plus the non-default options, sorted."""
    return agent + (" [" + ", ".join(f"{k}={v}" for k, v in sorted(options.items())) + "]" if options else "")


def agent_specs(df: pd.DataFrame) -> tuple[pd.Series, pd.Series]:
    """Per row: the agent spec label and its non-default options as text (``"k=v, ..."``, "" if none).

    An option counts as non-default when its value differs from the agent's registered default, or
    when the agent has no such option (a CSV from an older version: shown rather than hidden). A
    column that is empty for the row (another agent's option) is skipped. For an agent this
    installation does not know, the options that vary between its runs make the label, so
    different runs still never merge.
    """
    opts = option_columns(df)
    labels = pd.Series("", index=df.index, dtype=object)
    extra = pd.Series("", index=df.index, dtype=object)
    if df.empty:
        return labels, extra
    for agent, g in df.groupby("agent", sort=False):
        defaults = _agent_defaults(str(agent))
        # Label each distinct option combination once (a CSV has one per file), then broadcast.
        combo = g.groupby(opts, dropna=False, sort=False).ngroup() if opts else pd.Series(0, index=g.index)
        first = g.loc[~combo.duplicated(), opts]
        text = [{c: _text(v) for c, v in zip(opts, r, strict=True)} for r in first.itertuples(index=False)]
        varying = [c for c in opts if len({t[c] for t in text}) > 1]
        for gid, values in zip(combo[~combo.duplicated()], text, strict=True):
            if defaults is None:
                diff = {c: values[c] for c in varying if values[c] != ""}
            else:
                diff = {c: v for c, v in values.items() if v != "" and (c not in defaults or not _same(v, defaults[c]))}
            idx = combo.index[combo.to_numpy() == gid]
            labels.loc[idx] = spec_label(str(agent), diff)
            extra.loc[idx] = ", ".join(f"{k}={v}" for k, v in sorted(diff.items()))
    return labels, extra


def with_specs(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with the columns ``spec`` and ``spec_options`` (see ``agent_specs``)."""
    labels, extra = agent_specs(df)
    return df.assign(spec=labels, spec_options=extra)


# ----------------------------------------------------------------------------- code stamps


def code_stamps(files: Iterable[str | Path]) -> dict[Path, str | None]:
    """Per CSV, the ``"code"`` fingerprint in ``<csv>.stamp.json`` (None: no stamp, or no such key).

    A stamp that is not valid JSON is a ``DataError``: it claims to describe the CSV and cannot.
    """
    out: dict[Path, str | None] = {}
    for f in files:
        p = Path(f)
        sp = p.with_name(p.name + ".stamp.json")
        if not sp.is_file():
            out[p] = None
            continue
        try:
            d = json.loads(sp.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise DataError(f"{sp}: unreadable stamp ({e})") from None
        code = d.get("code") if isinstance(d, dict) else None
        out[p] = str(code) if code is not None else None
    return out


def code_warning(stamps: Mapping[Path, str | None]) -> str | None:
    """One line if the stamped CSVs came from more than one version of the code, else None."""
    by_code: dict[str, list[Path]] = {}
    for p, c in stamps.items():
        if c is not None:
            by_code.setdefault(c, []).append(p)
    if len(by_code) < 2:
        return None
    parts = [f"{c[:12]} ({len(ps)} file{'s' if len(ps) > 1 else ''}, e.g. {sorted(ps)[0].name})"
             for c, ps in sorted(by_code.items(), key=lambda kv: (-len(kv[1]), kv[0]))]
    return (f"warning: the episode CSVs of these tables come from {len(by_code)} different versions of the code: "
            + "; ".join(parts) + " - rows may not be comparable; regenerate them with one version")


__all__ = [
    "NON_OPTION_COLUMNS", "OUTCOMES", "REQUIRED_COLUMNS", "agent_specs", "code_stamps", "code_warning",
    "episode_files", "option_columns", "read_episode_csv", "record_columns", "read_episodes", "sha256_file", "spec_label", "with_specs",
]
