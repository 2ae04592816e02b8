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
