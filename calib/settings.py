"""Frozen settings dataclasses: built from mappings with unknown keys rejected, saved as dicts.

Every settings class of calib (optimisers, sweeps, embeddings, Meta-GLIS, validation) is built
from user input through :func:`settings_from_mapping`, so a misspelled key is one clear error
naming the closest valid key, never silently ignored.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Mapping, TypeVar

from calib.errors import ConfigError

S = TypeVar("S")


def settings_from_mapping(cls: type[S], mapping: Mapping[str, Any] | None, *, owner: str | None = None) -> S:
    """Build the frozen settings dataclass ``cls`` from keyword values, rejecting unknown keys."""
    mapping = dict(mapping or {})
    valid = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(mapping) - set(valid))
    if unknown:
        hints = []
        for key in unknown:
            close = difflib.get_close_matches(key, valid, n=1)
            hints.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        what = f"optimiser {owner!r}" if owner else cls.__name__
        raise ConfigError(f"unknown setting {', '.join(hints)} for {what}; valid settings: {', '.join(valid) or '(none)'}")
    return cls(**mapping)


def settings_dict(settings: Any) -> dict[str, Any]:
    """JSON-able dict of a settings dataclass (tuples as lists), for manifests."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(settings).items()}


def check_int(name: str, value: Any, low: int, high: float = float("inf")) -> int:
    if isinstance(value, bool) or not float(value).is_integer() or not low <= value <= high:
        raise ConfigError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def check_float(name: str, value: Any, low: float, high: float, *, open_low: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not (low < v if open_low else low <= v) or not v <= high:
        bracket = "(" if open_low else "["
        raise ConfigError(f"{name} must lie in {bracket}{low}, {high}], got {value!r}")
    return v
