"""A TOML settings file read the one way every command reads it: each top-level
entry a known ``[section]`` table, each key a known one (an unknown key is an
error, not a silent no-op), the problem said in one line as ``error``."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from .errors import WirescanError


def read_toml_sections(path: str | Path, known: dict[str, set[str] | None],
                       error: type[WirescanError], what: str = "config") -> dict[str, Any]:
    """``known`` maps each section to its keys (``None``: checked by whoever uses it)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except (OSError, ValueError) as exc:
        raise error(f"{path}: cannot read {what}: {exc}") from None
    for section, value in data.items():
        if section not in known:
            raise error(f"{path}: unknown section [{section}]; known: "
                        f"{', '.join(sorted(known))}")
        if not isinstance(value, dict):
            raise error(f"{path}: {section} must be a table ([{section}]), not a value")
        allowed = known[section]
        unknown = sorted(set(value) - allowed) if allowed is not None else []
        if unknown:
            raise error(f"{path}: unknown key(s) in [{section}]: {', '.join(unknown)}")
    return data
