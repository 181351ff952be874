"""What the TOML families share: key checks, numbers and name lists with one-line errors, the
reference format, and the default experiment timeout."""

from __future__ import annotations

import math
from typing import Any

from calib.errors import ConfigError
from calib.problems.base import BaseFamily

PROBE_TIMEOUT = 30.0
"""Seconds the speed probe of an FMU (the first call of a family without a set timeout) may take."""


def default_timeout(T_exp: float, seconds_per_second: float) -> float:
    """Timeout of one experiment: 30 s plus 20 times what T_exp seconds take, the FMU alone taking
    ``seconds_per_second`` (measured) and the controller at most one more second per second
    (a slower step stops the experiment as too slow to compute)."""
    return 30.0 + 20.0 * T_exp * (1.0 + max(0.0, seconds_per_second))


class TomlFileFamily(BaseFamily):
    """What a family read from a TOML file is to the rest of calib: its spec is the file and the
    options, and a copy sent elsewhere drops its live FMU, child process and compiled model."""

    path: Any
    options: dict[str, Any]

    @property
    def spec(self) -> dict[str, Any]:
        # isolate=false travels with the spec, so that workers rebuild the family the same way.
        extra = {} if getattr(self, "isolated", True) else {"isolate": False}
        return {"name": str(self.path), "options": {**dict(self.options), **extra}}

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_plant"] = None
        state["_worker"] = None
        state.pop("_model", None)
        return state


def read_toml(path: Any) -> dict:
    """The tables of a family's TOML file (invalid TOML is one line naming the file)."""
    import tomllib
    from pathlib import Path

    try:
        return tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from exc


def check_options(options: dict, allowed: set[str], numbers: Any, where: str) -> None:
    """Problem options of a TOML family: known names, and the numeric ones numbers."""
    unknown = set(options) - allowed
    if unknown:
        raise ConfigError(f"unknown option(s) {sorted(unknown)} for problem {where!r}; it accepts {sorted(allowed)}")
    for key in numbers:
        if key in options:
            _number(options[key], f"problem option {key}")


def timeout_setting(options: dict, exp: dict, where: str) -> float | None:
    """Seconds one experiment may take: the ``timeout`` option, else ``[experiment] timeout``
    (None: the default, derived from T_exp and the FMU's measured speed)."""
    if "timeout" in options:
        value, what = options["timeout"], "problem option timeout"
    else:
        value, what = exp.get("timeout"), f"{where} [experiment] timeout"
    if value is None:
        return None
    timeout = _number(value, what)
    if not timeout > 0:
        raise ConfigError(f"{what} must be positive seconds, got {timeout!r}")
    return timeout


def _check_keys(table: Any, allowed: set[str], where: str) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    unknown = set(table) - allowed
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    return table


def _number(value, what: str) -> float:
    """A finite number from a TOML value or an option string ("abc" is a one-line error)."""
    if isinstance(value, bool):
        raise ConfigError(f"{what} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ConfigError(f"{what} must be a finite number, got {value!r}")
    return number


def _name_list(value, where: str) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(isinstance(n, str) and n for n in value):
        raise ConfigError(f"{where} must be a list of FMU variable names, got {value!r}")
    return list(value)


def _profile(value, where: str) -> list[tuple[float, float]]:
    """A reference as (time, value) breakpoints with non-decreasing times."""
    example = "e.g. [[0, 0], [1, 50]]"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [(0.0, float(value))]  # a constant set-point
    if not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{where} must be a list of [time, value] pairs ({example}) or one number, got {value!r}")
    points = []
    for item in value:
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise ConfigError(f"{where} must be a list of [time, value] pairs ({example}); {item!r} is not a pair")
        t, v = (_number(item[0], f"{where}: a time"), _number(item[1], f"{where}: a value"))
        if points and t < points[-1][0]:
            raise ConfigError(f"{where}: times must not decrease, got {points[-1][0]:g} then {t:g}")
        points.append((t, v))
    return points
