"""User-facing errors: each names the file (or input) and the problem.

The CLI prints them as one ``error: ...`` line and exits with status 2; the service maps
them to 4xx answers. Anything else escaping is a bug.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["BinposeError", "CheckpointError", "DataRootError", "ScanFormatError"]


class BinposeError(Exception):
    """Base class of every error binpose reports to a user rather than crashing on."""


class ScanFormatError(BinposeError, ValueError):
    """A scan or annotation file that cannot be used; ``path`` names it."""

    def __init__(self, path: str | Path | None, message: str) -> None:
        self.path = None if path is None else Path(path)
        self.message = message
        super().__init__(f"{path}: {message}" if path is not None else message)


class DataRootError(BinposeError):
    """A dataset root that is missing, empty or holds no usable scans."""


class CheckpointError(BinposeError):
    """A checkpoint that is missing, truncated, corrupt or of an unknown version."""
