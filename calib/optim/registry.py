"""Optimisers by name: ``make_optimizer("glis", lower, upper, seed, **settings)``.

Settings are the fields of each optimiser's frozen settings dataclass; an unknown name or
setting raises :class:`calib.errors.ConfigError` listing the valid ones. ``x0`` is the same
for all: points to start from or evaluate first (for 'stored', the candidate list itself,
also accepted as ``points``).
"""

from __future__ import annotations

import difflib
from typing import Any

import numpy as np

from calib.errors import ConfigError
from calib.optim.base import Optimizer
from calib.settings import settings_from_mapping
from calib.optim.baselines import (
    CMAES,
    CMAESSettings,
    DESettings,
    DifferentialEvolution,
    NelderMead,
    NelderMeadSettings,
    RandomSearch,
    RandomSettings,
    StoredPortfolio,
    StoredSettings,
)
from calib.optim.glis import GLIS, GLISSettings

OPTIMIZERS: dict[str, tuple[type, type]] = {
    "glis": (GLIS, GLISSettings),
    "de": (DifferentialEvolution, DESettings),
    "cmaes": (CMAES, CMAESSettings),
    "random": (RandomSearch, RandomSettings),
    "nelder-mead": (NelderMead, NelderMeadSettings),
    "stored": (StoredPortfolio, StoredSettings),
}
"""Registry name -> (optimiser class, settings class)."""


def optimizer_names() -> list[str]:
    return list(OPTIMIZERS)


def settings_class(name: str) -> type:
    """The settings dataclass of optimiser ``name``."""
    return _lookup(name)[1]


def _lookup(name: str) -> tuple[type, type]:
    if name not in OPTIMIZERS:
        close = difflib.get_close_matches(str(name), OPTIMIZERS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"unknown optimiser {name!r}{hint}; valid: {', '.join(OPTIMIZERS)}")
    return OPTIMIZERS[name]


def make_optimizer(
    name: str,
    lower: Any,
    upper: Any,
    seed: int | np.random.Generator = 0,
    x0: Any = None,
    **settings: Any,
) -> Optimizer:
    """Build optimiser ``name`` on the box [lower, upper] with the given settings."""
    cls, settings_cls = _lookup(name)
    if name == "stored" and "points" in settings:
        if x0 is not None:
            raise ConfigError("optimiser 'stored': give the candidates as points or x0, not both")
        x0 = settings.pop("points")
    return cls(lower, upper, seed=seed, x0=x0, settings=settings_from_mapping(settings_cls, settings, owner=name))
