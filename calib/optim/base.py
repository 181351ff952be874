"""The optimiser protocol: ask/tell on a box, a history of every evaluation, and ``run()``.

Every optimiser minimises an objective on the box ``lower <= x <= upper`` (physical units).
Two shapes exist:

- :class:`AskTellOptimizer`: ``ask() -> x`` and ``tell(x, value)``. GLIS, CMA-ES, random
  search and the stored portfolio are of this kind; the CLI, resumable runs and workers drive
  them one evaluation at a time.
- :class:`DrivenOptimizer`: wraps a library loop that calls the objective itself (scipy's
  differential evolution and Nelder-Mead). ``drive(evaluate, budget)`` hands it an evaluate
  function that records every point, so the history is the same kind of object.

:func:`run` is the one evaluation driver of calib: a loop over either shape in which every
experiment goes through :func:`experiment`, the only place where a failure becomes data
(Optuna's ``_run_trial``). One failure policy:

- a configuration error (the family cannot run at all) propagates: the command stops;
- a transient error (timeout, dead worker) is retried a bounded number of times;
- any other exception, NaN or inf is a failed experiment, recorded with its reason.

A failure's *penalised value*: its own finite value if it has one (the MPC crash cost 20.73),
else the family's ``failure_value`` when finite, else the worst finite value told so far plus a
margin of 10 % of the finite range (``max(0.1 |worst|, 1)`` when all finite values are equal, 0
while nothing finite has been seen), recomputed from the whole history whenever it is read.

The raw value, the ``ok`` flag and the reason stay in the history; the best point is chosen
among successful evaluations only.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from calib.errors import CONFIGURATION, TRANSIENT, ConfigError, ReplayMismatch
from calib.settings import settings_dict

FAILURE_MARGIN = 0.1
"""Penalty margin above the worst finite value, as a fraction of the finite range."""

_BLAS_CONTROLLER: Any = None


def single_thread_blas() -> Any:
    """Context manager limiting BLAS to one thread for the small linear algebra of optimisers.

    A threaded BLAS on a shared, loaded machine makes a 100 x 100 eigendecomposition take
    ~100x longer than one thread does; optimisers run many of them, workers run in parallel.
    """
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _BLAS_CONTROLLER = ThreadpoolController()
    return _BLAS_CONTROLLER.limit(limits=1, user_api="blas")


# --- values -----------------------------------------------------------------------------------
RETRIES = 2
"""Reruns of an experiment that failed transiently (timeout, dead worker) before it counts as failed."""


@dataclass(frozen=True)
class Outcome:
    """One experiment as the driver recorded it: the family's value (NaN when it gave none), whether
    it succeeded, why not, its scalar extras, and how it ran."""

    value: float
    ok: bool = True
    reason: str = ""
    info: Mapping[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    attempts: int = 1


def as_outcome(value: Any) -> tuple[float, bool, str]:
    """(raw value, ok, reason) from a float or an Evaluation-like object."""
    if isinstance(value, (int, float, np.floating, np.integer)):
        raw = float(value)
        return (raw, True, "") if math.isfinite(raw) else (raw, False, f"objective returned {raw}")
    raw = float(value.value)
    ok = bool(value.ok) and math.isfinite(raw)
    if ok:  # a reason is recorded for failures; why a success stopped early is the family's info
        return raw, True, ""
    return raw, False, str(value.reason or "") or f"objective returned {raw}"


def experiment(call: Callable[[], Any], retries: int = RETRIES) -> Outcome:
    """Run one experiment and classify what happened: the only place where a failure becomes data.

    - a configuration error (:data:`calib.errors.CONFIGURATION`: the family cannot run at all)
      propagates, so the command stops before it spends its budget;
    - a transient error (:data:`calib.errors.TRANSIENT`: a timeout, a dead worker) is retried up to
      ``retries`` times, and the attempts are recorded;
    - any other exception, a NaN or an inf is one failed experiment, recorded with its reason.
    """
    attempts = 0
    t0 = time.perf_counter()
    while True:
        attempts += 1
        try:
            value = call()
        except CONFIGURATION:
            raise
        except TRANSIENT as err:
            if attempts <= retries:
                continue
            said = str(err)
            reason = said if said.startswith(f"{err.reason}:") else f"{err.reason}: {said}"
            return Outcome(math.nan, False, reason, {}, time.perf_counter() - t0, attempts)
        except Exception as err:  # noqa: BLE001 - a failed experiment is data, with its reason
            return Outcome(math.nan, False, f"{type(err).__name__}: {err}", {}, time.perf_counter() - t0, attempts)
        raw, ok, reason = as_outcome(value)
        info = {str(k): v for k, v in dict(getattr(value, "info", None) or {}).items() if isinstance(v, _INFO_TYPES)}
        said = str(getattr(value, "reason", "") or "")
        if ok and said:
            # A success with a reason stopped early (Evaluation.reason); the reason is kept where a
            # closed loop puts its own, which the staged Meta-GLIS's transfer check reads.
            info.setdefault("stop_reason", said)
        return Outcome(raw, ok, reason, info, time.perf_counter() - t0, attempts)


_INFO_TYPES = (str, bool, int, float, np.bool_, np.integer, np.floating)
"""The extras an experiment keeps, under string keys: what a history table, a JSON log and a
resumed run all hold alike (bytes or a complex number would come back from a log as something else)."""


def _replayed(x: np.ndarray, recorded: tuple[np.ndarray, Outcome], i: int) -> Outcome:
    """The recorded outcome of experiment ``i`` in place of running asked ``x``: the point must be
    the recorded one exactly, the rule an external session's replay follows (calib.session)."""
    if not np.array_equal(np.asarray(recorded[0], dtype=float), x):
        raise ReplayMismatch(f"experiment {i} of the record was run at another point than the optimiser asks for now; "
                        "the record belongs to another search (another model, settings or calib version)")
    return recorded[1]


