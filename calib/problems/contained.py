"""Experiments of any family where they can be killed: one child process, a timeout per experiment.

A family's experiment is someone's code: an FMU's native ``doStep``, a user's factory calling a
simulator. It can hang or take its process down, and no ``try`` contains either. TOML families
contain their FMU themselves (:mod:`calib.problems.toml_family`); every other family that is not a
formula (the built-in cart-pole, a user's factory) is wrapped here by
:func:`calib.problems.resolve_family`. :class:`ContainedFamily` keeps the family in this process
for everything cheap (spaces, decoding, descriptions) and sends ``evaluate`` and ``experiment`` to
a child process (:class:`calib.plant.isolated.IsolatedWorker`) that builds the same family from its
spec. A call past its timeout is an :class:`~calib.errors.ExperimentTimeout` (the child is killed
and restarted), a child that dies is a SimulationError "fmu crashed (signal N, NAME)": one failed
experiment each, and the sweep goes on.

Two problem options say how experiments run, not what they compute, so they are no part of a
run's identity (a sweep resumed with another timeout is the same sweep):

- ``timeout``: seconds one experiment may take. Without it, :func:`adaptive_timeout`.
- ``isolate``: ``false`` runs experiments in this process (no timeout can stop a hang then).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections import OrderedDict
from typing import Any, Mapping

import numpy as np

from calib.errors import ConfigError, ExperimentTimeout, SimulationError
from calib.problems.base import BaseFamily

OPERATIONAL = ("timeout", "isolate")
"""Problem options of how experiments run; a run's identity leaves them out (:func:`identity`)."""

FIRST_TIMEOUT = 600.0
"""Seconds the first experiment may take without a set timeout: nothing measured says yet how
long an experiment takes (the child's start-up and a family's ``warm()`` are not counted)."""


def adaptive_timeout(slowest: float | None) -> float:
    """Timeout of the next experiment without a set one: 30 s plus 20 times the slowest experiment
    so far (the measured speed of this family on this machine), :data:`FIRST_TIMEOUT` before any."""
    if slowest is None:
        return FIRST_TIMEOUT
    return 30.0 + 20.0 * slowest


def identity(spec: Mapping[str, Any]) -> dict[str, Any]:
    """``spec`` without the operational options: what two runs must share to be the same run."""
    out = dict(spec)
    if isinstance(out.get("options"), Mapping):
        out["options"] = {k: v for k, v in out["options"].items() if k not in OPERATIONAL}
    return out


def operational_options(options: dict[str, Any], label: str) -> tuple[float | None, bool | None]:
    """Pop and check ``timeout`` and ``isolate`` from ``options`` (one-line errors)."""
    timeout = options.pop("timeout", None)
    isolate = options.pop("isolate", None)
    if timeout is not None:
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not math.isfinite(timeout) or timeout <= 0:
            raise ConfigError(f"problem {label!r}: option timeout must be positive seconds, got {timeout!r}")
        timeout = float(timeout)
    if isolate is not None and not isinstance(isolate, bool):
        raise ConfigError(f"problem {label!r}: option isolate must be true or false, got {isolate!r}")
    if isolate is False and timeout is not None:
        raise ConfigError(f"problem {label!r}: timeout={timeout:g} needs experiments in a child process; "
                          "drop isolate=false")
    return timeout, isolate


def contain(family: BaseFamily, label: str, timeout: float | None, isolate: bool | None) -> BaseFamily:
    """``family`` as the run uses it: in a child process unless it is a formula (a vectorised
    family, which cannot hang) or ``isolate`` is false; a set ``timeout`` always contains it."""
    given = {k: v for k, v in (("timeout", timeout), ("isolate", isolate)) if v is not None}
    if not given and family.vectorised:
        return family
    # isolate=false keeps the wrapper, so that the spec workers rebuild from still says so.
    return ContainedFamily(family, timeout, given, label, isolated=isolate is not False)


