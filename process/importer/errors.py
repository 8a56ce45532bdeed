"""Errors of the import: a photo it cannot read or place, an input it cannot use."""

from __future__ import annotations

from pathlib import Path

from capture.errors import WirescanError


class ImportInputError(WirescanError):
    """The input cannot be imported (one sentence says why)."""


class PhotoError(ImportInputError):
    """One photo cannot be read or placed; the import goes on without it."""

    def __init__(self, path: Path | str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = Path(path)
        self.detail = message
