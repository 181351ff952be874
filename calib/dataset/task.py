"""One plant of a sweep: run an optimiser over x on f(x; theta), keep the K best distinct points.

:func:`run_plant` is what executors run in worker processes. It receives a :class:`PlantTask`
(the family *spec*, theta and seeds: plain data, never a live FMU handle), builds the family once
per process through :func:`calib.problems.cached_family`, and returns the plant's dataset rows.
Every evaluation is recorded with its ``ok``/``reason``/``info``; the optimiser only sees values.
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from calib.dataset.plan import plant_seeds
from calib.dataset.select import distinct_best, distinct_in_order
from calib.errors import CalibError, ConfigError
from calib.optim.base import BudgetExhausted
from calib.problems.base import Evaluation

OPTIMIZERS = ("de", "glis", "cmaes", "random")
"""Optimisers a sweep can run per plant."""


@dataclass(frozen=True)
class PlantTask:
    """Everything a worker needs to run one plant (picklable, small)."""

    instance: int
    """Plant id."""
    theta: tuple[float, ...]
    """Parameter vector of the plant."""
    family: Mapping[str, Any]
    """Family spec (``Family.spec``), rebuilt once per worker process."""
    optimizer: str
    """Optimiser over x: de, glis, cmaes or random."""
    budget: int
    """Number of evaluations (experiments) of f(x; theta)."""
    keep: int
    """Number of best distinct ok points stored."""
    keep_failures: int
    """Largest number of distinct failed evaluations stored (after the ok points)."""
    decimals: int
    """Two points are the same when their unit-box coordinates agree to this many decimals."""
    sweep_seed: int
    """Sweep seed; the plant's seeds derive from it and ``instance``."""
    optimizer_options: Mapping[str, Any] = field(default_factory=dict)
    """Extra settings passed to the optimiser."""
    progress_file: str = ""
    """Where the worker writes how many experiments it has run (live progress only; optional)."""


@dataclass
class PlantResult:
    """Rows of one plant plus what the journal records about how it ran."""

    instance: int
    rows: Any  # pandas.DataFrame in the dataset row format
    status: str
    """"ok", or "failed" when the plant produced no result at all (reason says why)."""
    reason: str = ""
    evaluations: int = 0
    failed_evaluations: int = 0
    seconds: float = 0.0
    worker: str = ""
    failure_reasons: dict[str, int] = field(default_factory=dict)
    cpu_seconds: float = 0.0
    """CPU time the worker spent on the plant (wall time minus waiting for a core)."""


