"""Build hook: the wheel carries the committed worlds and experiment files as package data.

They stay at the repository's top level (``worlds/``, ``experiments/``), where a user of a checkout
edits them; the build copies them into ``mtrlx/_data/`` of the wheel, where
``mtrlx.io_utils.builtin_dir`` finds them through ``importlib.resources`` in a non-editable install.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA = ("worlds", "experiments")


class BuildWithData(build_py):
    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads the checkout's folders directly
            return
        for name in DATA:
            src = ROOT / name
            dst = Path(self.build_lib) / "mtrlx" / "_data" / name
            if dst.exists():
                shutil.rmtree(dst)
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildWithData})
