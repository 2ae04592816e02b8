"""Time and peak memory of refusing hostile input (issue 13), one subprocess per case and command.

Builds every case of the issue as real files in a temporary folder (an 87 MB, 3,000,000-row ASCII
variant is 87 MB on disk here; the tests use sparse files instead), runs ``mtrlx worlds show`` and
``mtrlx evaluate --agent bayes --episodes 5`` on each as a user would (``python -m mtrlx.cli.app``), and
prints a markdown table of exit code, wall and CPU seconds (CPU time is what the refusal costs;
wall time adds whatever else loads the machine), peak resident memory (the child's own
``ru_maxrss`` from ``os.wait4``, interpreter and imports included) and the first line of stderr.
A third row per case, ``get_world in-process``, times the refusal alone after the imports: its
seconds and the growth of the process's peak resident memory.

    python benchmarks/hostile_input.py                         # this tree
    python benchmarks/hostile_input.py --baseline /tmp/old     # also an older source tree, same run

``--baseline`` takes a source tree (e.g. ``git worktree add /tmp/old <commit>``) whose ``mtrlx`` is
put first on PYTHONPATH for the baseline rows; its cases get ``--timeout`` seconds each (the old code
took minutes and gigabytes on some). Target (README "Limits"): every refusal exit 2, one line,
< 2 s and < 300 MB.
"""

from __future__ import annotations

import argparse
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BW_H = ROOT / "worlds" / "bw-h"
MB = 1 << 20


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def black_png(path: Path, side: int) -> None:
    """A real side x side all-black RGB PNG (the issue's 420 KB, 12,000 x 12,000 file), streamed."""
    z = zlib.compressobj(9)
    row = b"\x00" * (1 + 3 * side)  # filter byte + RGB
    body = b"".join(z.compress(row) for _ in range(side)) + z.flush()
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 2, 0, 0, 0)))
        f.write(_chunk(b"IDAT", body) + _chunk(b"IEND", b""))


def filled(path: Path, size: int, head: bytes = b"", line: bytes = b"." * 28 + b"\n") -> None:
    """A real file of ``size`` bytes: ``head`` then repeated ``line``."""
    with open(path, "wb") as f:
        f.write(head)
        left = size - len(head)
        block = line * (MB // len(line))
        while left > 0:
            f.write(block[:left])
            left -= len(block)


def bw_h(dest: Path, toml: str | None = None) -> Path:
    shutil.copytree(BW_H, dest)
    if toml is not None:
        (dest / "world.toml").write_text(toml)
    return dest


def _png_12000(d: Path) -> Path:
    w = bw_h(d)
    black_png(w / "c_black.png", 12000)
    return w


def _ascii_3m(d: Path) -> Path:
    w = bw_h(d)
    filled(w / "c_tall.txt", 3_000_000 * 29)
    return w


def _identical(d: Path) -> Path:
    d.mkdir()
    for i in range(3000):
        shutil.copy(BW_H / "a_green.txt", d / f"v{i:04d}.txt")
    return d


def _txt_100(d: Path) -> Path:
    d.mkdir()
    filled(d / "a.txt", 100 * MB)
    return d


def _png_100(d: Path) -> Path:
    w = bw_h(d)
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (28, 28)).save(buf, format="PNG")
    filled(w / "c.png", 100 * MB, head=buf.getvalue()[:-12], line=b"\x00" * 4096)  # junk after the IDAT
    return w


def _toml_100(d: Path) -> Path:
    w = bw_h(d)
    filled(w / "world.toml", 100 * MB, head=b"max_steps = 200\n", line=b"# " + b"x" * 60 + b"\n")
    return w