class ContainedFamily(BaseFamily):
    """``family`` with its experiments in a child process, each within its timeout (or, with
    ``isolated`` false, in this process, the spec saying so)."""

    _DECLARED = ("name", "theta_space", "x_space", "failure_value", "vectorised", "output_names", "input_names",
                 "default_x", "default_theta", "warm_start", "fmu_path")

    def __init__(self, family: BaseFamily, timeout: float | None, given: Mapping[str, Any], label: str,
                 isolated: bool = True):
        self.inner = family
        self.isolated = isolated
        self.timeout = timeout
        self.given = dict(given)
        self.label = label
        for attr in self._DECLARED:
            setattr(self, attr, getattr(family, attr))
        self._worker = None
        self._slowest: float | None = None

    def __getattr__(self, name: str) -> Any:
        # Anything a family adds (decode, reference, settings...) is the wrapped family's, here.
        inner = self.__dict__.get("inner")
        if inner is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(inner, name)

    def __getstate__(self) -> dict[str, Any]:  # a copy elsewhere starts its own child
        return {**self.__dict__, "_worker": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    @property
    def spec(self) -> dict[str, Any]:
        spec = dict(self.inner.spec)
        return {**spec, "options": {**dict(spec.get("options", {})), **self.given}}

    def describe(self) -> dict[str, Any]:
        return {**self.inner.describe(), "spec": self.spec}

    # -- cheap things stay here ----------------------------------------------------------------------
    def sample_theta(self, n: int, seed: int | np.random.Generator) -> np.ndarray:
        return self.inner.sample_theta(n, seed)

    def values(self, X: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return self.inner.values(X, theta)

    def controller_settings(self, x: np.ndarray):
        return self.inner.controller_settings(x)

    def sample_time(self, x: np.ndarray) -> float | None:
        return self.inner.sample_time(x)

    # -- experiments go to the child -------------------------------------------------------------------
    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0):
        return self._call("evaluate", x, theta, seed)

    def experiment(self, x: np.ndarray, theta: np.ndarray, seed: int = 0):
        if not self.inner.closed_loop:
            return self.inner.experiment(x, theta, seed)  # its own one-line refusal, no child needed
        return self._call("experiment", x, theta, seed)

    def experiment_timeout(self) -> float:
        """Seconds the next experiment may take: the ``timeout`` option, else :func:`adaptive_timeout`."""
        return self.timeout if self.timeout is not None else adaptive_timeout(self._slowest)

    def _call(self, method: str, x: np.ndarray, theta: np.ndarray, seed: int):
        if not self.isolated:
            return getattr(self.inner, method)(x, theta, seed)
        x = self.x_space.check(np.asarray(x, float), "x")
        theta = self.theta_space.check(np.asarray(theta, float), "theta", outside="allow")
        if self._worker is None:
            self._worker = _child(self.inner.spec, self.label)
        worker, lock = self._worker
        with lock:
            worker.ensure_started()
            started = time.monotonic()
            try:
                result = worker.call(method, x, theta, seed, timeout=self.experiment_timeout())
            except ExperimentTimeout:
                raise
            except SimulationError:
                self._measured(time.monotonic() - started)
                raise
            self._measured(time.monotonic() - started)
        return result

    def _measured(self, seconds: float) -> None:
        self._slowest = seconds if self._slowest is None else max(self._slowest, seconds)

    def close(self) -> None:
        """Stop the child process (the next experiment starts a new one)."""
        if self._worker is not None:
            self._worker[0].close()


_CHILDREN: "OrderedDict[str, tuple[Any, threading.Lock]]" = OrderedDict()
"""One child per family spec and process: a command that builds the same family again (a
calibration's trajectory re-runs, repeated commands in one Python session) reuses its child
instead of paying a new interpreter's imports and the FMU's loading."""

KEEP_CHILDREN = 4
"""Children kept per process, the most recently used; an older one is stopped (a family still
holding it starts it again on its next experiment)."""


def _child(spec: Mapping[str, Any], label: str) -> tuple[Any, threading.Lock]:
    import json

    from calib.plant.isolated import IsolatedWorker

    inner = dict(spec)
    inner["options"] = {**dict(inner.get("options", {})), "isolate": False}
    # The pid too: a forked copy of this process must not talk to its parent's child.
    key = json.dumps([inner, sys.path, os.getpid()], sort_keys=True, default=str)
    if key not in _CHILDREN:
        _CHILDREN[key] = (IsolatedWorker("calib.problems.contained:_in_child", (inner, list(sys.path)), label=label),
                          threading.Lock())
        while len(_CHILDREN) > KEEP_CHILDREN:
            _, (worker, lock) = _CHILDREN.popitem(last=False)
            with lock:
                worker.close()
    _CHILDREN.move_to_end(key)
    return _CHILDREN[key]


def _in_child(spec: Mapping[str, Any], path: list[str]) -> BaseFamily:
    """The family in the child process: built from the same spec, on the parent's import path
    (a user's factory module may be importable only there)."""
    sys.path[:] = list(dict.fromkeys([*path, *sys.path]))
    from calib.problems import resolve_family

    return resolve_family(spec)
