"""The documentation stays true to the code: cited sections exist, every module has an API page.

- Every section that a docstring, comment or config file cites is a heading where it says:
  ``README "Name"`` (also ``README 'Name'``, ``README section "Name"``, ``README's "Name"``) a
  heading of README.md or of a page in ``docs/`` (the README is the site's front page, and its long
  sections moved to those pages), ``docs/page.md, "Name"`` a heading of that page. A heading matches
  when it equals the cited name or starts with it followed by ``,``, ``:`` or `` (``
  ("Differences from the paper" cites "Differences from the paper, and why").
- Every relative link of README.md and of the docs pages (``[x](docs/paper.md#anchor)``,
  ``[x](#anchor)``, ``[x](results/figures/f.png)``) names a file that exists and, with ``#``, an
  anchor of its headings (as Python-Markdown's ``toc`` makes them, which GitHub's agree with here).
- Every module under ``mtrlx/`` (names not starting with ``_``; a package's ``__init__`` stands for
  the package) appears as ``::: mtrlx.<module>`` in some ``docs/api/*.md``, and those pages are what
  ``docs/gen_api.py`` writes.
- Every ``mtrlx/...`` path the README and the docs pages name exists, and the Limits table of
  ``docs/worlds.md`` names every limit of ``mtrlx.limits``.
- The site builds with ``mkdocs build --strict`` (no warning), and no Sphinx role (``:func:`x```)
  is left raw in its HTML (skipped, with the reason, where the ``docs`` extra is not installed).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"

# README "X", README 'X', README section "X", README's "X" (straight or curly quotes).
CITATION = re.compile(r"""\bREADME(?:'s)?(?:\s+section)?\s+(["'\u201c\u2018])(.+?)["'\u201d\u2019]""")
# docs/page.md, "X" and docs/page.md "X": a section of that page.
DOCS_CITATION = re.compile(r"""\b(docs/[\w/-]+\.md),?(?:\s+section)?\s+["\u201c](.+?)["\u201d]""")
SCANNED = ["mtrlx/**/*.py", "benchmarks/*.py", "benchmarks/*.md", "tests/*.py", "examples/**/*.py",
           "examples/**/*.toml", "worlds/**/*.md", "worlds/**/*.toml", "experiments/*.toml", "docs/*.md",
           "results/**/README.md", "pyproject.toml", "setup.py", "ARCHITECTURE.md", "MANIFEST.in", ".ci/run"]


def headings(path: Path) -> list[str]:
    """Headings of a Markdown file outside fenced code blocks, without the leading #s."""
    out, fenced = [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if m and not fenced:
            out.append(m.group(2))
    return out


def readme_headings() -> list[str]:
    return headings(README)


def site_pages() -> list[Path]:
    """README.md and the hand-written pages of the site (the API pages hold only ``:::`` lines)."""
    return [README] + sorted(DOCS.glob("*.md"))


def _scanned_lines():
    for pattern in SCANNED:
        for path in sorted(ROOT.glob(pattern)):
            if "_data" in path.parts or not path.is_file() or path == Path(__file__).resolve():
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
                yield f"{path.relative_to(ROOT)}:{n}", line


def cited_sections() -> list[tuple[str, str]]:
    """``(file:line, cited name)`` for every README section citation in the scanned files."""
    return [(where, m.group(2)) for where, line in _scanned_lines() for m in CITATION.finditer(line)]


def cited_page_sections() -> list[tuple[str, str, str]]:
    """``(file:line, page, cited name)`` for every ``docs/page.md "Name"`` citation."""
    return [(where, m.group(1), m.group(2)) for where, line in _scanned_lines() for m in DOCS_CITATION.finditer(line)]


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
    known = [h for page in site_pages() for h in headings(page)]
    cites = cited_sections()
    assert cites, "no README citations found: the pattern or the scanned globs are wrong"
    missing = [f"{where}: README section {name!r}" for where, name in cites
               if not any(heading_matches(name, h) for h in known)]
    assert not missing, "cited sections that are not headings of README.md or docs/*.md:\n" + "\n".join(missing)


def test_every_cited_docs_section_exists():
    cites = cited_page_sections()
    assert cites, "no docs/page.md citations found: the pattern or the scanned globs are wrong"
    missing = [f"{where}: {page} section {name!r}" for where, page, name in cites
               if not (ROOT / page).is_file() or not any(heading_matches(name, h) for h in headings(ROOT / page))]
    assert not missing, "cited docs sections that do not exist:\n" + "\n".join(missing)


def slug(heading: str) -> str:
    """The anchor Python-Markdown's ``toc`` gives a heading (mkdocs; GitHub's agree on these)."""
    import unicodedata

    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_links_of_the_readme_and_the_docs_resolve():
    """Every relative link names a file that exists and, with ``#``, one of its headings' anchors.
    In docs pages ``readme.md`` is the README (docs/hooks.py puts it there) and ``results/`` the
    repository's (the hook adds its figures)."""
    bad = []
    for page in site_pages():
        text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            if not path:
                dest = page
            elif page != README and path == "readme.md":
                dest = README
            elif page != README and path.startswith("results/"):
                dest = ROOT / path
            else:
                dest = (page.parent / path).resolve()
            if not dest.exists():
                bad.append(f"{page.relative_to(ROOT)}: {target} (no such file)")
            elif anchor and anchor not in {slug(h) for h in headings(dest)}:
                bad.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    assert not bad, "broken links:\n" + "\n".join(bad)


def test_readme_is_a_front_page():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 400, f"README.md has {len(lines)} lines; move long sections to docs/"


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
    missing = []
    for page in site_pages():
        paths = sorted(set(re.findall(r"\bmtrlx/[a-z0-9_/]+(?:\.py)?", page.read_text(encoding="utf-8"))))
        missing += [f"{page.relative_to(ROOT)}: {p}" for p in paths if not (ROOT / p.rstrip("/")).exists()]
    assert not missing, f"README.md and docs/ name paths that do not exist: {missing}"


def test_limits_table_names_every_limit():
    from mtrlx.limits import limits_table

    text = (DOCS / "worlds.md").read_text(encoding="utf-8")
    section = text[text.index("## Limits"):]
    section = section[:section.index("\n## ")] if "\n## " in section else section
    for limit in limits_table():
        if limit.how_to_raise != "-":
            assert f"`{limit.how_to_raise}`" in section, f"docs/worlds.md Limits table lacks {limit.how_to_raise}"


def test_readme_results_block_is_generated_from_the_committed_results() -> None:
    """Every number and count of the README's results block, and every include block of README.md
    and docs/*.md, comes from results/ (never typed): a re-run reproduction that changes one fails
    here until the pages are regenerated."""
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "readme_results.py"), "--check"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


