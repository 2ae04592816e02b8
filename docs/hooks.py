"""MkDocs hook: put the README and the committed figures into the site without copying them into ``docs/``.

The README (the project's front page) becomes the page ``readme.md``, so the site's pages link to
its sections and the build checks those anchors. The pages link to ``results/figures/<name>.png`` (and ``results/scaling/``, ``results/generalisation/``, ``results/ablations/
figures/``) as if those folders were inside ``docs/``; this hook adds every PNG and GIF of them to
the build under the same path, so ``mkdocs build --strict`` checks those links like any other and
the images always are the ones the experiments wrote.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ("results/figures", "results/scaling", "results/ablations/figures", "results/generalisation")


def on_files(files: Files, config) -> Files:
    if files.get_file_from_path("readme.md") is None:
        files.append(File.generated(config, "readme.md", abs_src_path=str(ROOT / "README.md")))
    for folder in FIGURES:
        for path in sorted((ROOT / folder).glob("*")):
            if path.suffix.lower() not in (".png", ".gif"):
                continue
            uri = path.relative_to(ROOT).as_posix()
            if files.get_file_from_path(uri) is None:
                files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files
