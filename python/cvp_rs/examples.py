"""Paths of the bundled example (see examples/ATTRIBUTION.md for licences)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

#: The bundled example's files.
ExampleFile = Literal["source", "target", "features", "attribution"]

_DIR = Path(__file__).resolve().parent / "examples"
_FILES = {
    "source": "Quaternius_KnightCharacter.glb",
    "target": "SMPL_human_man.obj",
    "features": "Quaternius_KnightCharacter__SMPL_human_man.json",
    "attribution": "ATTRIBUTION.md",
}


def example_path(kind: ExampleFile) -> Path:
    """Path of the bundled ``source``, ``target``, ``features`` or ``attribution`` file."""
    try:
        return _DIR / _FILES[kind]
    except KeyError:
        raise KeyError(f"unknown example file {kind!r}; one of {sorted(_FILES)}") from None
