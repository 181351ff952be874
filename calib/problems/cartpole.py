"""The MPC case study: a family of cart-pole plants, 14 MPC hyperparameters, closed-loop cost J.

theta = [M, m, b, f_psi, L] ~ uniform on the Meta-GLIS box (REFERENCE.md section 1); x holds the
14 hyperparameters of section 3; f(x; theta) is the cost J of one 40 s closed-loop experiment of
the cart-pole FMU under the linear MPC (section 4, :mod:`calib.loop`). The FMU session, the
CasADi model and the symbolic QPs are kept per process, so a worker pays for them once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import ConfigError, DataError
from calib.problems.base import CRASH_VALUE, BaseFamily, Evaluation, Setting
from calib.shipped import shipped_fmu
from calib.space import Space, Variable

THETA_NAMES = ("M", "m", "b", "f_psi", "L")
THETA_LOWER = (0.5, 0.2, 0.1, 0.1, 0.3)
THETA_UPPER = (2.5, 1.0, 0.5, 0.5, 1.5)
THETA_O = np.array([1.5, 0.6, 0.3, 0.3, 0.9])
"""Centre of the family, where the authors tuned their warm start."""
THETA_IFAC = np.array([0.5, 0.2, 0.1, 0.1, 0.3])
"""Nominal plant of the IFAC 2020 paper."""

X0_PLANT = (0.0, 0.0, math.radians(10.0), 0.0)
"""Initial state [p, v, psi, w]."""
RK4_STEP = 1e-3
"""The FMU's internal RK4 step, s (REFERENCE.md: plant integrated at 1 ms, input held)."""

CALIBRATION_PROFILE = ((0, 0), (5, 0), (10, 0.8), (20, 0.8), (25, 0), (30, 0), (40, 0.8))
VALIDATION_PROFILE = ((0, 0), (5, 0.4), (10, 0), (13, 0.9), (20, 0.9), (22, 0.4), (25, 0.4), (30, 0.4), (35, 0), (40, 0))
PROFILES = {"calibration": CALIBRATION_PROFILE, "validation": VALIDATION_PROFILE}

GOOD_X = np.array([0.1, 1.0, 1.0, 60, 1.0, 0.020, -3.0, -3.0, 0.1, 0.4, 0.1, 0.4, 0.5, 0.5])
"""A configuration that is stable as written (REFERENCE.md section 3)."""
AUTHORS_WARM_START = np.array(
    [0.07538, 1.0, 0.99507, 155.63, 0.70308, 0.034241, -7.0, -1.0, 1.0, 5.55e-17, 0.32710, 0.38534, 0.62687, 1.0]
)
"""The authors' GLIS optimum at theta_o (their code ran it with the tolerances swapped)."""


def x_space() -> Space:
    """The 14 hyperparameters, in vector order."""
    tiny = 1e-16
    w = "observer process variance"
    return Space(
        (
            Variable("Q_du", tiny, 1.0, description="weight of the input increments"),
            Variable("q_y11", tiny, 1.0, description="output weight on the cart position"),
            Variable("q_y22", tiny, 1.0, description="output weight on the pole angle"),
            Variable("N_p", 5, 300, integer=True, unit="samples", description="prediction horizon (rounded)"),
            Variable("N_u_fraction", 0.3, 1.0, description="control horizon as a fraction of N_p"),
            Variable("Ts", 0.001, 0.050, unit="s", description="sample time (floored to whole ms)"),
            Variable("log10_eps_abs", -7.0, -1.0, description="log10 of OSQP's absolute tolerance"),
            Variable("log10_eps_rel", -7.0, -1.0, description="log10 of OSQP's relative tolerance"),
            Variable("W_w_p", tiny, 1.0, description=f"{w}, cart position"),
            Variable("W_w_v", tiny, 1.0, description=f"{w}, cart velocity"),
            Variable("W_w_psi", tiny, 1.0, description=f"{w}, pole angle"),
            Variable("W_w_w", tiny, 1.0, description=f"{w}, pole rate"),
            Variable("W_v_p", tiny, 1.0, description="observer measurement variance, position"),
            Variable("W_v_psi", tiny, 1.0, description="observer measurement variance, angle"),
        )
    )


