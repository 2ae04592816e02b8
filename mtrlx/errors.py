"""The project's own error type: everything a user can get wrong is raised as MtrlxError."""

from __future__ import annotations


class MtrlxError(Exception):
    """A user-facing error. The CLI prints ``str(err)`` on one line and exits with code 2."""


class WorldError(MtrlxError):
    """A world folder or variant file is malformed."""


class DataError(MtrlxError):
    """A dataset, checkpoint or CSV is missing, truncated or does not match."""


class RegistryError(MtrlxError):
    """An unknown world, agent or model name."""


class MissingExtra(MtrlxError):
    """An optional dependency is not installed: the message names the pip extra that brings it."""


def require_extra(extra: str, what: str, modules: tuple[str, ...]) -> None:
    """Raise :class:`MissingExtra` (one line: ``what`` needs the extra, how to install it) unless
    every module of ``modules`` imports. Called before any work, where the need is first known."""
    import importlib

    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise MissingExtra(f"{what} needs the {extra} extra: pip install 'mtrlx[{extra}]' "
                               f"(in a checkout: pip install -e '.[{extra}]'); {e}") from None


def check_requires(cls: object, what: str) -> None:
    """:func:`require_extra` for each ``extra: modules`` of ``cls.requires`` (an agent's optional
    dependencies; absent: none)."""
    for extra, modules in (getattr(cls, "requires", None) or {}).items():
        require_extra(extra, what, tuple(modules))
