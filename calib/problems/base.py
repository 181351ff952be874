"""What a problem family is: p(theta), a decision space X and an objective f(x; theta).

A family is the seam between the method and the plant. Analytic families (Rosenbrock) and FMU
closed-loop families (cart-pole) implement the same :class:`Family` protocol, so the dataset
sweep, the optimisers, Meta-GLIS and the validation never know which one they drive.

Families must be cheap to pickle: executors send the family *spec* (``Family.spec``) to worker
processes, which rebuild the family with :func:`calib.problems.resolve_family` and keep it
(and any FMU it loads) for the life of the process.
"""

from __future__ import annotations

import math
from pathlib import Path
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from calib.errors import ConfigError
from calib.manifest import sha256_file
from calib.space import Space

CRASH_VALUE = math.log(1e3) + 2 * math.log(1001.0)
"""Cost of a crashed experiment in the MPC case study, ln(1e3) + 2 ln(1001) = 20.73."""


@dataclass(frozen=True)
class Evaluation:
    """The result of one evaluation of f(x; theta).

    A failed evaluation is data: ``ok`` is False, ``reason`` says why and ``value`` holds the
    penalised value that optimisers are told, so the failure is stored, not dropped.
    """

    value: float
    """Objective value (penalised value if the evaluation failed). Lower is better."""
    ok: bool = True
    """False when the evaluation failed (a crash, a NaN). An early stop that still has a value
    (a penalised cost) is a success with a ``reason``."""
    reason: str = ""
    """Why the evaluation failed, or why a success stopped early (a lost pole, an output limit: the
    record keeps it as ``info["stop_reason"]``, as calib's closed loops report theirs); empty when
    it ran to the end."""
    info: Mapping[str, Any] = field(default_factory=dict)
    """Scalar extras (cost breakdown, iteration counts) stored beside the value: numbers,
    booleans and strings (others, such as bytes, are not kept)."""


@dataclass(frozen=True)
class Setting:
    """One hyperparameter as the controller uses it (``calib ask`` prints these)."""

    name: str
    value: float | int
    """In the controller's own unit: an integer horizon, a sample time in s, a tolerance."""
    unit: str = ""
    description: str = ""


def settings_by_name(space: Space, x: np.ndarray) -> list[Setting]:
    """x by name, integer variables rounded: the controller settings of a family that has no
    decoding of its own."""
    return [Setting(v.name, int(round(val)) if v.integer else float(val), v.unit, v.description)
            for v, val in zip(space.variables, np.asarray(x, dtype=float))]


