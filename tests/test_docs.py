"""The documentation stays true to the code: cited README sections exist, every module has an API page.

- Every README section that a docstring, comment or config file cites (``README "Name"``,
  ``README 'Name'``, ``README section "Name"``, ``README's "Name"``) is a heading of README.md: the
  heading equals the cited name or starts with it followed by ``,``, ``:`` or `` (``
  ("Differences from the paper" cites "Differences from the paper, and why").
- Every module under ``mtrlx/`` (names not starting with ``_``; a package's ``__init__`` stands for
  the package) appears as ``::: mtrlx.<module>`` in some ``docs/api/*.md``, and those pages are what
  ``docs/gen_api.py`` writes.
- Every ``mtrlx/...`` path the README names exists, and the README's Limits table names every limit
  of ``mtrlx.limits``.

Pure file reads: no network, no mkdocs (CI builds the site with ``mkdocs build --strict``).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

# README "X", README 'X', README section "X", README's "X" (straight or curly quotes).
CITATION = re.compile(r"""\bREADME(?:'s)?(?:\s+section)?\s+(["'\u201c\u2018])(.+?)["'\u201d\u2019]""")
SCANNED = ["mtrlx/**/*.py", "benchmarks/*.py", "benchmarks/*.md", "tests/*.py", "examples/**/*.py",
           "examples/**/*.toml", "worlds/**/*.md", "worlds/**/*.toml", "experiments/*.toml", "docs/*.md",
           "results/**/README.md", "pyproject.toml", "setup.py", "ARCHITECTURE.md", "MANIFEST.in", ".ci/run"]


def readme_headings() -> list[str]:
    """Headings of README.md outside fenced code blocks, without the leading #s."""
    out, fenced = [], False
    for line in README.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if m and not fenced:
            out.append(m.group(2))
    return out


def cited_sections() -> list[tuple[str, str]]:
    """``(file:line, cited name)`` for every README section citation in the scanned files."""
    found = []
    for pattern in SCANNED:
        for path in sorted(ROOT.glob(pattern)):
            if "_data" in path.parts or not path.is_file() or path == Path(__file__).resolve():
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
                for m in CITATION.finditer(line):
                    found.append((f"{path.relative_to(ROOT)}:{n}", m.group(2)))
    return found


def heading_matches(cited: str, heading: str) -> bool:
    plain = heading.replace("`", "")
    return any(h == cited or (h.startswith(cited) and h[len(cited):len(cited) + 1] in (",", ":", " ")
                              and h[len(cited):].lstrip()[:1] in (",", ":", "("))
               for h in (heading, plain))


def test_citation_pattern_reads_the_forms_in_use():
    line = """x (README "Running on a cluster"), y README 'Statistics' z README section "Plugins"."""
    assert [m.group(2) for m in CITATION.finditer(line)] == ["Running on a cluster", "Statistics", "Plugins"]
    assert heading_matches("Differences from the paper", "Differences from the paper, and why")
    assert heading_matches("Worlds beyond the paper", "Worlds beyond the paper: generated families and a scale study")
    assert not heading_matches("Limit", "Limits")


def test_every_cited_readme_section_exists():
    headings = readme_headings()
    cites = cited_sections()
    assert cites, "no README citations found: the pattern or the scanned globs are wrong"
    missing = [f"{where}: README section {name!r}" for where, name in cites
               if not any(heading_matches(name, h) for h in headings)]
    assert not missing, "cited README sections that are not headings of README.md:\n" + "\n".join(missing)


def public_modules() -> set[str]:
    mods = set()
    for path in (ROOT / "mtrlx").rglob("*.py"):
        rel = path.relative_to(ROOT / "mtrlx")
        if any(p.startswith("_") for p in rel.parts[:-1]):
            continue
        if rel.name == "__init__.py":
            mods.add(".".join(("mtrlx", *rel.parts[:-1])))
        elif not rel.name.startswith("_"):
            mods.add(".".join(("mtrlx", *rel.parts[:-1], rel.stem)))
    return mods


def test_every_module_has_an_api_page():
    documented = set()
    for page in (ROOT / "docs" / "api").glob("*.md"):
        documented |= set(re.findall(r"^:::\s+(mtrlx(?:\.\w+)*)\s*$", page.read_text(encoding="utf-8"), re.M))
    missing = sorted(public_modules() - documented)
    assert not missing, f"modules without an API page (run python docs/gen_api.py): {missing}"
    gone = sorted(documented - public_modules())
    assert not gone, f"API pages name modules that do not exist (run python docs/gen_api.py): {gone}"


def test_api_pages_are_what_gen_api_writes():
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "gen_api.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_api_pages_are_in_the_site_navigation():
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for page in sorted((ROOT / "docs" / "api").glob("*.md")):
        assert f"api/{page.name}" in nav, f"docs/api/{page.name} is not in mkdocs.yml's nav"


def test_readme_paths_exist():
    text = README.read_text(encoding="utf-8")
    paths = sorted(set(re.findall(r"\bmtrlx/[a-z0-9_/]+(?:\.py)?", text)))
    missing = [p for p in paths if not (ROOT / p.rstrip("/")).exists()]
    assert not missing, f"README names paths that do not exist: {missing}"


def test_readme_limits_table_names_every_limit():
    from mtrlx.limits import limits_table

    text = README.read_text(encoding="utf-8")
    section = text[text.index("### Limits"):]
    section = section[:section.index("\n## ")]
    for limit in limits_table():
        if limit.how_to_raise != "-":
            assert f"`{limit.how_to_raise}`" in section, f"README Limits table lacks {limit.how_to_raise}"


def test_readme_results_block_is_generated_from_the_committed_results() -> None:
    """Every number and count of the README's results block comes from results/ (never typed):
    a re-run reproduction that changes one fails here until the block is regenerated."""
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "readme_results.py"), "--check"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
