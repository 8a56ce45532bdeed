"""The output folder a command writes into: one check for every command that takes one.

Made if missing; refused in one line (a ``WirescanError``, or the caller's subclass) when
the path is empty, is a file, cannot be created, or cannot be written in. Capture, the
simulator, ``segment`` and ``process`` all call this, so a user's mistake reads the same
whichever command they typed.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from .errors import WirescanError


def output_folder(text: str | Path, option: str = "--out",
                  error: type[WirescanError] = WirescanError) -> Path:
    """``text`` as a writable folder (created with its parents), or ``error`` in one line."""
    label = f"{option} {text}" if option else str(text)
    if not str(text).strip():
        raise error(f"{option}: empty path")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise error(f"{label}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise error(f"{label}: cannot create the folder: {exc.strerror}") from None
    try:
        # A real file, not os.access: access() says yes to root on a read-only mount.
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise error(f"{label}: cannot write there: {exc.strerror}") from None
    return path