def penalty_value(best: float, worst: float, failure_value: float = math.inf) -> float:
    """Value told for a failure without a finite value of its own: the family's ``failure_value``
    when finite, else the worst finite value seen plus 10 % of the range (0 if none seen)."""
    if math.isfinite(failure_value):
        return failure_value
    if not math.isfinite(worst):
        return 0.0
    spread = worst - best
    margin = FAILURE_MARGIN * spread if spread > 0 else max(FAILURE_MARGIN * abs(worst), 1.0)
    return worst + margin


def penalise(raw: np.ndarray, failure_value: float = math.inf) -> np.ndarray:
    """Replace non-finite entries of ``raw`` by the penalty of :func:`penalty_value`."""
    raw = np.asarray(raw, dtype=float)
    finite = np.isfinite(raw)
    out = raw.copy()
    if not finite.all():
        seen = raw[finite]
        out[~finite] = penalty_value(seen.min() if len(seen) else math.inf,
                                     seen.max() if len(seen) else -math.inf, failure_value)
    return out


class History:
    """Every evaluation an optimiser was told, in order, with how each experiment ran."""

    def __init__(self, dim: int, failure_value: float = math.inf):
        self.dim = int(dim)
        self.failure_value = float(failure_value)
        self._x: list[np.ndarray] = []
        self._raw: list[float] = []
        self._ok: list[bool] = []
        self._reasons: list[str] = []
        self._extra: dict[int, dict[str, Any]] = {}
        self._seconds: list[float] = []
        self._best = math.inf
        self._worst = -math.inf

    def __len__(self) -> int:
        return len(self._raw)

    def add(self, x: np.ndarray, value: Any, columns: Mapping[str, Any] | None = None) -> tuple[float, bool, str]:
        """Record one told point; ``value`` is a float, an Evaluation or an :class:`Outcome`
        (whose info and attempts are kept); ``columns`` are extra per-evaluation columns."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self.dim,):
            raise ConfigError(f"told point has shape {x.shape}, expected ({self.dim},)")
        raw, ok, reason = as_outcome(value)
        extra = dict(columns or {})
        if isinstance(value, Outcome):
            extra.update({f"info.{k}": v for k, v in value.info.items()})
            if value.attempts > 1:
                extra["attempts"] = value.attempts
        if extra:
            self._extra[len(self._raw)] = extra
        self._x.append(x.copy())
        self._raw.append(raw)
        self._ok.append(ok)
        self._reasons.append(reason)
        self._seconds.append(float(getattr(value, "seconds", 0.0) or 0.0))
        if math.isfinite(raw):
            self._best, self._worst = min(self._best, raw), max(self._worst, raw)
        return raw, ok, reason

    def add_values(self, X: np.ndarray, raw: np.ndarray, seconds: float = 0.0) -> np.ndarray:
        """Record the rows of ``X`` with the raw values a vectorised formula gave (a population
        of DE: 100,000 rows a run) at once; returns their penalised values. The same history and
        values as :meth:`add` then :meth:`penalised` row by row, 19 times faster (bench/history_bulk.py)."""
        X = np.asarray(X, dtype=float).reshape(len(X), -1)
        raw = np.asarray(raw, dtype=float).reshape(len(X))
        if X.shape[1] != self.dim:
            raise ConfigError(f"told points have {X.shape[1]} columns, expected {self.dim}")
        finite = np.isfinite(raw)
        self._x.extend(X.copy())
        self._raw.extend(raw.tolist())
        self._ok.extend(finite.tolist())
        self._reasons.extend("" if f else f"objective returned {v}" for v, f in zip(raw.tolist(), finite))
        self._seconds.extend([float(seconds)] * len(raw))
        out = raw.copy()
        # Each failure is penalised with the best and worst finite values recorded up to it.
        best = np.minimum.accumulate(np.where(finite, raw, math.inf))
        worst = np.maximum.accumulate(np.where(finite, raw, -math.inf))
        for i in np.flatnonzero(~finite):
            out[i] = penalty_value(min(self._best, best[i]), max(self._worst, worst[i]), self.failure_value)
        if finite.any():
            self._best, self._worst = min(self._best, float(best[-1])), max(self._worst, float(worst[-1]))
        return out

    def penalised(self, raw: float) -> float:
        """``raw`` if finite, else the penalty the current history implies (O(1))."""
        return raw if math.isfinite(raw) else penalty_value(self._best, self._worst, self.failure_value)

    @property
    def X(self) -> np.ndarray:
        return np.array(self._x).reshape(len(self._x), self.dim)

    @property
    def raw(self) -> np.ndarray:
        return np.array(self._raw, dtype=float)

    @property
    def ok(self) -> np.ndarray:
        return np.array(self._ok, dtype=bool)

    @property
    def reasons(self) -> list[str]:
        return list(self._reasons)

    @property
    def seconds(self) -> np.ndarray:
        return np.array(self._seconds, dtype=float)

    @property
    def extra(self) -> dict[int, dict[str, Any]]:
        """Per-evaluation extra columns (``info.*``, ``z.*``, ``attempts``) by evaluation index."""
        return self._extra

    @property
    def F(self) -> np.ndarray:
        """Values as optimisers use them: raw values with non-finite ones penalised."""
        return penalise(self.raw, self.failure_value)


@dataclass
class OptimResult:
    """Everything one optimisation run produced, self-describing."""

    name: str
    """Registry name of the optimiser."""
    X: np.ndarray
    """Evaluated points in order, shape (k, n), physical units."""
    F: np.ndarray
    """Values as the optimiser used them (failures penalised), shape (k,)."""
    raw: np.ndarray
    """Values as the objective returned them (NaN/inf kept), shape (k,)."""
    ok: np.ndarray
    """False where the evaluation failed, shape (k,)."""
    reasons: list[str]
    """Why each failed evaluation failed ('' for successes)."""
    best_x: np.ndarray
    """Best successful point (NaN-filled if no evaluation succeeded)."""
    best_f: float
    """Its value (inf if no evaluation succeeded)."""
    best_so_far: np.ndarray
    """Best successful value after each evaluation, shape (k,); inf before the first success."""
    settings: dict[str, Any] = field(default_factory=dict)
    """The optimiser's settings, seed and bounds, for the manifest."""
    seconds: float = 0.0
    """Wall-clock time of the whole run, objective included."""
    optimizer_seconds: float = 0.0
    """Time spent inside ask/tell (or the driver) excluding objective calls."""
    eval_seconds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Seconds of each evaluation (retries included)."""
    extra: dict[int, dict[str, Any]] = field(default_factory=dict)
    """Extra columns of some evaluations (``info.*``, ``z.*``, ``attempts``) by index."""

    @property
    def n_failed(self) -> int:
        return int((~self.ok).sum())

    def best_at(self, k: int) -> float:
        """Best successful value within the first ``k`` evaluations."""
        if k < 1 or k > len(self.best_so_far):
            raise ConfigError(f"k must be in [1, {len(self.best_so_far)}], got {k}")
        return float(self.best_so_far[k - 1])

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "X": self.X.tolist(),
            "F": self.F.tolist(),
            "raw": [float(v) if math.isfinite(v) else str(v) for v in self.raw],
            "ok": self.ok.tolist(),
            "reasons": list(self.reasons),
            "best_x": self.best_x.tolist(),
            "best_f": self.best_f,
            "settings": self.settings,
            "seconds": self.seconds,
            "optimizer_seconds": self.optimizer_seconds,
        }


def best_so_far(raw: np.ndarray, ok: np.ndarray) -> np.ndarray:
    vals = np.where(ok, raw, np.inf)
    return np.minimum.accumulate(vals) if len(vals) else vals


# --- optimisers -------------------------------------------------------------------------------
def check_box(lower: Any, upper: Any) -> tuple[np.ndarray, np.ndarray]:
    lower = np.asarray(lower, dtype=float).reshape(-1)
    upper = np.asarray(upper, dtype=float).reshape(-1)
    if lower.shape != upper.shape or lower.size == 0:
        raise ConfigError(f"lower has shape {lower.shape} and upper {upper.shape}; need equal, non-empty")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ConfigError("bounds must be finite")
    if not np.all(lower < upper):
        bad = int(np.argmax(~(lower < upper)))
        raise ConfigError(f"bound {bad} has lower {lower[bad]} >= upper {upper[bad]}")
    return lower, upper


def check_points(x0: Any, lower: np.ndarray, upper: np.ndarray, what: str = "x0") -> np.ndarray:
    """Initial points as an array (k, n) inside the box; (0, n) when ``x0`` is None."""
    n = lower.size
    if x0 is None:
        return np.zeros((0, n))
    pts = np.atleast_2d(np.asarray(x0, dtype=float))
    if pts.ndim != 2 or pts.shape[1] != n:
        raise ConfigError(f"{what} has shape {np.shape(x0)}, expected ({n},) or (k, {n})")
    if not np.all(np.isfinite(pts)):
        raise ConfigError(f"{what} contains NaN or inf")
    tol = 1e-12 * (upper - lower)
    if np.any(pts < lower - tol) or np.any(pts > upper + tol):
        raise ConfigError(f"{what} has points outside the box [lower, upper]")
    return np.clip(pts, lower, upper)


_Opt = TypeVar("_Opt", bound="Optimizer")


class Optimizer:
    """What every optimiser holds: name, box, seed, settings and history."""

    name: str = "optimizer"
    capacity: int | None = None
    """Largest number of evaluations the optimiser can propose (None: unlimited)."""

    def __init__(self, lower: Any, upper: Any, seed: int | np.random.Generator = 0, x0: Any = None):
        self.lower, self.upper = check_box(lower, upper)
        self.dim = self.lower.size
        self.seed = int(seed) if isinstance(seed, (int, np.integer)) else None
        self.rng = np.random.default_rng(seed)
        self.x0 = check_points(x0, self.lower, self.upper)
        self.history = History(self.dim)
        self.settings: Any = None

    def set_failure_value(self, value: float) -> None:
        """The family's value for failed experiments (inf: the worst seen plus a margin)."""
        self.history.failure_value = float(value)

    def close(self) -> None:
        """Release resources (the worker thread of a driven optimiser used by ask/tell)."""

    def __enter__(self: _Opt) -> _Opt:  # noqa: PYI019 - typing.Self needs Python 3.11
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "seed": self.seed,
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "x0": self.x0.tolist(),
            "settings": settings_dict(self.settings) if self.settings is not None else {},
        }

    def result(self, seconds: float = 0.0, optimizer_seconds: float = 0.0) -> OptimResult:
        h = self.history
        raw, ok = h.raw, h.ok
        bsf = best_so_far(raw, ok)
        if ok.any():
            i = int(np.argmin(np.where(ok, raw, np.inf)))
            best_x, best_f = h.X[i], float(raw[i])
        else:
            best_x, best_f = np.full(self.dim, np.nan), float("inf")
        return OptimResult(
            name=self.name,
            X=h.X,
            F=h.F,
            raw=raw,
            ok=ok,
            reasons=h.reasons,
            best_x=best_x,
            best_f=best_f,
            best_so_far=bsf,
            settings=self.describe(),
            seconds=seconds,
            optimizer_seconds=optimizer_seconds,
            eval_seconds=h.seconds,
            extra=dict(h.extra),
        )


