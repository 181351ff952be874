"""A user's FMU plant, described by a small TOML section and checked against the FMU.

Example (``[plant]`` of a problem file)::

    [plant]
    fmu = "fmus/CartPole.fmu"          # relative to the TOML file
    inputs = ["F"]
    outputs = ["p", "psi"]
    initial_state = { p0 = 0.0, v0 = 0.0, psi0 = 0.1745, w0 = 0.0 }   # or a list of names
    parameters = { g = 9.81 }           # fixed values applied every run (optional)

    [plant.theta]                       # the plant family: uniform box per parameter
    M = { lower = 0.5, upper = 2.5 }
    L = { lower = 0.3, upper = 1.5, distribution = "uniform" }

Every name is checked against the model description with its causality and variability: inputs
must be inputs, outputs readable variables that the FMU calculates, theta and fixed parameters
parameters, initial-state names variables whose start value may be set.
"""

from __future__ import annotations

import math
import os

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from calib.errors import ConfigError, FMUError

_PLANT_KEYS = {"fmu", "inputs", "outputs", "theta", "initial_state", "parameters"}
_THETA_KEYS = {"lower", "upper", "distribution", "description"}
DISTRIBUTIONS = ("uniform",)


@dataclass(frozen=True)
class ThetaParameter:
    """One plant parameter of the family and its distribution."""

    name: str
    """FMU variable name (a parameter)."""
    lower: float
    """Lower end of the uniform box, in the variable's unit."""
    upper: float
    """Upper end of the uniform box, in the variable's unit."""
    distribution: str = "uniform"
    """Only 'uniform' (a box) for now."""
    unit: str = ""
    """Unit from the model description (filled in by the check)."""
    description: str = ""