class EvaluationLog:
    """Records every evaluation of one plant: x, value, ok, reason, info."""

    def __init__(self, family: Any, theta: np.ndarray, budget: int, seed: int, progress_file: str = ""):
        self.progress_file = progress_file
        self._beat = 0.0
        self.family = family
        self.theta = theta
        self.budget = budget
        self.seed = seed
        self.X = np.empty((budget, family.x_space.dim))
        self.f = np.empty(budget)
        self.ok = np.ones(budget, dtype=bool)
        self.reasons: dict[int, str] = {}
        self.infos: dict[int, Mapping[str, Any]] = {}
        self.n = 0
        self._vectorised = callable(getattr(family, "values", None))
        fv = float(getattr(family, "failure_value", math.inf))
        self._failure_value = fv if math.isfinite(fv) else None

    def penalty(self) -> float:
        """Value told for a failure without a finite value of its own."""
        if self._failure_value is not None:
            return self._failure_value
        # A family without a finite failure value: a large multiple of the worst value seen.
        seen = self.f[: self.n][self.ok[: self.n]]
        return float(10 * max(1.0, np.max(np.abs(seen)))) if len(seen) else 1e12

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        """Evaluate rows of X (up to the remaining budget); raise BudgetExhausted after the last."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        remaining = self.budget - self.n
        if remaining <= 0:
            raise BudgetExhausted
        truncated = len(X) > remaining
        X = X[:remaining]
        start, stop = self.n, self.n + len(X)
        self.X[start:stop] = X
        if self._vectorised:
            values = np.asarray(self.family.values(X, self.theta), dtype=float)
            bad = ~np.isfinite(values)
            self.f[start:stop] = values
            self.ok[start:stop] = ~bad
            for i in np.flatnonzero(bad):
                self.reasons[start + i] = f"objective returned {values[i]}"
                self.f[start + i] = self.penalty()
        else:
            for i, x in enumerate(X):
                self._one(start + i, x)
                self.n = start + i + 1
                if self.progress_file and time.monotonic() - self._beat > 0.5:
                    self._heartbeat()
        self.n = stop
        if truncated:  # the last batch only partly fits: record that part, then stop the optimiser
            raise BudgetExhausted
        return self.f[start:stop].copy()

    def _heartbeat(self) -> None:
        self._beat = time.monotonic()
        try:
            tmp = f"{self.progress_file}.{os.getpid()}.tmp"
            with open(tmp, "w") as fh:
                fh.write(str(self.n))
            os.replace(tmp, self.progress_file)
        except OSError:
            # Live progress is display only (a remote worker may not see the run directory);
            # the plant's data never depends on it.
            self.progress_file = ""

    def _one(self, index: int, x: np.ndarray) -> None:
        try:
            ev = self.family.evaluate(x, self.theta, seed=self.seed)
        except ConfigError:
            raise  # a bad setting or input is the user's to fix, not a failed experiment
        except CalibError as exc:  # a simulation or FMU error is a failed experiment, recorded as data
            self.f[index], self.ok[index] = self.penalty(), False
            self.reasons[index] = f"{type(exc).__name__}: {exc}"
            return
        value = float(ev.value)
        ok = bool(ev.ok) and math.isfinite(value)
        self.ok[index] = ok
        self.f[index] = value if math.isfinite(value) else self.penalty()
        if not ok:
            self.reasons[index] = ev.reason or f"objective returned {value}"
        if ev.info:
            self.infos[index] = ev.info

    def evaluate_one(self, x: np.ndarray) -> Evaluation:
        """One point, as ask/tell optimisers see it: the (penalised) value and the ok flag."""
        value = float(self.evaluate(np.asarray(x, dtype=float)[None, :])[0])
        index = self.n - 1
        return Evaluation(value, bool(self.ok[index]), self.reasons.get(index, ""))


def optimise(name: str, log: EvaluationLog, lower: np.ndarray, upper: np.ndarray, seed: int, options: Mapping[str, Any]) -> None:
    """Run optimiser ``name`` on ``log`` until the budget is used; DE evaluates whole generations."""
    from calib.optim import make_optimizer, run

    optimizer = make_optimizer(name, lower, upper, seed, **dict(options))
    try:
        if hasattr(optimizer, "drive_batch"):
            optimizer.drive_batch(log.evaluate, log.budget - log.n)
        else:
            run(optimizer, log.evaluate_one, log.budget - log.n)
    except BudgetExhausted:
        pass


def run_plant(task: PlantTask) -> PlantResult:
    """Run one plant and return its rows (executed in a worker process)."""
    from calib.problems import cached_family

    started = time.perf_counter()
    cpu_started = time.process_time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    family = cached_family(task.family)
    theta = np.asarray(task.theta, dtype=float)
    opt_seed, eval_seed = plant_seeds(task.sweep_seed, task.instance)
    log = EvaluationLog(family, theta, task.budget, eval_seed, task.progress_file)
    lower, upper = family.x_space.lower, family.x_space.upper
    try:
        optimise(task.optimizer, log, lower, upper, opt_seed, task.optimizer_options)
    except ConfigError:
        raise  # a bad setting is the user's error: stop the sweep with its message
    except Exception as exc:
        # The family itself broke (not a recorded experiment failure): the plant fails, loudly.
        # The experiments it ran before are kept (ranked first), the failure row comes last.
        import pandas as pd

        reason = f"plant raised {type(exc).__name__}: {exc}"
        tail = traceback.format_exc(limit=-3)
        failure = failed_plant_rows(family, task, reason)
        rows = failure
        if log.n:
            done = plant_rows(family, task, log)
            failure["rank"] = len(done)
            rows = pd.concat([done, failure], ignore_index=True)
        return PlantResult(task.instance, rows, "failed", reason + "\n" + tail, log.n,
                           int((~log.ok[: log.n]).sum()), time.perf_counter() - started, worker, {reason: 1},
                           time.process_time() - cpu_started)
    rows = plant_rows(family, task, log)
    reasons: dict[str, int] = {}
    for r in log.reasons.values():
        reasons[r] = reasons.get(r, 0) + 1
    return PlantResult(
        task.instance, rows, "ok", "", log.n, int((~log.ok[: log.n]).sum()),
        time.perf_counter() - started, worker, reasons, time.process_time() - cpu_started,
    )


def plant_rows(family: Any, task: PlantTask, log: EvaluationLog):
    """Dataset rows of one plant: the K best distinct ok points, then the distinct failures."""
    n = log.n
    X, f, ok = log.X[:n], log.f[:n], log.ok[:n]
    u = family.x_space.to_unit(X)
    ok_idx = np.flatnonzero(ok)
    best = ok_idx[distinct_best(u[ok_idx], f[ok_idx], task.keep, task.decimals)]
    bad_idx = np.flatnonzero(~ok)
    failures = bad_idx[distinct_in_order(u[bad_idx], task.keep_failures, task.decimals)]
    return log_rows(family, task, log, np.concatenate([best, failures]).astype(np.int64))


def log_rows(family: Any, task: Any, log: EvaluationLog, chosen: np.ndarray):
    """Dataset rows of the evaluations ``chosen`` (indices into ``log``) of ``task``'s plant, in
    that order; ``info.eval`` is the index within the log."""
    reasons = [log.reasons.get(int(i), "") for i in chosen]
    info_keys = sorted({k for i in chosen for k, v in log.infos.get(int(i), {}).items() if _scalar(v)})
    infos = {k: [log.infos.get(int(i), {}).get(k) for i in chosen] for k in info_keys}
    return _frame(family, task, log.X[chosen], log.f[chosen], log.ok[chosen], reasons, infos, chosen)


def failed_plant_rows(family: Any, task: PlantTask, reason: str):
    """The single row that stands for a plant that produced no result (x is NaN)."""
    nan_x = np.full((1, family.x_space.dim), np.nan)
    value = float(getattr(family, "failure_value", math.inf))
    return _frame(family, task, nan_x, np.array([value if math.isfinite(value) else 1e12]),
                  np.array([False]), [reason], {}, np.array([-1]))


def _scalar(v: Any) -> bool:
    return isinstance(v, (bool, int, float, str, np.generic))


def _frame(family, task, X, f, ok, reasons, infos, evals):
    import pandas as pd

    k = len(f)
    data: dict[str, Any] = {"instance": np.full(k, task.instance, dtype=np.int64)}
    for name, value in zip(family.theta_space.names, task.theta):
        data[f"theta.{name}"] = np.full(k, float(value))
    for j, name in enumerate(family.x_space.names):
        data[f"x.{name}"] = X[:, j].astype(float)
    data["f"] = f.astype(float)
    data["rank"] = np.arange(k, dtype=np.int64)
    data["ok"] = ok.astype(bool)
    data["reason"] = np.array([str(r) for r in reasons], dtype=object)
    data["info.eval"] = np.asarray(evals, dtype=np.int64)
    for key, values in infos.items():
        data[f"info.{key}"] = values
    return pd.DataFrame(data)
