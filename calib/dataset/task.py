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
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from collections import Counter

from calib.dataset.plan import plant_seeds
from calib.dataset.select import distinct_best, distinct_in_order
from calib.errors import CONFIGURATION
from calib.history import ExperimentLog
from calib.optim.base import OptimResult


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
    """Optimiser over x (a name of :data:`calib.optim.OPTIMIZERS`)."""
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
    log_file: str = ""
    """Where the worker logs each experiment as it ends, and from which a rerun resumes the
    plant (:class:`calib.history.ExperimentLog`; optional)."""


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
    replayed: int = 0
    """Experiments taken from the plant's log of an interrupted earlier run (counted in ``evaluations``)."""


def run_plant(task: PlantTask) -> PlantResult:
    """Run one plant and return its rows (executed in a worker process)."""
    from calib.optim import make_optimizer
    from calib.problems import cached_family

    started = time.perf_counter()
    cpu_started = time.process_time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    family = cached_family(task.family)
    opt_seed, eval_seed = plant_seeds(task.sweep_seed, task.instance)
    space = family.x_space
    built = []

    def build():
        built.append(make_optimizer(task.optimizer, space.lower, space.upper, opt_seed, **dict(task.optimizer_options)))
        return built[-1]

    heartbeat = Heartbeat(task.progress_file)
    heartbeat(0)  # the plant is in flight from now on (a killed session's journal names it)
    key = {k: v for k, v in asdict(task).items() if k not in ("progress_file", "log_file")}
    log = ExperimentLog(task.log_file, key)
    try:
        # The heartbeat counts this session's experiments: the sweep counted the logged ones.
        result = log.drive(build, family, task.theta, task.budget, seed=eval_seed,
                           progress=lambda n: heartbeat(max(0, n - len(log))))
        status, reason = "ok", ""
    except CONFIGURATION:
        raise  # the family cannot run at all: stop the sweep with its message
    except Exception as exc:  # noqa: BLE001 - the optimiser itself broke: the plant fails, loudly
        if not built:
            raise
        # The experiments it ran before are kept (ranked first), the failure row comes last.
        result = built[-1].result()
        status = "failed"
        reason = f"plant raised {type(exc).__name__}: {exc}\n" + traceback.format_exc(limit=-3)
    rows = plant_rows(family, task, result)
    if status != "ok":
        import pandas as pd

        failure = failed_plant_rows(family, task, reason.splitlines()[0])
        failure["rank"] = len(rows)
        rows = pd.concat([rows, failure], ignore_index=True)
    n_failed = int((~result.ok).sum())
    reasons = dict(Counter(r for r, ok in zip(result.reasons, result.ok) if not ok))
    if status != "ok":
        reasons[reason.splitlines()[0]] = 1
    # A resumed plant ran its replayed experiments in an earlier session: their time counts.
    return PlantResult(task.instance, rows, status, reason, len(result.F), n_failed,
                       time.perf_counter() - started + log.replayed_seconds, worker, reasons,
                       time.process_time() - cpu_started, replayed=len(log))


class Heartbeat:
    """Writes how many experiments a plant has run, about twice a second (live progress only)."""

    def __init__(self, path: str):
        self.path, self._beat = path, 0.0

    def __call__(self, n: int) -> None:
        if not self.path or time.monotonic() - self._beat < 0.5:
            return
        self._beat = time.monotonic()
        try:
            tmp = f"{self.path}.{os.getpid()}.tmp"
            with open(tmp, "w") as fh:
                fh.write(str(n))
            os.replace(tmp, self.path)
        except OSError:
            # Live progress is display only (a remote worker may not see the run directory);
            # the plant's data never depends on it.
            self.path = ""


def plant_rows(family: Any, task: PlantTask, result: OptimResult):
    """Dataset rows of one plant: the K best distinct ok points, then the distinct failures."""
    u = family.x_space.to_unit(result.X)
    f, ok = result.F, result.ok
    ok_idx = np.flatnonzero(ok)
    best = ok_idx[distinct_best(u[ok_idx], f[ok_idx], task.keep, task.decimals)]
    bad_idx = np.flatnonzero(~ok)
    failures = bad_idx[distinct_in_order(u[bad_idx], task.keep_failures, task.decimals)]
    return log_rows(family, task, result, np.concatenate([best, failures]).astype(np.int64))


def log_rows(family: Any, task: Any, result: OptimResult, chosen: np.ndarray):
    """Dataset rows of the evaluations ``chosen`` (indices into ``result``) of ``task``'s plant, in
    that order; ``info.eval`` is the index within the plant's run."""
    reasons = [result.reasons[int(i)] for i in chosen]
    extras = [result.extra.get(int(i), {}) for i in chosen]
    info_keys = sorted({k for e in extras for k, v in e.items() if k.startswith("info.") and _scalar(v)})
    infos = {k[5:]: [e.get(k) for e in extras] for k in info_keys}
    X = result.X[chosen] if len(chosen) else np.zeros((0, family.x_space.dim))
    return _frame(family, task, X, result.F[chosen], result.ok[chosen], reasons, infos, chosen)


def failed_plant_rows(family: Any, task: PlantTask, reason: str):
    """The single row that stands for a plant that produced no result (x is NaN)."""
    nan_x = np.full((1, family.x_space.dim), np.nan)
    value = family.failure_value if math.isfinite(family.failure_value) else 1e12
    return _frame(family, task, nan_x, np.array([value]), np.array([False]), [reason], {}, np.array([-1]))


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