class AskTellOptimizer(Optimizer):
    """ask() proposes one point; tell(x, value) records its value (float or Evaluation)."""

    def ask(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def tell(self, x: Any, value: Any) -> None:
        self.history.add(x, value)


class DrivenOptimizer(Optimizer):
    """An optimiser whose library loop calls the objective itself.

    :func:`run` calls :meth:`drive` directly. For callers that need ask/tell (the CLI, a
    closed-loop experiment driver), ``ask()`` runs the library loop in a worker thread that
    blocks at each objective call until ``tell()`` hands back the value: the same points, one
    at a time. The running thread keeps the optimiser alive, so call ``close()`` (or use the
    optimiser as a context manager) when done with it in ask/tell mode.
    """

    def drive(self, evaluate: Callable[[np.ndarray], float], budget: int) -> None:  # pragma: no cover
        """Call ``evaluate`` at most ``budget`` times; it records and returns the penalised value."""
        raise NotImplementedError

    def drive_batch(self, evaluate: Callable[[np.ndarray], np.ndarray], budget: int) -> None:
        """As :meth:`drive` with an ``evaluate`` of rows (k, n) -> k values (a vectorised
        objective); optimisers that propose whole populations override it."""
        self.drive(lambda x: float(evaluate(np.asarray(x, dtype=float)[None, :])[0]), budget)

    # --- ask/tell through a worker thread ---------------------------------------------------
    _thread: Any = None
    _awaiting: np.ndarray | None = None

    def _start(self) -> None:
        import queue
        import threading

        self._requests: Any = queue.Queue()
        self._replies: Any = queue.Queue()
        self._error: BaseException | None = None

        def evaluate(x: np.ndarray) -> float:
            x = np.clip(np.asarray(x, dtype=float).reshape(-1), self.lower, self.upper)
            self._requests.put(x)
            reply = self._replies.get()
            if reply is _STOP:
                raise BudgetExhausted
            return reply

        def work() -> None:
            try:
                self.drive(evaluate, 10**15)
            except BudgetExhausted:
                pass
            except BaseException as err:  # noqa: BLE001 - re-raised in the caller by ask()
                self._error = err
            finally:
                self._requests.put(_STOP)

        self._thread = threading.Thread(target=work, name=f"calib-{self.name}", daemon=True)
        self._thread.start()

    def ask(self) -> np.ndarray:
        if self._awaiting is not None:
            raise ConfigError(f"optimiser {self.name!r}: tell the value of the last asked point first")
        if self._thread is None:
            self._start()
        item = self._requests.get()
        if item is _STOP:
            self._requests.put(_STOP)
            if self._error is not None:
                raise self._error
            raise ConfigError(f"optimiser {self.name!r} ended its own search after {len(self.history)} evaluations")
        self._awaiting = item
        return item.copy()

    def tell(self, x: Any, value: Any) -> None:
        raw, _, _ = self.history.add(x, value)
        pending, self._awaiting = self._awaiting, None
        if pending is not None:
            # The library loop gets the value of the point it asked for, whatever was told.
            self._replies.put(self.history.penalised(raw))

    def close(self) -> None:
        """Stop the worker thread of ask/tell mode (no effect after run())."""
        if self._thread is not None and self._thread.is_alive():
            self._replies.put(_STOP)
            self._thread.join(timeout=5.0)


_STOP = object()


class BudgetExhausted(Exception):
    """Raised by the evaluate function of a driven optimiser when the budget is spent.

    Control flow only: the driver catches it to stop a library loop that has no budget in
    evaluations of its own. It never escapes :func:`run`.
    """


def run(
    optimizer: Optimizer,
    objective: Callable[[np.ndarray], Any],
    budget: int,
    *,
    batch: Callable[[np.ndarray], np.ndarray] | None = None,
    failure_value: float = math.inf,
    retries: int = RETRIES,
    progress: Callable[[int], None] | None = None,
    replay: Sequence[tuple[np.ndarray, Outcome]] = (),
    record: Callable[[np.ndarray, Outcome], None] | None = None,
) -> OptimResult:
    """Minimise ``objective`` with ``optimizer`` until its history holds ``budget`` evaluations.

    The one evaluation driver: every experiment of every command runs here, through
    :func:`experiment`, so one failure policy holds everywhere. ``objective(x)`` returns a float or
    an Evaluation; ``batch(X)``, if given, returns the raw values of the rows of X at once (a
    vectorised formula) and is used by optimisers that propose whole populations. A failure is
    told as its penalised value (``failure_value`` when finite, see :func:`penalty_value`), and
    the best point is chosen among successes only.

    The budget counts everything the optimiser was told, so an optimiser that already holds k
    evaluations (resumed, or told stored points) makes ``budget - k`` more. ``progress(n)`` is
    called with the number of evaluations after each one.

    Resuming an interrupted run: ``replay`` holds the (x, outcome) of the experiments it already
    ran, in order. A seeded optimiser, ask/tell or driven, asks the same points again, and each
    is told its recorded outcome instead of being run again; an asked point that is not exactly
    the recorded one is an error (another search wrote the record). ``record(x, outcome)`` is called
    after each new experiment, before the optimiser is told, so that an interruption loses at
    most the experiment in progress. A vectorised formula's populations (``batch``) are neither
    replayed nor recorded: they cost less than their record.
    """
    budget = int(budget)
    if budget < 1:
        raise ConfigError(f"budget must be a positive number of evaluations, got {budget}")
    if optimizer.capacity is not None and budget > optimizer.capacity:
        raise ConfigError(
            f"optimiser {optimizer.name!r} can propose {optimizer.capacity} points, budget is {budget}"
        )
    history = optimizer.history
    optimizer.set_failure_value(failure_value)
    t_start = time.perf_counter()
    t_objective = 0.0

    def evaluate(X: np.ndarray) -> list[Outcome]:
        nonlocal t_objective
        t0 = time.perf_counter()
        out = [experiment(lambda x=x: objective(x.copy()), retries) for x in X]
        t_objective += time.perf_counter() - t0
        return out

    def vectorised(X: np.ndarray) -> np.ndarray:
        # A formula's population: no per-row Outcome, one bulk record (same history as row by row).
        nonlocal t_objective
        t0 = time.perf_counter()
        raw = np.asarray(batch(X), dtype=float).reshape(len(X))
        each = (time.perf_counter() - t0) / len(X)
        t_objective += time.perf_counter() - t0
        return history.add_values(X, raw, each)

    replayed, n_before = list(replay), len(history)

    def outcome_of(x: np.ndarray) -> Outcome:
        i = len(history) - n_before
        if i < len(replayed):
            return _replayed(x, replayed[i], i)
        outcome = evaluate(x[None, :])[0]
        if record:
            record(x, outcome)
        return outcome

    if isinstance(optimizer, AskTellOptimizer):
        while len(history) < budget:
            x = np.asarray(optimizer.ask(), dtype=float)
            optimizer.tell(x, outcome_of(x))
            if progress:
                progress(len(history))
    elif batch is not None and (replay or record):
        raise ConfigError(f"a vectorised formula's populations are not replayed or recorded ({optimizer.name!r} "
                          "proposes whole populations): run it without replay and record")
    elif isinstance(optimizer, DrivenOptimizer):
        mismatch: list[ReplayMismatch] = []

        def evaluate_rows(X: np.ndarray) -> np.ndarray:
            X = np.clip(np.atleast_2d(np.asarray(X, dtype=float)), optimizer.lower, optimizer.upper)
            room = budget - len(history)
            if room <= 0:
                raise BudgetExhausted
            if batch is not None and len(X[:room]) > 1:
                values = vectorised(X[:room])
            else:
                values = []
                for x in X[:room]:
                    try:
                        outcome = outcome_of(x)
                    except ReplayMismatch as err:
                        # Out of the library loop as a stop: scipy turns a ValueError into its own.
                        mismatch.append(err)
                        raise BudgetExhausted from err
                    raw, _, _ = history.add(x, outcome)
                    values.append(history.penalised(raw))
            if progress:
                progress(len(history))
            if len(X) > room:  # the last population only partly fits: record that part, then stop
                raise BudgetExhausted
            return np.asarray(values)

        try:
            if batch is not None:
                optimizer.drive_batch(evaluate_rows, budget - len(history))
            else:
                optimizer.drive(lambda x: float(evaluate_rows(x)[0]), budget - len(history))
        except BudgetExhausted:
            pass
        if mismatch:
            raise mismatch[0]
    else:
        raise ConfigError(f"{type(optimizer).__name__} is neither an ask/tell nor a driven optimiser")
    seconds = time.perf_counter() - t_start
    return optimizer.result(seconds=seconds, optimizer_seconds=seconds - t_objective)