@dataclass(frozen=True)
class PlantConfig:
    """Which FMU, which variables are inputs/outputs/theta/initial state. Build with :meth:`from_dict`."""

    fmu: Path
    """The .fmu file (absolute, or relative to the working directory)."""
    inputs: tuple[str, ...]
    """Input variables the controller drives, in the controller's order (may be empty)."""
    outputs: tuple[str, ...]
    """Measured variables, in the controller's order."""
    theta: tuple[ThetaParameter, ...] = ()
    """Parameters that vary across the plant family, with their boxes."""
    initial_state: tuple[str, ...] = ()
    """Variables (parameters or start values) that set the initial state."""
    initial_values: tuple[tuple[str, float], ...] = ()
    """Values for (some of) initial_state; names without one keep the FMU's start value."""
    parameters: tuple[tuple[str, float], ...] = field(default=())
    """Fixed parameter values applied at every setup."""

    @property
    def theta_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.theta)

    def theta_space(self):
        """The family's parameter box as a :class:`calib.space.Space`."""
        from calib.space import Space, Variable

        return Space([Variable(t.name, t.lower, t.upper, unit=t.unit, description=t.description) for t in self.theta])

    def start_values(self, theta=None) -> dict[str, float]:
        """Fixed parameters, initial values and theta (a vector in theta order) for one run."""
        values = dict(self.parameters)
        values.update(self.initial_values)
        if theta is not None:
            theta = list(theta)
            if len(theta) != len(self.theta):
                raise ConfigError(f"theta has {len(theta)} values, expected {len(self.theta)} ({', '.join(self.theta_names)})")
            values.update({t.name: float(v) for t, v in zip(self.theta, theta)})
        return values

    @classmethod
    def from_toml(cls, path: str | os.PathLike, section: str = "plant", *, check: bool = True) -> "PlantConfig":
        """Read ``[section]`` of a TOML file; relative FMU paths are relative to that file."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: invalid TOML: {exc}") from exc
        if section not in data:
            raise ConfigError(f"{path}: no [{section}] section")
        return cls.from_dict(data[section], base_dir=path.parent, check=check, where=f"{path} [{section}]")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, base_dir: str | os.PathLike | None = None, check: bool = True,
                  where: str = "[plant]") -> "PlantConfig":
        """Parse and (with ``check``) verify every name against the FMU's model description."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"{where} must be a table, got {type(data).__name__}")
        unknown = set(data) - _PLANT_KEYS
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_PLANT_KEYS)}")
        if "fmu" not in data or not isinstance(data["fmu"], str) or not data["fmu"]:
            raise ConfigError(f"{where}: 'fmu' must be the path of an .fmu file")
        fmu = Path(data["fmu"])
        if not fmu.is_absolute() and base_dir is not None:
            fmu = Path(base_dir) / fmu
        # A plant without inputs is valid (objectives that tune parameters need none); the MPC says
        # so itself when it has nothing to drive.
        inputs = _names(data, "inputs", where)
        outputs = _names(data, "outputs", where, required=True)
        theta = _theta(data.get("theta", {}), where)
        initial_state, initial_values = _initial(data.get("initial_state", ()), where)
        parameters = _values(data.get("parameters", {}), f"{where} parameters")
        config = cls(fmu, inputs, outputs, theta, initial_state, initial_values, parameters)
        return config.checked() if check else config

    def checked(self) -> "PlantConfig":
        """Check every name against the FMU; returns a copy with units and descriptions filled in."""
        from calib.plant.session import _variables, check_exchangeable, close_matches, open_model_description

        md = open_model_description(self.fmu)
        variables = _variables(md)
        label = self.fmu.name

        def get(name: str, role: str):
            if name not in variables:
                raise FMUError(f"{label}: {role} {name!r} is not a variable of the FMU{close_matches(name, variables)}")
            return check_exchangeable(label, name, variables[name], role)

        for n in self.inputs:
            v = get(n, "input")
            if v.causality != "input":
                raise FMUError(f"{label}: input {n!r} has causality {v.causality!r}, expected 'input'")
        for n in self.outputs:
            v = get(n, "output")
            if v.derivative_of:
                raise FMUError(
                    f"{label}: output {n!r} is the time derivative of the state {v.derivative_of!r}; a measured output "
                    "must be a variable the FMU calculates from its state (an output or a local), such as "
                    f"{v.derivative_of!r} itself"
                )
            if v.causality not in ("output", "local"):
                raise FMUError(
                    f"{label}: output {n!r} has causality {v.causality!r}; outputs must be calculated by the FMU "
                    "(causality 'output' or 'local')"
                )
        theta = []
        for t in self.theta:
            v = get(t.name, "theta parameter")
            _check_parameter(label, "theta parameter", v)
            for bound in (t.lower, t.upper):
                if (v.min is not None and bound < v.min) or (v.max is not None and bound > v.max):
                    raise ConfigError(
                        f"{label}: theta box of {t.name!r} [{t.lower:g}, {t.upper:g}] leaves the variable's range "
                        f"[{v.min if v.min is not None else '-inf'}, {v.max if v.max is not None else 'inf'}]"
                    )
            theta.append(ThetaParameter(t.name, t.lower, t.upper, t.distribution, t.unit or v.unit,
                                        t.description or v.description))
        for n, _ in self.parameters:
            _check_parameter(label, "parameter", get(n, "parameter"))
        for n in self.initial_state:
            v = get(n, "initial-state variable")
            if not v.start_settable or v.causality == "input":
                raise FMUError(
                    f"{label}: initial-state variable {n!r} (causality {v.causality!r}, initial {v.initial or 'unset'!r}) "
                    "cannot be set before initialisation; use a parameter or a variable with initial='exact'"
                )
        clash = set(self.theta_names) & {n for n, _ in self.parameters}
        if clash:
            raise ConfigError(f"{label}: {sorted(clash)} are both theta and fixed parameters")
        return PlantConfig(self.fmu, self.inputs, self.outputs, tuple(theta), self.initial_state,
                           self.initial_values, self.parameters)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for manifests."""
        return {
            "fmu": str(self.fmu),
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "theta": {t.name: {"lower": t.lower, "upper": t.upper, "distribution": t.distribution} for t in self.theta},
            "initial_state": list(self.initial_state),
            "initial_values": dict(self.initial_values),
            "parameters": dict(self.parameters),
        }


def _check_parameter(label: str, role: str, v) -> None:
    if v.causality != "parameter":
        raise FMUError(f"{label}: {role} {v.name!r} has causality {v.causality!r}, expected 'parameter'")
    if v.variability not in ("fixed", "tunable"):
        raise FMUError(f"{label}: {role} {v.name!r} has variability {v.variability!r}; it cannot be set")


def _names(data: Mapping, key: str, where: str, required: bool = False) -> tuple[str, ...]:
    if key not in data:
        if required:
            raise ConfigError(f"{where}: missing {key!r} (a list of variable names)")
        return ()
    value = data[key]
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(isinstance(n, str) and n for n in value):
        raise ConfigError(f"{where}: {key!r} must be a list of variable names, got {value!r}")
    if required and not value:
        raise ConfigError(f"{where}: {key!r} must name at least one variable")
    if len(set(value)) != len(value):
        raise ConfigError(f"{where}: {key!r} lists a name twice: {value!r}")
    return tuple(value)


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _values(table, where: str) -> tuple[tuple[str, float], ...]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table of name = value, got {table!r}")
    return tuple((str(k), _number(v, f"{where}: {k}")) for k, v in table.items())


def _theta(table, where: str) -> tuple[ThetaParameter, ...]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: 'theta' must be a table of name = {{ lower = ..., upper = ... }}")
    out = []
    for name, spec in table.items():
        w = f"{where} theta.{name}"
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{w} must be a table with lower and upper, got {spec!r}")
        unknown = set(spec) - _THETA_KEYS
        if unknown:
            raise ConfigError(f"{w}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_THETA_KEYS)}")
        dist = spec.get("distribution", "uniform")
        if dist not in DISTRIBUTIONS:
            raise ConfigError(f"{w}: distribution {dist!r} is not supported; use one of {list(DISTRIBUTIONS)}")
        if "lower" not in spec or "upper" not in spec:
            raise ConfigError(f"{w} needs both lower and upper")
        lo, hi = _number(spec["lower"], f"{w}.lower"), _number(spec["upper"], f"{w}.upper")
        if not lo < hi:
            raise ConfigError(f"{w}: lower must be below upper, got [{lo:g}, {hi:g}]")
        desc = spec.get("description", "")
        if not isinstance(desc, str):
            raise ConfigError(f"{w}.description must be a string")
        out.append(ThetaParameter(str(name), lo, hi, dist, "", desc))
    return tuple(out)


def _initial(value, where: str) -> tuple[tuple[str, ...], tuple[tuple[str, float], ...]]:
    if isinstance(value, Mapping):
        values = _values(value, f"{where} initial_state")
        return tuple(n for n, _ in values), values
    names = _names({"initial_state": value}, "initial_state", where)
    return names, ()
