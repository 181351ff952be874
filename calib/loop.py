"""One closed-loop experiment and its cost.

The loop reads like the block diagram: a :class:`Reference` gives the set-points and their
preview, the plant (any object with ``reset()`` and ``step(u, dt)``, usually an FMU session)
integrates over one sample, :class:`Noise` adds measurement noise and the input disturbance, the
Kalman predictor and the MPC form the controller, and :class:`CostMeter` accumulates the
closed-loop cost J of REFERENCE.md section 4; :func:`run_experiment` wires them.

Timeline of sample k (t_k = k Ts), with the one-sample computational delay:

1. measure y_k (plant outputs at t_k plus noise), stop if it leaves the safe set (the
   samples are scored against the reference when the run ends);
2. the observer updates with (y_k, u_k) to x_hat[k+1|k]; the MPC solves from it with the last
   applied input u_k and the reference previewed over t_{k+2} .. t_{k+1+Np}, giving u_{k+1};
3. the plant integrates over [t_k, t_k+1) with u_k plus the disturbance d_k, both held;
4. u_{k+1} becomes the applied input of the next sample.

After a stop the input would be 0 until T_exp; nothing after the stop enters J, so the
simulation ends at T_stop and the trajectories end there too.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np
import scipy.linalg

from calib.control.mpc import MPCController, MPCSettings
from calib.control.observer import KalmanPredictor, ObserverDesignError, kalman_predictor_gain
from calib.control.timing import TimingModel
from calib.errors import ConfigError, SimulationError
from calib.problems.base import CRASH_VALUE

STOP_REASONS = ("output_limit", "qp_failed", "observer_failed", "compute_time", "crashed")
"""Every reason an experiment can end before T_exp."""


class Plant(Protocol):
    """What the loop needs from a plant: outputs at the start, and one held-input step."""

    def reset(self) -> np.ndarray:
        """Restart from the initial state; return the outputs at t = 0."""
        ...

    def step(self, u: np.ndarray, dt: float) -> np.ndarray:
        """Apply the input u over dt; return the outputs at the end of the step as a new array
        (the loop keeps it as the record of the next sample)."""
        ...


class SessionPlant:
    """The plant block on an FMU session (:class:`calib.plant.FMUPlant`): start values set at every
    reset, inputs in and outputs out through the session's value-reference fast path."""

    def __init__(self, session, inputs: Sequence[str], outputs: Sequence[str]):
        self.session = session
        self._u = session.input_refs(list(inputs))
        self._y = session.output_refs(list(outputs))
        self.start_values: dict[str, float] = {}

    def configure(self, start_values: dict[str, float]) -> None:
        """Parameters and initial state of the next run (applied by :meth:`reset`)."""
        self.start_values = dict(start_values)

    def reset(self) -> np.ndarray:
        self.session.setup(self.start_values)
        return self.session.get_real(self._y)

    def step(self, u: np.ndarray, dt: float) -> np.ndarray:
        return self.session.exchange(self._u, u, dt, self._y)