def theta_space() -> Space:
    units = ("kg", "kg", "N.s/m", "1/s", "m")
    return Space(tuple(Variable(n, lo, hi, unit=u) for n, lo, hi, u in zip(THETA_NAMES, THETA_LOWER, THETA_UPPER, units)))


@dataclass(frozen=True)
class Decoded:
    """Hyperparameters of section 3 turned into what the controller uses."""

    q_du: float
    q_y: tuple[float, float]
    N_p: int
    N_u: int
    Ts: float
    eps_abs: float
    eps_rel: float
    W_w: np.ndarray
    W_v: np.ndarray


def decode_x(x: np.ndarray, authors: bool = False) -> Decoded:
    """N_p rounded, N_u = round(N_p fraction), Ts floored to whole ms, tolerances from log10.

    ``authors=True`` decodes as the authors' code did: Ts floored twice with float ``//``
    (``(x // 1e-3) * 1e-3``, then again), which turns 30.18 ms into 29 ms and 23.5 ms into
    22 ms; and the two tolerances swapped (pyMPC passes ``eps_abs=self.eps_rel``), so x[6]
    becomes OSQP's relative and x[7] its absolute tolerance.
    """
    x = np.asarray(x, dtype=float).ravel()
    if x.shape != (14,):
        raise ConfigError(f"x has shape {x.shape}, expected (14,)")
    if not np.all(np.isfinite(x)):
        raise ConfigError(f"x has non-finite entries: {x.tolist()}")
    N_p = int(min(max(round(x[3]), 5), 300))
    N_u = int(min(max(round(N_p * x[4]), 1), N_p))
    if authors:
        Ts_ms = max(1, int(((float(x[5]) // 1e-3) * 1e-3) // 1e-3))
        eps_abs, eps_rel = 10.0 ** float(x[7]), 10.0 ** float(x[6])
    else:
        # The small offset keeps 0.020 from flooring to 19 ms through binary rounding.
        Ts_ms = max(1, int(math.floor(x[5] * 1000.0 + 1e-6)))
        eps_abs, eps_rel = 10.0 ** float(x[6]), 10.0 ** float(x[7])
    return Decoded(
        q_du=float(x[0]), q_y=(float(x[1]), float(x[2])), N_p=N_p, N_u=N_u, Ts=Ts_ms / 1000.0,
        eps_abs=eps_abs, eps_rel=eps_rel, W_w=x[8:12].copy(), W_v=x[12:14].copy(),
    )


@dataclass(frozen=True)
class Profile:
    """Defaults that the ``profile`` option switches together (each can still be overridden)."""

    disturbance_std: float
    """Std of the coloured input force, N."""
    discretisation: str
    """'zoh' (exact) or 'euler' (forward Euler) for the MPC's and the observer's model."""
    decoding: str
    """'calib' or 'authors' (their Ts flooring and tolerance order, :func:`decode_x`)."""
    first_input: str
    """Input over the first sample: 'zero' or 'cold_start' (see :class:`calib.loop.ExperimentSettings`)."""
    accept_inaccurate: bool
    """Whether OSQP's 'solved inaccurate' counts as solved."""
    noise_stream: str
    """'calib' or 'authors' (their legacy random stream, :class:`calib.loop.ExperimentSettings`)."""
    formulation: str
    """The MPC's QP: 'calib' or 'pympc' (:attr:`calib.control.mpc.MPCSettings.formulation`)."""
    osqp: dict
    """OSQP settings over :class:`calib.control.mpc.OSQPOptions` (empty: calib's)."""
    plant: str = "fmu"
    """'fmu' (the FMU: fixed-step RK4, each input applied at once) or 'vode' (the FMU's equations
    integrated as the authors' code did, each new input late by vode's internal step:
    :mod:`calib.plant.vode`)."""
    c0: float | None = None
    """Timing constants of the profile, s and s per iteration and QP variable (None: this machine's)."""
    c_it: float | None = None


AUTHORS_RHO_INTERVAL = 25
"""Fixed adaptive-rho interval of the authors profile: the one OSQP 0.6.7 picked on pyMPC's QP.

0.6.7 sets the interval once, in the first solve that runs for 0.4 x its setup time, to that
iteration count rounded to the nearest multiple of 25 (at least 25). On pyMPC's QP 0.4 x the setup
time (scaling and one factorisation) is the time of 7 to 39 iterations (median 10, under 37.5 in
21 of the 22 configurations of tests/data/authors_configs.json), so the rule gives 25: in 50 of 66
setups on a loaded machine; 50 or 75 in 10 (timing noise); 6 left it unset until a later solve.
Their recorded outcomes for rand_06 (J 0.579), rand_07 (compute-time stop at 0.60 s) and rand_10
(QP failure at 17.29 s) come out of their loop, run here, at 25 and at none of 50, 75, 100.
Against their J, 25 brings calib's mean error over the 14 configurations that run to the end from
0.077 (at the 100 used before) to 0.029 and its largest from 0.52 to 0.083
(bench/authors_fidelity.py), and the vode plant (Profile.plant) to 0.007 and 0.027. rand_10's
failure needs the vode plant too: on the FMU's trajectory the step at 17.29 s takes 2950
iterations, in OSQP 0.6.7 as in 1.x (the QP sequence replayed in both), not their 4000."""
AUTHORS_C0 = 360e-6
"""Per-step time of the authors' loop (Kalman update, pyMPC's vector updates, OSQP call), s."""
AUTHORS_C_IT = 25.6e-9
"""Time per OSQP 0.6.7 iteration and pyMPC QP variable (8 (N_p + 1) + N_u of them), s.

Both fitted to their unmodified loop run on this kind of machine (thread CPU time; medians of
12 configurations over 4 s each, Pearson r 0.999)."""

EXPERIMENT_PROFILES = {
    # REFERENCE.md as calib reads it: 0.1 N, exact discretisation, tolerances as named.
    "calib": Profile(disturbance_std=0.1, discretisation="zoh", decoding="calib", first_input="zero",
                     accept_inaccurate=True, noise_stream="calib", formulation="calib", osqp={}),
    # What the authors' code actually ran (../shared/authors-configs.md, bench/authors_fidelity.py).
    "authors": Profile(
        disturbance_std=1e-4, discretisation="euler", decoding="authors", first_input="cold_start",
        accept_inaccurate=False, noise_stream="authors", formulation="pympc", plant="vode",
        # OSQP 0.6.7's defaults as pyMPC left them; 0.6.7 picked the adaptive-rho interval from
        # measured time, the fixed one it picked (AUTHORS_RHO_INTERVAL) keeps runs reproducible.
        osqp={"alpha": 1.6, "check_termination": 25, "warm_start": "previous", "adaptive_rho_interval": AUTHORS_RHO_INTERVAL},
        c0=AUTHORS_C0, c_it=AUTHORS_C_IT,
    ),
}
"""The ``profile`` option of the cart-pole."""


def default_fmu() -> Path:
    """The cart-pole FMU calib ships (package data ``calib.fmus``)."""
    return shipped_fmu("CartPole")


class CartPoleFamily(BaseFamily):
    """Cart-pole plants under a linear MPC; f(x; theta) is the closed-loop cost J.

    Options (``--problem-option key=value``):

    - ``T_exp``: experiment length, s (40).
    - ``timing``: ``model`` (default; T_calc = kappa (c0 + c_it n_var iterations), bit-reproducible)
      or ``measured`` (the clock of this machine, as the authors did).
    - ``kappa``: slow-down of the target hardware relative to this machine (1).
    - ``c0``, ``c_it``: explicit timing constants, s and s per iteration and QP variable; without
      them the constants of ``calib timing calibrate`` are used, or the built-in defaults.
    - ``timing_file``: read the calibrated constants from this file.
    - ``clock``: ``wall`` or ``cpu`` (this thread's CPU time) for ``measured`` timing.
    - ``mpc_model``: ``true`` (the MPC knows theta, as the authors) or ``nominal``
      (``nominal_theta``, default theta_o: a plant whose parameters are unknown).
    - ``reference``: ``calibration`` or ``validation`` profile of REFERENCE.md section 1.
    - ``fmu``: the FMU (default ``fmus/CartPole.fmu``; its CasADi model must sit beside it).
    - ``observer_start``: ``true`` (x_hat starts at the true initial state, as the authors) or ``zero``.
    - ``osqp``: OSQP settings overriding :class:`calib.control.mpc.OSQPOptions`.
    - ``disturbance_std``: std of the coloured input force, N (0.1; 1e-4 under ``profile=authors``).
    - ``profile``: ``calib`` (default) or ``authors``: what the authors' code actually ran
      (:data:`EXPERIMENT_PROFILES`): 1e-4 N disturbance, their Ts flooring and tolerance order,
      forward Euler, OSQP 0.6.7's settings, the cold-start input applied over the first sample,
      'solved inaccurate' as a QP failure, the plant under their integrator (``plant=vode``) and
      timing constants fitted to their loop. The
      options below and ``osqp``, ``c0``, ``c_it`` override single parts of it.
    - ``discretisation``: ``zoh`` or ``euler``.
    - ``first_input``: ``zero`` or ``cold_start``.
    - ``accept_inaccurate``: ``true`` or ``false``.
    - ``plant``: ``fmu`` (the FMU) or ``vode`` (its equations under scipy's vode, as the authors
      integrated theirs: :mod:`calib.plant.vode`).
    """

    name = "cartpole"
    failure_value = CRASH_VALUE
    default_x = GOOD_X
    """What ``calib simulate`` runs without an x: the configuration stable as written."""
    default_theta = THETA_O
    output_names = ("p", "psi")
    input_names = ("u",)

    def __init__(
        self,
        T_exp: float = 40.0,
        timing: str = "model",
        kappa: float = 1.0,
        c0: float | None = None,
        c_it: float | None = None,
        timing_file: str | None = None,
        mpc_model: str = "true",
        nominal_theta: list[float] | None = None,
        reference: str = "calibration",
        fmu: str | None = None,
        observer_start: str = "true",
        clock: str = "wall",
        osqp: dict | None = None,
        disturbance_std: float | None = None,
        profile: str | None = None,
        discretisation: str | None = None,
        first_input: str | None = None,
        accept_inaccurate: bool | None = None,
        plant: str | None = None,
    ):
        from calib.control.linear import DISCRETISATIONS
        from calib.loop import ExperimentSettings

        if profile is not None and profile not in EXPERIMENT_PROFILES:
            raise ConfigError(f"profile must be one of {sorted(EXPERIMENT_PROFILES)}, got {profile!r}")
        prof = EXPERIMENT_PROFILES[profile or "calib"]
        if discretisation is not None and discretisation not in DISCRETISATIONS:
            raise ConfigError(f"discretisation must be one of {sorted(DISCRETISATIONS)}, got {discretisation!r}")
        if accept_inaccurate is not None and not isinstance(accept_inaccurate, bool):
            raise ConfigError(f"accept_inaccurate must be true or false, got {accept_inaccurate!r}")
        if plant is not None and plant not in ("fmu", "vode"):
            raise ConfigError(f"plant must be 'fmu' or 'vode', got {plant!r}")
        if mpc_model not in ("true", "nominal"):
            raise ConfigError(f"mpc_model must be 'true' or 'nominal', got {mpc_model!r}")
        if reference not in PROFILES:
            raise ConfigError(f"reference must be one of {sorted(PROFILES)}, got {reference!r}")
        if observer_start not in ("true", "zero"):
            raise ConfigError(f"observer_start must be 'true' or 'zero', got {observer_start!r}")
        if (c0 is None) != (c_it is None):
            raise ConfigError("give both c0 and c_it, or neither (then the calibrated or default constants are used)")
        self.options: dict[str, Any] = {
            "T_exp": float(T_exp), "timing": timing, "kappa": float(kappa), "c0": c0, "c_it": c_it,
            "timing_file": timing_file, "mpc_model": mpc_model,
            "nominal_theta": None if nominal_theta is None else [float(v) for v in nominal_theta],
            "reference": reference, "fmu": None if fmu is None else str(fmu), "observer_start": observer_start,
            "clock": clock,
            "osqp": None if osqp is None else dict(osqp),
            "disturbance_std": float(prof.disturbance_std if disturbance_std is None else disturbance_std),
            # Stored as given: None keeps the spec of a default family what it was before profiles.
            "profile": profile, "discretisation": discretisation, "first_input": first_input,
            "accept_inaccurate": accept_inaccurate, "plant": plant,
        }
        self.profile = prof
        self.discretisation = prof.discretisation if discretisation is None else discretisation
        self.accept_inaccurate = prof.accept_inaccurate if accept_inaccurate is None else accept_inaccurate
        self.plant_kind = prof.plant if plant is None else plant
        # REFERENCE.md: 0.1 N. The authors' code meant the same but normalised its filter with
        # python-control's discrete impulse response, whose impulse has area 1 (height 1/dt):
        # the force it actually applied had a std of about 0.1 * 1 ms = 1e-4 N, which
        # profile=authors uses.
        self.settings = ExperimentSettings(T_exp=float(T_exp), timing=timing, clock=clock,
                                           disturbance_std=self.options["disturbance_std"],
                                           first_input=prof.first_input if first_input is None else first_input,
                                           noise_stream=prof.noise_stream)
        self.theta_space = theta_space()
        self.x_space = x_space()
        self.nominal = THETA_O.copy() if nominal_theta is None else self.theta_space.check(np.asarray(nominal_theta, float), "nominal_theta")
        self.fmu_path = Path(fmu) if fmu is not None else default_fmu()
        from calib.control.mpc import OSQPOptions

        try:
            self.osqp = OSQPOptions(**{**prof.osqp, **(osqp or {})})
        except TypeError as exc:
            raise ConfigError(f"osqp options: {exc}") from None
        self._timing = None
        self._plant = None
        self._model = None

    # --- spec and pickling ---------------------------------------------------------------------
    @property
    def spec(self) -> dict[str, Any]:
        options = {k: v for k, v in self.options.items() if v is not None}
        return {"name": "cartpole", "options": options}

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_plant"] = None
        state["_model"] = None
        return state

    # --- per-process resources -----------------------------------------------------------------
    @property
    def timing(self):
        from calib.control.timing import TimingModel, load_timing

        if self._timing is None:
            o = self.options
            if o["c0"] is not None:
                self._timing = TimingModel(c0=float(o["c0"]), c_it=float(o["c_it"]), kappa=o["kappa"], source="explicit")
            elif self.profile.c0 is not None:
                # The profile's constants describe the authors' loop, not calib's on this machine.
                self._timing = TimingModel(c0=self.profile.c0, c_it=self.profile.c_it, kappa=o["kappa"],
                                           source=f"profile {o['profile']}")
            else:
                self._timing = load_timing(kappa=o["kappa"], path=o["timing_file"])
        return self._timing

    def warm(self) -> None:
        """Load what the first experiment needs (a child process running the experiments calls
        this before its first one, so the imports and the FMU's loading are no experiment's time)."""
        import control  # noqa: F401 - the observer design (seconds of imports)

        import calib.control.mpc  # noqa: F401
        import calib.loop  # noqa: F401

        self.timing  # noqa: B018 - reads the timing file once
        self.model()
        self.plant(self.nominal)

    def model(self):
        """The plant's CasADi model, saved beside the FMU by the FMU build."""
        if self._model is None:
            from calib.toolchain.casadi_model import load_casadi_model

            self._model = load_casadi_model(self.fmu_path.with_suffix(".casadi"))
        return self._model

    def plant(self, theta: np.ndarray):
        """The plant of this process (the FMU session, or its equations under vode), set up for
        theta and the initial state."""
        start = dict(zip(THETA_NAMES, map(float, theta)))
        start.update(zip(("p0", "v0", "psi0", "w0"), X0_PLANT))
        if self.plant_kind == "vode":
            from calib.plant.vode import VodePlant

            model = self.model()
            if self._plant is None:
                self._plant = VodePlant(model, outputs=["p", "psi"])
            self._plant.configure(model.parameter_vector(start))
            return self._plant
        from calib.loop import SessionPlant
        from calib.plant import FMUPlant

        if self._plant is None:
            self._plant = SessionPlant(FMUPlant(self.fmu_path), inputs=["F"], outputs=["p", "psi"])
        start["rk4_step"] = RK4_STEP
        self._plant.configure(start)
        return self._plant

    # --- the experiment ------------------------------------------------------------------------
    def design(self, x: np.ndarray, theta: np.ndarray):
        """Controller of one experiment: linearised, discretised model and the decoded tuning."""
        from calib.control.linear import DISCRETISATIONS, linearise_casadi
        from calib.control.mpc import MPCSettings
        from calib.loop import ControllerDesign

        dec = self.decode(x)
        th = theta if self.options["mpc_model"] == "true" else self.nominal
        model = self.model()
        params = model.parameter_vector(dict(zip(THETA_NAMES, map(float, th))))
        A, B = linearise_casadi(model.ode, np.zeros(4), np.zeros(1), params)
        Ad, Bd = DISCRETISATIONS[self.discretisation](A, B, dec.Ts)
        C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
        mpc = MPCSettings(
            N_p=dec.N_p, N_u=dec.N_u, Ts=dec.Ts, q_y=dec.q_y, q_du=dec.q_du, eps_abs=dec.eps_abs, eps_rel=dec.eps_rel,
            osqp=self.osqp, accept_inaccurate=self.accept_inaccurate, formulation=self.profile.formulation,
        )
        x0_hat = np.array(X0_PLANT) if self.options["observer_start"] == "true" else None
        return ControllerDesign(Ad=Ad, Bd=Bd, C=C, mpc=mpc, W_w=dec.W_w, W_v=dec.W_v, x0_hat=x0_hat)

    @property
    def warm_start(self) -> np.ndarray:
        """The authors' GLIS optimum at theta_o, clipped into the box: GLIS-warm's first point."""
        return self.x_space.clip(AUTHORS_WARM_START)

    def reference(self):
        from calib.loop import Reference

        return Reference([PROFILES[self.options["reference"]], [(0.0, 0.0)]])

    def experiment(self, x: np.ndarray, theta: np.ndarray, seed: int = 0):
        """Run one closed-loop experiment and return its :class:`~calib.loop.ExperimentResult`."""
        from calib.loop import run_experiment

        x = self.x_space.check(np.asarray(x, float), "x")
        theta = self.theta_space.check(np.asarray(theta, float), "theta", outside="allow")
        design = self.design(x, theta)
        return run_experiment(self.plant(theta), design, self.reference(), self.settings, self.timing, seed)

    def controller_settings(self, x: np.ndarray) -> list[Setting]:
        """The decoded MPC and observer settings: N_p and N_u in samples, Ts in s, OSQP's tolerances."""
        d = self.decode(x)
        names = self.x_space.names
        out = [Setting("Q_du", d.q_du, "", "weight of the input increments"),
               Setting("q_y11", d.q_y[0], "", "output weight on the cart position"),
               Setting("q_y22", d.q_y[1], "", "output weight on the pole angle"),
               Setting("N_p", d.N_p, "samples", "prediction horizon"),
               Setting("N_u", d.N_u, "samples", "control horizon"),
               Setting("Ts", d.Ts, "s", "sample time"),
               Setting("eps_abs", d.eps_abs, "", "OSQP absolute tolerance"),
               Setting("eps_rel", d.eps_rel, "", "OSQP relative tolerance")]
        out += [Setting(n, float(v), "", "observer process variance") for n, v in zip(names[8:12], d.W_w)]
        out += [Setting(n, float(v), "", "observer measurement variance") for n, v in zip(names[12:14], d.W_v)]
        return out

    def sample_time(self, x: np.ndarray) -> float:
        return self.decode(x).Ts

    def decode(self, x: np.ndarray) -> Decoded:
        """x as this family's controller reads it (the profile chooses the decoding)."""
        return decode_x(np.asarray(x, float), authors=self.profile.decoding == "authors")

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation:
        result = self.experiment(x, theta, seed)
        return evaluation_from(result)


def evaluation_from(result) -> Evaluation:
    """An Evaluation from an experiment: a crash is a failure at 20.73, an early stop is a value."""
    cost = result.cost
    info = {
        k: cost[k]
        for k in ("J_perf", "J_calc", "J_stop", "stop_time", "solver_failures", "worst_compute_time",
                  "osqp_iterations_median", "osqp_iterations_max", "osqp_iterations_total", "samples")
    }
    info["stop_reason"] = cost["stop_reason"]
    info.update({k: result.info[k] for k in ("n_var", "max_iter") if k in result.info})
    reason = f"{cost['stop_reason']}: {cost['stop_detail']}" if cost["stop_reason"] else ""
    if cost["stop_reason"] == "crashed":
        return Evaluation(CRASH_VALUE, False, reason, info)
    J = float(cost["J"])
    if not math.isfinite(J):
        return Evaluation(CRASH_VALUE, False, f"cost is {J}", info)
    return Evaluation(J, True, reason, info)


def calibrate_timing(
    family: "CartPoleFamily | None" = None,
    n_configs: int = 12,
    seed: int = 0,
    T_exp: float = 4.0,
    path: str | Path | None = None,
) -> dict[str, Any]:
    """Fit c0, c_it of the timing model on this machine and store them (``calib timing calibrate``).

    Runs short experiments in ``measured`` mode (this thread's CPU time, robust to load) at the good configuration and at random
    configurations, takes the median step time and the median work (n_var x iterations) of each,
    and fits a line through them: medians, because a loaded machine preempts single steps.
    """
    import platform

    from calib.control.timing import fit_timing, timing_file
    from calib.manifest import write_json

    base = family or CartPoleFamily()
    fam = CartPoleFamily(**{**{k: v for k, v in base.options.items() if v is not None}, "T_exp": T_exp, "timing": "measured", "clock": "cpu"})
    X = np.vstack([GOOD_X, fam.x_space.sample(max(n_configs - 1, 2), seed)])
    work, secs = [], []
    for x in X:
        res = fam.experiment(x, THETA_O, seed)
        run = res.iterations > 0
        if run.sum() < 10:
            continue
        work.append(float(np.median(res.iterations[run])) * res.info["n_var"])
        secs.append(float(np.median(res.compute_time[run])))
    if len(work) < 3:
        raise DataError("timing calibration needs at least 3 experiments that ran 10 steps; try more configurations")
    c0, c_it, r = fit_timing(np.ones(len(work)), np.asarray(work), np.asarray(secs))
    out = {
        "c0": c0, "c_it": c_it, "pearson_r": r, "experiments": len(work), "seed": seed, "T_exp": T_exp,
        "machine": platform.node(), "processor": platform.processor() or platform.machine(),
    }
    target = Path(path) if path is not None else timing_file()
    target.parent.mkdir(parents=True, exist_ok=True)
    write_json(target, out)
    out["path"] = str(target)
    return out
