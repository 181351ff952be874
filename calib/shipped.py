"""The files calib ships as package data: the built FMUs and the report templates.

In a checkout they are the top-level ``fmus/`` and ``reports/`` folders; an installed wheel
carries them as the packages ``calib.fmus`` and ``calib.report_templates`` (pyproject's
``package-dir``), so both are found through the import system, never by a path relative to
this file.
"""

from __future__ import annotations

import difflib
from importlib import resources
from pathlib import Path

from calib.errors import FMUError


def fmus_dir() -> Path:
    """The folder of the shipped FMUs (each with its CasADi model beside it)."""
    return Path(str(resources.files("calib.fmus")))


def templates_dir() -> Path:
    """The folder of the report templates."""
    return Path(str(resources.files("calib.report_templates")))


def shipped_fmus() -> list[str]:
    """Names of the shipped FMUs, without the ``.fmu`` suffix."""
    return sorted(p.stem for p in fmus_dir().glob("*.fmu"))


def shipped_fmu(name: str) -> Path:
    """The shipped FMU called ``name`` (``CartPole`` or ``CartPole.fmu``)."""
    stem = name[:-4] if name.endswith(".fmu") else name
    path = fmus_dir() / f"{stem}.fmu"
    if not path.is_file():
        names = shipped_fmus()
        close = difflib.get_close_matches(stem, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise FMUError(f"no shipped FMU called {name!r}{hint}; calib ships {', '.join(names) or 'none'}")
    return path