CASES: dict[str, Callable[[Path], Path]] = {
    # Control: a valid world, accepted (exit 0); its time is the interpreter's start and imports.
    "bw-h as shipped (control, accepted)": lambda d: bw_h(d),
    "PNG 12000 x 12000 black (420 KB)": _png_12000,
    "ASCII 3,000,000 rows (87 MB)": _ascii_3m,
    "3,000 identical variant files": _identical,
    "world.toml view_size = 999": lambda d: bw_h(d, "view_size = 999\n"),
    "world.toml max_steps = 10^12": lambda d: bw_h(d, "max_steps = 1000000000000\n"),
    "world.toml weights = [1e308, 1e308]": lambda d: bw_h(d, "weights = [1e308, 1e308]\n"),
    "100 MB .txt": _txt_100,
    "100 MB .png": _png_100,
    "100 MB world.toml": _toml_100,
}


# The refusal alone, after the imports: seconds and resident-memory growth of get_world in one process.
IN_PROCESS = """
import resource, sys, time
from mtrlx.errors import MtrlxError
from mtrlx.registry import get_world
import mtrlx.evaluate.runner  # what `evaluate` has imported by then
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
try:
    get_world(sys.argv[1])
    code = 0
except MtrlxError as e:
    print("error:", e, file=sys.stderr)
    code = 2
t = time.perf_counter() - t0
print("IN_PROCESS", t, (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024)
sys.exit(code)
"""


def run(cmd: list[str], src: Path, cwd: Path, timeout: float) -> tuple[int | str, float, float, float, str, str]:
    """(exit code or 'timeout', wall s, CPU s, peak RSS MB, first stderr line, last stdout line) of
    one child process."""
    env = {**os.environ, "PYTHONPATH": str(src), "COLUMNS": "200"}
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as err, tempfile.TemporaryFile() as out:
        p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err)
        deadline = t0 + timeout
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                p.kill()
                pid, status, ru = os.wait4(p.pid, 0)
                break
            time.sleep(0.01)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)  # so Popen does not wait again
        err.seek(0)
        lines = err.read().decode("utf-8", "replace").strip().splitlines()
        out.seek(0)
        last = (out.read().decode("utf-8", "replace").strip().splitlines() or [""])[-1]
    code: int | str = "timeout" if wall > timeout else p.returncode
    first = (lines[0] if lines else "")[:110]
    if len(lines) > 1:
        first += f" (+{len(lines) - 1} lines)"
    return code, wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024, first, last  # ru_maxrss: KiB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", type=Path, help="an older source tree to run the same cases with")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per case and command")
    ap.add_argument("--only", help="run only cases whose name contains this")
    args = ap.parse_args()
    trees = [("new", ROOT)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    print("| case | command | tree | exit | wall s | CPU s | peak MB | stderr (first line) |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        for name, build in CASES.items():
            if args.only and args.only not in name:
                continue
            folder = build(base / f"case{len(list(base.iterdir()))}")
            cli = [sys.executable, "-m", "mtrlx.cli"]
            commands = {
                "worlds show": [*cli, "worlds", "show", str(folder)],
                "evaluate bayes -n 5": [*cli, "evaluate", "--agent", "bayes", "--episodes", "5", "--world",
                                        str(folder), "--out", str(base / "ep.csv"), "--runs", str(base / "runs")],
                "get_world in-process": [sys.executable, "-c", IN_PROCESS, str(folder)],
            }
            for cname, cmd in commands.items():
                for tname, src in trees:
                    code, wall, cpu, mem, first, last = run(cmd, src, base, args.timeout)
                    first = first.replace(str(base), "<tmp>").replace("|", "/")
                    if last.startswith("IN_PROCESS "):  # the refusal alone: its seconds and RSS growth
                        _, secs, grew = last.split()
                        row = f"{float(secs):.3f} | - | +{float(grew):.0f}"
                    else:
                        row = f"{wall:.2f} | {cpu:.2f} | {mem:.0f}"
                    print(f"| {name} | {cname} | {tname} | {code} | {row} | {first} |", flush=True)
            shutil.rmtree(folder)


if __name__ == "__main__":
    main()