ROLE_IN_HTML = re.compile(r":(?:py:)?(?:mod|func|class|meth|attr|data|obj|exc|const):(?:`|<code>)")


def test_the_site_builds_strictly_with_no_raw_role(tmp_path):
    """``mkdocs build --strict`` (not quiet: quiet drops the warnings strict counts) passes, and the
    docstrings' Sphinx roles are rendered as cross-references or code, never as ``:func:`x```."""
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install -e '.[docs]')")
    pytest.importorskip("mkdocstrings", reason="the docs extra is not installed (pip install -e '.[docs]')")
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)], cwd=ROOT,
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "WARNING" not in r.stderr, r.stderr
    raw = []
    for html in sorted(site.rglob("*.html")):
        for m in ROLE_IN_HTML.finditer(html.read_text(encoding="utf-8")):
            raw.append(f"{html.relative_to(site)}: {m.group(0)}")
    assert not raw, "raw Sphinx roles in the built site:\n" + "\n".join(raw[:20])
    api = (site / "api" / "evaluate" / "index.html").read_text(encoding="utf-8")
    assert "autorefs" in api, "no cross-reference in the API page: the roles were not converted"
    assert (site / "results" / "figures").is_dir() and (site / "readme" / "index.html").is_file()


def test_results_readme_names_every_entry_under_results():
    """results/README.md names each file or folder under results/ (a name, a path or a glob in
    backticks; a folder named with a trailing ``/`` covers what is in it), with its command."""
    import fnmatch

    results = ROOT / "results"
    # the entries are the first cells of the tables' rows (a heading's `folder/` covers nothing)
    entries = " ".join(line.split("|")[1] for line in (results / "README.md").read_text(encoding="utf-8").splitlines()
                       if line.startswith("|") and not line.startswith("|---"))
    tokens = {tok.rstrip("/") for tok in re.findall(r"`([^`\s]+)`", entries)}
    folders = {tok for tok in re.findall(r"`([^`\s]+)/`", entries)}
    missing = []
    for path in sorted(results.rglob("*")):
        rel = path.relative_to(results).as_posix()
        if path.is_dir() or rel == "README.md" or rel.endswith(".stamp.json"):
            continue
        parts = rel.split("/")
        if any("/".join(parts[i:j]) in folders or parts[j - 1] in folders
               for i in range(len(parts)) for j in range(i + 1, len(parts))):
            continue  # inside a folder the README names as a whole
        names = {rel, parts[-1], "/".join(parts[1:])}
        if not any(fnmatch.fnmatch(n, tok) for n in names for tok in tokens):
            missing.append(rel)
    assert not missing, "entries under results/ that results/README.md does not name:\n" + "\n".join(missing)
