"""Boxes of named variables: decision spaces X and parameter distributions p(theta).

A :class:`Space` is an ordered tuple of :class:`Variable`. Optimisers work on the plain box
``[lower, upper]``; the ``log`` and ``integer`` flags describe how a family interprets a
coordinate (reports draw log axes, families round integers) without changing the box itself.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from calib.errors import ConfigError


@dataclass(frozen=True)
class Variable:
    """One named coordinate of a box."""

    name: str
    """Identifier used in datasets, reports and config files."""
    lower: float
    """Lower bound, in the variable's own unit."""
    upper: float
    """Upper bound, in the variable's own unit."""
    log: bool = False
    """The range spans decades: reports draw it on a log axis."""
    integer: bool = False
    """The family rounds this coordinate to an integer when it evaluates x."""
    unit: str = ""
    """Physical unit, for display only."""
    description: str = ""
    """Plain-words meaning, for display only."""

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise ConfigError(f"variable name must be a non-empty string, got {self.name!r}")
        lo, hi = float(self.lower), float(self.upper)
        if not (np.isfinite(lo) and np.isfinite(hi)) or not lo < hi:
            raise ConfigError(
                f"variable {self.name!r} needs finite bounds with lower < upper, got [{lo}, {hi}]"
            )
        if self.log and lo <= 0:
            raise ConfigError(f"variable {self.name!r} is log-scaled but its lower bound {lo} <= 0")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "lower": self.lower,
            "upper": self.upper,
            "log": self.log,
            "integer": self.integer,
            "unit": self.unit,
            "description": self.description,
        }


@dataclass(frozen=True)
class Space:
    """An ordered box of named variables."""

    variables: tuple[Variable, ...]

    def __post_init__(self) -> None:
        variables = tuple(self.variables)
        if not variables:
            raise ConfigError("a space needs at least one variable")
        names = [v.name for v in variables]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ConfigError(f"duplicate variable names in space: {dupes}")
        object.__setattr__(self, "variables", variables)

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def box(cls, names: Sequence[str], lower: Iterable[float], upper: Iterable[float]) -> "Space":
        lower, upper = list(lower), list(upper)
        if not len(names) == len(lower) == len(upper):
            raise ConfigError(
                f"box needs as many bounds as names: {len(names)} names, "
                f"{len(lower)} lower, {len(upper)} upper"
            )
        return cls(tuple(Variable(n, lo, hi) for n, lo, hi in zip(names, lower, upper)))

    @classmethod
    def from_dicts(cls, items: Sequence[Mapping[str, Any]]) -> "Space":
        allowed = {"name", "lower", "upper", "log", "integer", "unit", "description"}
        out = []
        for item in items:
            unknown = set(item) - allowed
            if unknown:
                raise ConfigError(
                    f"unknown key(s) {sorted(unknown)} in variable {item.get('name', '?')!r}; "
                    f"allowed: {sorted(allowed)}"
                )
            out.append(Variable(**item))
        return cls(tuple(out))

    def to_dicts(self) -> list[dict[str, Any]]:
        return [v.to_dict() for v in self.variables]

    # --- views --------------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return len(self.variables)

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.variables]

    @property
    def lower(self) -> np.ndarray:
        return np.array([v.lower for v in self.variables], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        return np.array([v.upper for v in self.variables], dtype=float)

    @property
    def log(self) -> np.ndarray:
        return np.array([v.log for v in self.variables], dtype=bool)

    @property
    def integer(self) -> np.ndarray:
        return np.array([v.integer for v in self.variables], dtype=bool)

    def index(self, name: str) -> int:
        names = self.names
        if name not in names:
            close = difflib.get_close_matches(name, names, n=3)
            shown = ", ".join(names[:8]) + (f" and {len(names) - 8} more" if len(names) > 8 else "")
            hint = f"; did you mean {', '.join(close)}?" if close else f"; the variables are {shown}"
            raise ConfigError(f"unknown variable {name!r}{hint}")
        return names.index(name)

    # --- maps ---------------------------------------------------------------------------------
    def to_unit(self, x: np.ndarray) -> np.ndarray:
        """Map points of the box to [0, 1]^dim (linear in each coordinate)."""
        return (np.asarray(x, dtype=float) - self.lower) / (self.upper - self.lower)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map points of [0, 1]^dim back to the box."""
        return self.lower + np.asarray(u, dtype=float) * (self.upper - self.lower)

    def clip(self, x: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(x, dtype=float), self.lower, self.upper)

    def check(self, x: np.ndarray, what: str = "x", outside: str = "error") -> np.ndarray:
        """Validate a point (or a batch of points) and return it as floats: its shape, finite
        values, and that it lies in the box (up to rounding). ``outside`` says what a point
        beyond the box is: ``"error"``; ``"warn"`` (a plant outside the training distribution);
        ``"allow"`` (a generalisation check draws such plants on purpose)."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.dim,):
            raise ConfigError(f"{what} has shape {x.shape}, expected (..., {self.dim})")
        if not np.all(np.isfinite(x)):
            raise ConfigError(f"{what} contains NaN or infinite values")
        if outside not in ("error", "warn", "allow"):
            raise ConfigError(f"outside must be 'error', 'warn' or 'allow', got {outside!r}")
        if outside != "allow" and not np.all(self.contains(x, tol=1e-9)):
            bad = np.atleast_2d(x)[~np.atleast_1d(self.contains(x, tol=1e-9))][0]
            where = "; ".join(f"{v.name}={t:g} not in [{v.lower:g}, {v.upper:g}]"
                              for v, t in zip(self.variables, bad) if not v.lower <= t <= v.upper)
            message = f"{what} lies outside the box: {where}"
            if outside == "error":
                raise ConfigError(message)
            import warnings

            warnings.warn(message, stacklevel=2)
        return x

    def contains(self, x: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Which points lie in the box, widened by ``tol`` times each range."""
        x = np.asarray(x, dtype=float)
        width = self.upper - self.lower
        return np.all((x >= self.lower - tol * width) & (x <= self.upper + tol * width), axis=-1)

    def widened(self, fraction: float) -> "Space":
        """The same box with each range extended by ``fraction`` of its width on both sides."""
        out = []
        for v in self.variables:
            w = (v.upper - v.lower) * fraction
            lo = v.lower - w
            if v.log and lo <= 0:
                lo = v.lower / (1 + fraction)
            out.append(Variable(v.name, lo, v.upper + w, v.log, v.integer, v.unit, v.description))
        return Space(tuple(out))

    # --- sampling -----------------------------------------------------------------------------
    def sample(self, n: int, seed: int | np.random.Generator, method: str = "random") -> np.ndarray:
        """Draw ``n`` points uniformly from the box.

        ``method`` is ``"random"`` (i.i.d. uniform) or ``"lhs"`` (Latin hypercube, scipy.qmc).
        """
        if n < 0:
            raise ConfigError(f"number of samples must be >= 0, got {n}")
        rng = np.random.default_rng(seed)
        if method == "random":
            u = rng.random((n, self.dim))
        elif method == "lhs":
            from scipy.stats import qmc

            u = qmc.LatinHypercube(d=self.dim, seed=rng).random(n) if n else np.empty((0, self.dim))
        else:
            raise ConfigError(f"unknown sampling method {method!r}; use 'random' or 'lhs'")
        return self.from_unit(u)


def fingerprint(obj: Any) -> str:
    """A short stable hash of a JSON-able description (for manifests and resume checks)."""
    import hashlib
    import json

    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


__all__ = ["Space", "Variable", "fingerprint"]
