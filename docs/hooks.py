"""MkDocs hooks: the README as the site's front page, the committed figures, Sphinx roles as links.

- The README (the project's front page) becomes the page ``readme.md``, so the site's pages link
  to its sections and the build checks those anchors. On GitHub the README links the pages as
  ``docs/<page>.md``; in the site it sits beside them, so those links lose their ``docs/`` there.
- The pages link to ``results/<folder>/<name>.png`` as if ``results/`` were inside ``docs/``; this
  hook adds every PNG and GIF under ``results/`` to the build under the same path, so
  ``mkdocs build --strict`` checks those links like any other and the images always are the ones
  the experiments wrote.
- CLI commands' signatures show a ``typer.Option(default, "--flag", help=...)`` default as the
  default itself, and placeholders such as ``<world>`` in a docstring's prose stay visible.
- Docstrings are written with Sphinx roles (``:mod:`mtrlx.env```, ``:func:`evaluate```); the
  Google-style docstrings mkdocstrings renders know no roles, so they would show raw. Before a page
  is rendered each role becomes an autorefs cross-reference (``[`mtrlx.env`][mtrlx.env]``), which
  mkdocstrings resolves against the documented objects: a full dotted name links to its
  object, and a short name (``:func:`evaluate```) is resolved inside the module the docstring
  belongs to. A name that no page documents stays code (no link, no raw role), because autorefs
  would warn on it and the strict build would fail for a docstring's prose.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent
FIGURE_ROOT = "results"

#: ``:role:`target``` and ``:py:role:`~target```, the roles the docstrings use.
ROLE = re.compile(r":(?:py:)?(?:mod|func|class|meth|attr|data|obj|exc|const|term|ref):`~?([^`]+?)`")
README_LINK = re.compile(r"\]\(docs/")


def on_files(files: Files, config) -> Files:
    if files.get_file_from_path("readme.md") is None:
        files.append(File.generated(config, "readme.md", abs_src_path=str(ROOT / "README.md")))
    for path in sorted((ROOT / FIGURE_ROOT).rglob("*")):
        if path.suffix.lower() not in (".png", ".gif") or not path.is_file():
            continue
        uri = path.relative_to(ROOT).as_posix()
        if files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files


def on_page_markdown(markdown: str, page, config, files: Files) -> str:
    if page.file.src_uri == "readme.md":
        markdown = README_LINK.sub("](", markdown)
    return markdown


def role_to_ref(text: str, known: set[str], context: str | None) -> str:
    """``:func:`x``` -> ``[`x`][full.x]`` where ``full.x`` is a documented object, else `` `x` ``.

    ``x`` is looked up as written, then inside each scope around the docstring (``context``, the
    dotted path of the object it belongs to: its class, then its module, then the packages above),
    then as the one documented object whose name ends in ``.x``. The text shown is the name as
    written (a leading ``~`` shows only the last part)."""

    def sub(m: re.Match[str]) -> str:
        written = m.group(0).split("`")[1]
        target = m.group(1).strip().removesuffix("()")
        shown = target.rsplit(".", 1)[-1] if written.startswith("~") else written
        candidates = [target]
        if context:
            parts = context.split(".")
            candidates += [".".join(parts[:i] + [target]) for i in range(len(parts), 0, -1)]
        for c in candidates:
            if c in known:
                return f"[`{shown}`][{c}]"
        ends = [k for k in known if k.endswith("." + target)]
        if len(ends) == 1:
            return f"[`{shown}`][{ends[0]}]"
        return f"`{shown}`"

    return ROLE.sub(sub, text)


PLACEHOLDER = re.compile(r"<([A-Za-z][\w-]*)>")


def keep_placeholders(text: str) -> str:
    """``RUNS/<world>/dataset_seed<k>.npz`` outside code would be read as HTML tags and vanish from
    the page; such placeholders are escaped (code spans and fenced blocks are left alone)."""
    parts = re.split(r"(```.*?```|`[^`]*`)", text, flags=re.S)
    return "".join(p if i % 2 else PLACEHOLDER.sub(r"&lt;\1&gt;", p) for i, p in enumerate(parts))


def cli_default(default):
    """A command's parameter default as a reader of its signature wants it: ``typer.Option(28,
    "--size", help=...)`` is shown as ``28`` (and ``typer.Option(...)``, a required option, as
    no default); anything else is left as it is."""
    import ast

    text = str(default) if default is not None else ""
    if not re.match(r"(typer\.)?(Option|Argument)\(", text):
        return default
    try:
        call = ast.parse(text, mode="eval").body
    except SyntaxError:
        return default
    if not isinstance(call, ast.Call) or not call.args:
        return default
    first = call.args[0]
    if isinstance(first, ast.Constant) and first.value is Ellipsis:
        return None
    return ast.unparse(first)


def _documented(pkg) -> set[str]:
    """The full dotted names of the objects the API pages render: public (no ``_`` in the path),
    defined here (not an imported alias) and, below module level, with a docstring of their own
    (mkdocstrings shows no member without one, and autorefs warns on a link to what it did not show)."""
    out: set[str] = set()

    def walk(obj) -> None:
        out.add(obj.path)
        for member in obj.members.values():
            if member.is_alias or member.name.startswith("_"):
                continue
            if member.is_module or member.docstring is not None:
                walk(member)

    walk(pkg)
    return out


def _objects(obj):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)


try:
    import griffe
except ImportError:  # the docs extra is missing: there is no site to build
    griffe = None
else:

    class RolesToRefs(griffe.Extension):
        """A griffe extension (mkdocs.yml, ``extensions``): turns the Sphinx roles of every docstring
        of a loaded package into cross-references, once the whole package is known."""

        def on_package(self, *, pkg, **kwargs) -> None:
            known = _documented(pkg)
            for obj in _objects(pkg):
                if obj.is_function:
                    for param in obj.parameters:
                        param.default = cli_default(param.default)
                doc = obj.docstring
                if doc is None:
                    continue
                doc.value = keep_placeholders(role_to_ref(doc.value, known, obj.path))