@dataclass(frozen=True)
class ExperimentSettings:
    """Everything about one experiment except the plant and the controller tuning."""

    T_exp: float = 40.0
    """Experiment length, s."""
    timing: str = "model"
    """'model' (deterministic T_calc from OSQP iterations) or 'measured' (wall clock). In both
    modes OSQP's max_iter is capped at the count the timing model says would exceed the
    compute limit."""
    y_limits: tuple[float, ...] = (1.1, math.pi / 6)
    """The experiment stops when |y_i| exceeds y_limits_i (measured outputs)."""
    perf_weights: tuple[float, ...] = (10.0, 30.0)
    """J_perf = sum_i w_i mean |r_i - y_i| over the samples of the run."""
    noise_std: tuple[float, ...] = (0.02, 0.01)
    """White measurement noise std per output, drawn at controller instants."""
    disturbance_std: float = 0.1
    """Stationary std of the coloured input disturbance (same unit as u)."""
    disturbance_bandwidth: float = 5.0
    """Corner of the disturbance filter (1 / (s / w + 1))^2, rad/s."""
    clock: str = "wall"
    """Clock of the 'measured' timing: 'wall' (perf_counter, as the authors) or 'cpu' (this
    thread's CPU time, which other processes on a loaded machine do not inflate)."""
    compute_limit: float = 2.0
    """A step slower than compute_limit Ts stops the experiment."""
    calc_budget: float = 0.8
    """J_calc penalises compute time above calc_budget Ts."""
    noise_stream: str = "calib"
    """Where the measurement noise comes from: 'calib' (a stream spawned from the seed) or
    'authors' (their legacy ``np.random.seed(seed)`` stream, in their order: one draw per ms of
    the experiment plus 20 filter time constants for the disturbance first, then p and psi at
    each sample), so a run sees the same noise as theirs with the same seed."""
    first_input: str = "zero"
    """Input over the first sample [0, Ts): 'zero' (nothing has been computed yet) or
    'cold_start' (the untimed cold-start solve from x_hat[0|-1], which the authors' code applies)."""

    def __post_init__(self) -> None:
        if self.timing not in ("model", "measured"):
            raise ConfigError(f"timing must be 'model' or 'measured', got {self.timing!r}")
        if self.noise_stream not in ("calib", "authors"):
            raise ConfigError(f"noise_stream must be 'calib' or 'authors', got {self.noise_stream!r}")
        if self.first_input not in ("zero", "cold_start"):
            raise ConfigError(f"first_input must be 'zero' or 'cold_start', got {self.first_input!r}")
        if self.clock not in ("wall", "cpu"):
            raise ConfigError(f"clock must be 'wall' or 'cpu', got {self.clock!r}")
        if not self.T_exp > 0:
            raise ConfigError(f"T_exp must be positive, got {self.T_exp!r}")
        for name in ("y_limits", "perf_weights", "noise_std"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        if not len(self.y_limits) == len(self.perf_weights) == len(self.noise_std):
            raise ConfigError("y_limits, perf_weights and noise_std need one entry per output")


# --- blocks of the diagram --------------------------------------------------------------------


class Reference:
    """Piecewise-linear set-points per output through (time, value) breakpoints, held at the ends."""

    def __init__(self, profiles: Sequence[Sequence[tuple[float, float]]]):
        self.profiles = [np.asarray(p, dtype=float).reshape(-1, 2) for p in profiles]
        for i, p in enumerate(self.profiles):
            if len(p) < 1 or np.any(np.diff(p[:, 0]) < 0):
                raise ConfigError(f"reference {i} needs breakpoints with non-decreasing times")

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Set-points at ``times``, shape (len(times), ny)."""
        return np.column_stack([np.interp(times, p[:, 0], p[:, 1]) for p in self.profiles])


class Noise:
    """Measurement noise and the coloured input disturbance of one experiment, from one seed.

    The disturbance is white noise through (1/(s/w + 1))^2, normalised to the stationary std,
    started in its stationary distribution and sampled exactly (Van Loan) at the controller
    instants. It is held over each sample: it is band-limited at w = 5 rad/s, far below the
    Nyquist rate of any Ts <= 50 ms, so holding it changes little and keeps the FMU stepping at Ts.
    Noise and disturbance use separate streams spawned from the seed.
    """

    def __init__(self, seed: int, n_steps: int, Ts: float, settings: ExperimentSettings, nu: int = 1):
        ss = np.random.SeedSequence(int(seed))
        meas_ss, dist_ss = ss.spawn(2)
        std = np.asarray(settings.noise_std)
        if settings.noise_stream == "authors":
            legacy = np.random.RandomState(int(seed))
            legacy.standard_normal(int(settings.T_exp // 1e-3) + int(20.0 / settings.disturbance_bandwidth // 1e-3))
            self.v = legacy.standard_normal((n_steps, len(std))) * std
        else:
            self.v = np.random.default_rng(meas_ss).standard_normal((n_steps, len(std))) * std
        self.d = np.column_stack(
            [
                _coloured(np.random.default_rng(s), n_steps, Ts, settings.disturbance_bandwidth, settings.disturbance_std)
                for s in dist_ss.spawn(nu)
            ]
        )


def _coloured(rng: np.random.Generator, n: int, Ts: float, w: float, std: float) -> np.ndarray:
    """n samples of white noise filtered by (1/(s/w+1))^2 with stationary std ``std``, exact at Ts."""
    A = np.array([[-w, 0.0], [w, -w]])
    B = np.array([[w], [0.0]])
    nx = 2
    # Van Loan: the discrete transition and process covariance of unit-intensity white noise.
    M = np.zeros((2 * nx, 2 * nx))
    M[:nx, :nx] = -A
    M[:nx, nx:] = B @ B.T
    M[nx:, nx:] = A.T
    E = scipy.linalg.expm(M * Ts)
    Phi = E[nx:, nx:].T
    Qd = Phi @ E[:nx, nx:]
    Qd = 0.5 * (Qd + Qd.T)
    S = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    scale = std / math.sqrt(S[1, 1])
    Lq = np.linalg.cholesky(Qd + 1e-300 * np.eye(nx))
    e = rng.standard_normal((n, nx)) @ Lq.T
    x0 = np.linalg.cholesky(S) @ rng.standard_normal(nx)
    # Phi is lower triangular [[a, 0], [c, a]]: the two states are first-order recursions,
    # run by lfilter instead of a Python loop over the samples.
    a, c = Phi[0, 0], Phi[1, 0]
    from scipy.signal import lfilter

    x1 = np.empty(n)
    x1[0] = x0[0]
    x1[1:] = lfilter([1.0], [1.0, -a], e[:-1, 0], zi=[a * x0[0]])[0]
    out = np.empty(n)
    out[0] = x0[1]
    out[1:] = lfilter([1.0], [1.0, -a], c * x1[:-1] + e[:-1, 1], zi=[a * x0[1]])[0]
    return out * scale


class CostMeter:
    """Scores a run (|r - y| per output, the worst compute time) and notes its stop; gives J and its parts."""

    def __init__(self, settings: ExperimentSettings, Ts: float):
        self.settings = settings
        self.Ts = Ts
        self._abs_err = np.zeros(len(settings.perf_weights))
        self.samples = 0
        self.worst_compute = 0.0
        self.stop_time: float | None = None
        self.stop_reason = ""
        self.stop_detail = ""

    def record(self, y: np.ndarray, r: np.ndarray, compute_time: np.ndarray) -> None:
        """Score a finished run: its measured samples (rows of y, in time order) against their
        references, and its worst compute time. Once per run, not per sample: the loop's
        per-step Python work is most of the time outside OSQP."""
        self.samples = len(y)
        if self.samples:
            # A cumulative sum adds the samples in time order, exactly as a running sum would.
            self._abs_err = np.cumsum(np.abs(r - y), axis=0)[-1]
            self.worst_compute = max(self.worst_compute, float(compute_time.max()))

    def stop(self, t: float, reason: str, detail: str) -> None:
        assert reason in STOP_REASONS
        self.stop_time, self.stop_reason, self.stop_detail = t, reason, detail

    def breakdown(self) -> dict[str, Any]:
        s, Ts = self.settings, self.Ts
        if self.stop_reason == "crashed":
            j_perf = j_calc = j_stop = math.nan
            J = CRASH_VALUE
        else:
            mean_err = self._abs_err / max(self.samples, 1)
            j_perf = float(np.dot(s.perf_weights, mean_err))
            budget = s.calc_budget * Ts
            j_calc = 1e3 * max(0.0, self.worst_compute - budget) / budget
            t_stop = s.T_exp if self.stop_time is None else self.stop_time
            j_stop = 1e3 * (s.T_exp - t_stop) / s.T_exp
            J = math.log(max(j_perf, 1e-300)) + math.log1p(j_calc) + math.log1p(j_stop)
        return {
            "J": J,
            "J_perf": j_perf,
            "J_calc": j_calc,
            "J_stop": j_stop,
            "stop_reason": self.stop_reason,
            "stop_detail": self.stop_detail,
            "stop_time": s.T_exp if self.stop_time is None else self.stop_time,
            "worst_compute_time": self.worst_compute,
            "samples": self.samples,
        }


# --- the experiment ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerDesign:
    """The controller of one experiment: discretised model, MPC tuning and observer variances."""

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    mpc: MPCSettings
    W_w: np.ndarray
    """Process noise variances of the observer (diagonal), one per state."""
    W_v: np.ndarray
    """Measurement noise variances of the observer (diagonal), one per output."""
    x0_hat: np.ndarray | None = None
    """Initial observer state x_hat[0|-1] (deviation from the operating point); None = zeros.
    The authors start it at the true initial state of the plant."""


@dataclass
class ExperimentResult:
    """Trajectories (one row per controller sample) and the cost breakdown of one experiment."""

    cost: dict[str, Any]
    time: np.ndarray
    y: np.ndarray
    """Measured outputs (with noise), (n, ny)."""
    y_true: np.ndarray
    """Plant outputs without noise, (n, ny)."""
    ref: np.ndarray
    u: np.ndarray
    """Input applied over [t_k, t_k+1), without the disturbance, (n, nu)."""
    d: np.ndarray
    x_hat: np.ndarray
    """Observer prediction x_hat[k|k-1] used at sample k, (n, nx)."""
    iterations: np.ndarray
    compute_time: np.ndarray
    status: list[str]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def J(self) -> float:
        return float(self.cost["J"])

    def columns(self, y_names: Sequence[str], u_names: Sequence[str]) -> dict[str, np.ndarray]:
        """Named columns for a table (CSV, Parquet): the family's output and input names."""
        cols: dict[str, np.ndarray] = {"t": self.time}
        for i, name in enumerate(y_names):
            cols[name] = self.y[:, i]
            cols[f"{name}_true"] = self.y_true[:, i]
            cols[f"{name}_ref"] = self.ref[:, i]
        for i, name in enumerate(u_names):
            cols[name] = self.u[:, i]
            cols[f"{name}_disturbance"] = self.d[:, i]
        for i in range(self.x_hat.shape[1]):
            cols[f"x_hat_{i}"] = self.x_hat[:, i]
        cols["osqp_iterations"] = self.iterations
        cols["compute_time"] = self.compute_time
        cols["qp_status"] = np.array(self.status, dtype=object)
        return cols


def _first_outside(y: list[float], limits: Sequence[float]) -> int:
    """Index of the first |y_i| > limits_i, or -1. On Python floats: for a few outputs, once per
    step, a loop is cheaper than the three numpy calls of the vectorised test."""
    for i, (value, limit) in enumerate(zip(y, limits)):
        if abs(value) > limit:
            return i
    return -1


def run_experiment(
    plant: Plant,
    design: ControllerDesign,
    reference: Reference,
    settings: ExperimentSettings,
    timing: TimingModel,
    seed: int = 0,
) -> ExperimentResult:
    """Run one closed-loop experiment; a plant crash ends it with the crash cost, never raises."""
    mpc = design.mpc
    Ts = mpc.Ts
    n_steps = int(math.floor(settings.T_exp / Ts + 1e-9))
    ny, nu, nx = design.C.shape[0], design.Bd.shape[1], design.Ad.shape[0]
    noise = Noise(seed, n_steps, Ts, settings, nu)
    # Set-points of every sample plus the preview past the end (held at the last breakpoint).
    ref_all = reference.sample(np.arange(n_steps + mpc.N_p + 2) * Ts)
    meter = CostMeter(settings, Ts)
    limits = settings.y_limits

    # Per-sample records as lists of the loop's own fresh arrays and ints (an append is cheaper
    # than a row store into a preallocated array), stacked once when the run ends.
    rec_yt: list[np.ndarray] = []
    rec_xh: list[np.ndarray] = []
    rec_u: list[np.ndarray] = []
    rec_it: list[int] = []
    rec_wall: list[float] = []
    rec_status: list[str] = []
    info: dict[str, Any] = {"n_steps": n_steps}
    controller: MPCController | None = None
    n_var = 0
    measured = settings.timing == "measured"

    def result() -> ExperimentResult:
        k_end = len(rec_yt)
        y_true = np.array(rec_yt, dtype=float).reshape(k_end, ny)
        # The measurements once for the whole run: the same sums the loop made per sample.
        y = y_true + noise.v[:k_end]
        it = np.array(rec_it, dtype=np.int64)
        if measured:
            t_calc = np.array(rec_wall, dtype=float)
        else:
            t_calc = timing.times(n_var, it)
        if len(it) < k_end:  # the last sample stopped before its solve
            it = np.concatenate([it, np.zeros(k_end - len(it), dtype=np.int64)])
            t_calc = np.concatenate([t_calc, np.zeros(k_end - len(t_calc))])
        meter.record(y, ref_all[:k_end], t_calc)
        cost = meter.breakdown()
        cost["solver_failures"] = int(sum(s not in ("solved", "not run") for s in rec_status))
        cost["osqp_iterations_median"] = float(np.median(it)) if len(it) else 0.0
        cost["osqp_iterations_max"] = int(it.max()) if len(it) else 0
        cost["osqp_iterations_total"] = int(it.sum())
        # Every solve, the untimed cold start included: it is time inside OSQP's solve too.
        cost["osqp_solve_time"] = float(controller.solve_time_total) if controller else 0.0
        cost["osqp_run_time"] = float(controller.run_time_total) if controller else 0.0
        return ExperimentResult(
            cost=cost, time=np.arange(k_end) * Ts, y=y, y_true=y_true, ref=ref_all[:k_end],
            u=np.array(rec_u, dtype=float).reshape(k_end, nu), d=noise.d[:k_end],
            x_hat=np.array(rec_xh, dtype=float).reshape(k_end, nx), iterations=it,
            compute_time=t_calc, status=rec_status + ["not run"] * (k_end - len(rec_status)), info=info,
        )

    try:
        y_true = np.array(plant.reset(), dtype=float)
    except SimulationError as exc:
        meter.stop(0.0, "crashed", f"plant failed at reset: {exc}")
        return result()

    # The observer design is part of the experiment: a failed design stops it at t = 0,
    # scored on the first measurement.
    try:
        L = kalman_predictor_gain(design.Ad, design.C, np.diag(design.W_w), np.diag(design.W_v))
    except ObserverDesignError as exc:
        rec_yt.append(y_true)
        rec_xh.append(np.full(nx, np.nan))
        rec_u.append(np.zeros(nu))
        meter.stop(0.0, "observer_failed", str(exc))
        return result()
    observer = KalmanPredictor(design.Ad, design.Bd, design.C, L, design.x0_hat)
    controller = MPCController(mpc, design.Ad, design.Bd, design.C)
    n_var = controller.n_var
    limit = settings.compute_limit * Ts
    max_iter = timing.max_iterations(n_var, limit)
    info.update(n_var=n_var, n_con=controller.structure.m, max_iter=min(max_iter, mpc.max_iter))
    # In model mode T_calc exceeds the limit exactly from this iteration count on, so the loop
    # compares counts and T_calc is computed for the whole run at its end.
    it_stop = timing.first_exceeding(n_var, limit)
    it_stop = math.inf if measured or it_stop is None else it_stop
    ny_p = ny * mpc.N_p
    ref_flat = ref_all.ravel()
    # Cold start outside the loop and untimed, as the authors did (it costs 10-25x a warm solve).
    # Being untimed, it runs to the solver's own cap: capped at the deadline's count, a cold
    # start that needs more ended unsolved and left the first timed steps without a warm start.
    cold = controller.step(observer.x_hat, np.zeros(nu), ref_flat[ny : ny + ny_p])
    controller.set_max_iter(min(max_iter, mpc.max_iter))

    u_applied = cold.u.copy() if settings.first_input == "cold_start" and cold.solved else np.zeros(nu)
    perf = time.perf_counter if settings.clock == "wall" else time.thread_time
    v_all, d_all = noise.v, noise.d
    x_hat = observer.x_hat
    for k in range(n_steps):
        y = y_true + v_all[k]
        rec_yt.append(y_true)
        rec_xh.append(x_hat)
        rec_u.append(u_applied)
        i = _first_outside(y.tolist(), limits)
        if i >= 0:
            t = k * Ts
            meter.stop(t, "output_limit", f"|y[{i}]| = {abs(y[i]):.4g} > {limits[i]:.4g} at t = {t:.3f} s")
            return result()

        if measured:
            t0 = perf()
        x_hat = observer.step(y, u_applied)
        qp = controller.step(x_hat, u_applied, ref_flat[(k + 2) * ny : (k + 2) * ny + ny_p])
        rec_it.append(qp.iterations)
        rec_status.append(qp.status)
        if measured:
            t_calc = perf() - t0
            rec_wall.append(t_calc)
            over = t_calc > limit
        else:
            over = qp.iterations >= it_stop
        if over:
            t = k * Ts
            t_calc = t_calc if measured else timing.time(n_var, qp.iterations)
            meter.stop(t, "compute_time", f"step took {t_calc * 1e3:.3g} ms > {limit * 1e3:.3g} ms at t = {t:.3f} s")
            return result()
        if not qp.solved:
            t = k * Ts
            meter.stop(t, "qp_failed", f"OSQP status {qp.status!r} at t = {t:.3f} s")
            return result()
        try:
            y_true = np.asarray(plant.step(u_applied + d_all[k], Ts), dtype=float)
        except SimulationError as exc:
            t = k * Ts
            meter.stop(t, "crashed", f"plant failed at t = {t:.3f} s: {exc}")
            return result()
        u_applied = qp.u
    return result()


__all__ = [
    "STOP_REASONS",
    "ControllerDesign",
    "SessionPlant",
    "CostMeter",
    "ExperimentResult",
    "ExperimentSettings",
    "Noise",
    "Plant",
    "Reference",
    "run_experiment",
]
