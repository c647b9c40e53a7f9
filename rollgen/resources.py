"""Where the shipped folders are: inside the installed package (rollgen/templates, ...) or, in a
source checkout, at the top level (templates/, examples/firmware/, specs/)."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent
_REPO = {"templates": "templates", "firmware": "examples/firmware", "specs": "specs"}


def resource_dir(name: str) -> Path:
    """The folder ``name`` (templates | firmware | specs)."""
    installed = _PKG / name
    if installed.is_dir() and any(installed.iterdir()):
        return installed
    return _PKG.parent / _REPO[name]