class BaseFamily:
    """A family of optimisation problems min_x f(x; theta), theta ~ p(theta).

    Besides f, a family declares what else it can do, so generic code asks the declaration
    instead of probing for attributes:

    - ``vectorised``: ``values(X, theta)`` evaluates many x at once (a formula);
    - ``output_names`` / ``input_names``: non-empty for a closed-loop family, whose
      ``experiment(x, theta, seed)`` returns trajectories (:class:`calib.loop.ExperimentResult`)
      of these signals;
    - ``default_x``, ``default_theta``: a good configuration and a nominal plant (None: the box
      centre); ``warm_start``: a known good x to start a search from (None: none);
    - ``describe()``: what a manifest records to identify the family (FMU checksum included).

    The defaults declared here: uniform p(theta), no batch formula, no trajectories, no default
    point, no warm start.
    """

    name: str = "family"
    theta_space: Space
    """Box of the parameters; p(theta) is uniform on it unless the family says otherwise."""
    x_space: Space
    """Box of the decision variables."""
    failure_value: float = float("inf")
    """Value told for a failed experiment without a value of its own (inf: the worst seen plus a margin)."""
    vectorised: bool = False
    output_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    default_x: np.ndarray | None = None
    default_theta: np.ndarray | None = None
    warm_start: np.ndarray | None = None
    fmu_path: Path | None = None

    @property
    def closed_loop(self) -> bool:
        return bool(self.output_names)

    @property
    def spec(self) -> dict[str, Any]:  # pragma: no cover - every family overrides it
        """JSON-able description from which :func:`calib.problems.resolve_family` rebuilds the family."""
        raise NotImplementedError

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation | float:  # pragma: no cover
        """f(x; theta) for one x (a float or an Evaluation); ``seed`` drives the experiment's noise."""
        raise NotImplementedError

    def sample_theta(self, n: int, seed: int | np.random.Generator) -> np.ndarray:
        return self.theta_space.sample(n, seed)

    def values(self, X: np.ndarray, theta: np.ndarray) -> np.ndarray:
        raise ConfigError(f"problem {self.name!r} has no vectorised formula")

    def experiment(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Any:
        raise ConfigError(f"problem {self.name!r} has no closed-loop experiment to simulate")

    def controller_settings(self, x: np.ndarray) -> list[Setting]:
        """x in the units the controller uses (a family that decodes x overrides this)."""
        return settings_by_name(self.x_space, x)

    def sample_time(self, x: np.ndarray) -> float | None:
        """The controller's sample time under x, s (None: the family does not say; a measured
        trajectory's time step is used instead)."""
        return None

    def guard(self, value: float, info: Mapping[str, Any] | None = None) -> Evaluation:
        """Turn a raw value into an Evaluation, recording NaN or inf as a failure."""
        value = float(value)
        if math.isfinite(value):
            return Evaluation(value, True, "", dict(info or {}))
        return Evaluation(self.failure_value, False, f"objective returned {value}", dict(info or {}))

    def describe(self) -> dict[str, Any]:
        """Everything a manifest needs to identify this family exactly (FMU checksum included)."""
        out = {
            "name": self.name,
            "spec": self.spec,
            "theta_space": self.theta_space.to_dicts(),
            "x_space": self.x_space.to_dicts(),
            "failure_value": self.failure_value,
        }
        if self.fmu_path is not None and Path(self.fmu_path).is_file():
            out["fmu"] = str(self.fmu_path)
            out["fmu_sha256"] = sha256_file(self.fmu_path)
        return out


class DeclaredFamily(BaseFamily):
    """A user factory's object (``package.module:factory``) seen through the declared protocol:
    it needs only ``theta_space``, ``x_space`` and ``evaluate``; every capability it does not
    declare takes the :class:`BaseFamily` default. Its ``spec`` (how a worker process rebuilds it)
    is its own if it has one, else ``default_spec``: the factory and options it was built from."""

    def __init__(self, obj: Any, default_spec: Mapping[str, Any] | None = None):
        self.obj = obj
        self._default_spec = dict(default_spec or {})
        self._takes_seed = _takes_seed(obj.evaluate, type(obj).__name__)
        self.name = str(getattr(obj, "name", type(obj).__name__))
        self.theta_space, self.x_space = obj.theta_space, obj.x_space
        for attr in ("failure_value", "vectorised", "output_names", "input_names", "default_x", "default_theta",
                     "warm_start", "fmu_path"):
            if hasattr(obj, attr):
                setattr(self, attr, getattr(obj, attr))

    @property
    def spec(self) -> dict[str, Any]:
        own = getattr(self.obj, "spec", None)
        if own is None:
            if not self._default_spec:
                raise ConfigError(f"family {self.name!r} has no spec: say how a worker rebuilds it "
                                  "({'name': 'package.module:factory', 'options': {...}})")
            return dict(self._default_spec)
        return own

    def sample_theta(self, n: int, seed: int | np.random.Generator) -> np.ndarray:
        sample = getattr(self.obj, "sample_theta", None)
        return sample(n, seed) if sample is not None else super().sample_theta(n, seed)

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation | float:
        return self.obj.evaluate(x, theta, seed) if self._takes_seed else self.obj.evaluate(x, theta)

    def values(self, X: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return self.obj.values(X, theta)

    def experiment(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Any:
        return self.obj.experiment(x, theta, seed)


def _takes_seed(evaluate: Callable[..., Any], owner: str) -> bool:
    """Whether a user's ``evaluate`` takes (x, theta, seed); (x, theta) is a plant without noise.
    Anything else would fail every experiment, so it is refused when the family is built."""
    import inspect

    try:
        params = list(inspect.signature(evaluate).parameters.values())
    except (TypeError, ValueError):
        return True  # a builtin or C callable: call it as documented
    if any(p.kind is p.VAR_POSITIONAL for p in params):
        return True
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    required = [p for p in positional if p.default is p.empty]
    if len(required) > 3 or len(positional) < 2:
        raise ConfigError(f"{owner}.evaluate must take (x, theta) or (x, theta, seed); it takes "
                          f"({', '.join(p.name for p in params)})")
    return len(positional) >= 3


Family = BaseFamily
"""What every family is: a :class:`BaseFamily` (a user factory's object is wrapped in a
:class:`DeclaredFamily` by :func:`calib.problems.resolve_family`)."""

Objective = Callable[[np.ndarray], float]
"""A plain objective x -> value, as optimisers see it."""
