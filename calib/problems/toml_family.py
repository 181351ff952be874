"""A user's MPC calibration family from a TOML file: their FMU, theta box, x space, references.

Example (every section but ``[plant]`` is optional; ``inf`` is a TOML float)::

    name = "dcmotor-speed"

    [plant]                                  # calib.plant.PlantConfig: checked against the FMU
    fmu = "../fmus/DCMotor.fmu"              # relative to this file
    inputs = ["V"]                           # inputs the MPC drives
    outputs = ["omega", "i"]                 # measured outputs
    initial_state = { i0 = 0.0, omega0 = 0.0, phi0 = 0.0 }
    [plant.theta]
    R = { lower = 0.5, upper = 2.0 }
    J = { lower = 0.005, upper = 0.02 }

    [model]
    states = ["i", "omega", "phi"]           # FMU variables holding the state
    state_starts = ["i0", "omega0", "phi0"]  # start values that set them (default: initial_state)
    linearisation = "auto"                   # "casadi" (NAME.casadi beside the FMU), "fmu" (finite
                                             # differences of the FMU itself) or "auto" (casadi if present)
    x_op = [0.0, 0.0, 0.0]                   # operating point (default zeros)
    u_op = [0.0]
    mpc_model = "true"                       # or "nominal": the MPC uses nominal_theta
    nominal_theta = { R = 1.0, J = 0.01 }    # default: centre of the box
    internal_step = 0.001                    # the FMU's fixed step (default: FMI 3 fixedInternalStepSize);
                                             # Ts is rounded down to whole steps of it

    [controller]
    u_max = [12.0]
    du_rate = [1000.0]                       # |du| <= du_rate Ts per step
    y_max = [inf, inf]                       # soft output bounds (inf: none)
    slack_weight = 1e3

    [experiment]
    T_exp = 5.0
    y_limits = [300.0, 50.0]                 # stop when |y - y_op| exceeds these
    perf_weights = [1.0, 0.0]                # J_perf = sum w_i mean |r_i - y_i|
    noise_std = [0.1, 0.01]
    disturbance_std = 0.0
    timeout = 60.0                           # s per experiment (default: from T_exp and the FMU's speed)

    [reference]                              # piecewise-linear (t, value) per output; default 0
    omega = [[0, 0], [1, 50], [5, 50]]

    [x]                                      # boxes (and defaults) of the hyperparameters
    N_p = { lower = 5, upper = 100, default = 30 }

The hyperparameters, in vector order: Q_du, q_y_<output>..., N_p, N_u_fraction, Ts,
log10_eps_abs, log10_eps_rel, W_w_<state>..., W_v_<output>... (REFERENCE.md section 3 made
generic). Options passed to :func:`family_from_toml` override the experiment and timing settings
(T_exp, timing, kappa, c0, c_it, timing_file, clock, osqp, mpc_model, timeout).

Everything that would fail every experiment the same way is checked when the family is built
(names, types and dimensions against the model description, the binary by instantiating it once),
so a sweep refuses a bad file before it spends an experiment. Experiments run in a child process
(:mod:`calib.plant.isolated`), so a hanging FMU is an ExperimentTimeout and a crashing one a
SimulationError "fmu crashed (signal N, ...)", one failed experiment each.
"""

from __future__ import annotations

import math

from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import ConfigError, FMUError
from calib.problems.toml_common import (  # noqa: F401 - PROBE_TIMEOUT, default_timeout: public here too
    PROBE_TIMEOUT,
    TomlFileFamily,
    _check_keys,
    check_options,
    read_toml,
    timeout_setting,
    _name_list,
    _number,
    _profile,
    default_timeout,
)
from calib.problems.base import CRASH_VALUE, Evaluation
from calib.space import Space, Variable

# "sweep" belongs to `calib dataset` (calib.dataset.sweep_section), which reads it from the same file.
_TOP = {"name", "objective", "plant", "model", "controller", "experiment", "reference", "x", "sweep"}
_MODEL = {"states", "state_starts", "linearisation", "casadi", "x_op", "u_op", "mpc_model", "nominal_theta",
          "internal_step"}
_CONTROLLER = {"u_max", "du_rate", "y_max", "slack_weight"}
_EXPERIMENT = {"T_exp", "y_limits", "perf_weights", "noise_std", "disturbance_std", "disturbance_bandwidth", "timeout"}
_OPTIONS = {"T_exp", "timing", "kappa", "c0", "c_it", "timing_file", "clock", "osqp", "mpc_model", "observer_start",
            "timeout"}
_NUMBER_OPTIONS = ("T_exp", "kappa", "c0", "c_it", "timeout")



def _x_variables(outputs, states) -> list[tuple[Variable, float]]:
    tiny = 1e-16
    items = [(Variable("Q_du", tiny, 1.0, description="weight of the input increments"), 0.1)]
    items += [(Variable(f"q_y_{o}", tiny, 1.0, description=f"output weight on {o}"), 1.0) for o in outputs]
    items += [
        (Variable("N_p", 5, 300, integer=True, unit="samples", description="prediction horizon"), 30),
        (Variable("N_u_fraction", 0.3, 1.0, description="control horizon as a fraction of N_p"), 1.0),
        (Variable("Ts", 0.001, 0.050, unit="s", description="sample time (floored to whole ms)"), 0.02),
        (Variable("log10_eps_abs", -7.0, -1.0, description="log10 of OSQP's absolute tolerance"), -3.0),
        (Variable("log10_eps_rel", -7.0, -1.0, description="log10 of OSQP's relative tolerance"), -3.0),
    ]
    items += [(Variable(f"W_w_{s}", tiny, 1.0, description=f"observer process variance of {s}"), 0.1) for s in states]
    items += [(Variable(f"W_v_{o}", tiny, 1.0, description=f"observer measurement variance of {o}"), 0.5) for o in outputs]
    return items


class TomlFamily(TomlFileFamily):
    """An MPC calibration family over a user's FMU, described by a TOML file."""

    failure_value = CRASH_VALUE

    def __init__(self, path: str | Path, *, isolated: bool = True, **options: Any):
        from calib.control.mpc import OSQPOptions
        from calib.loop import ExperimentSettings
        from calib.plant import PlantConfig

        self.path = Path(path)
        check_options(options, _OPTIONS, _NUMBER_OPTIONS, str(self.path))
        self.options = dict(options)
        self.isolated = isolated
        """Experiments run in a child process that a timeout or an FMU crash can kill (the default)."""
        data = read_toml(self.path)
        _check_keys(data, _TOP, str(self.path))
        from calib.problems.toml_objectives import objective_kind

        if objective_kind(data, str(self.path)) != "mpc":
            raise ConfigError(f"{self.path}: [objective] kind is not 'mpc'; build it with family_from_toml")
        if "plant" not in data:
            raise ConfigError(f"{self.path}: no [plant] section")
        where = str(self.path)
        self.plant_config = PlantConfig.from_dict(data["plant"], base_dir=self.path.parent, where=f"{where} [plant]")
        pc = self.plant_config
        if not pc.theta:
            raise ConfigError(f"{where} [plant.theta]: name at least one FMU parameter that varies across the family, "
                              "e.g. R = { lower = 0.5, upper = 2.0 }")
        if not pc.inputs:
            raise ConfigError(f"{where} [plant] inputs: the MPC needs at least one FMU input to drive; this plant "
                              "has none named")
        self.name = str(data.get("name", self.path.stem))
        model = _check_keys(data.get("model", {}), _MODEL, f"{where} [model]")
        ctrl = _check_keys(data.get("controller", {}), _CONTROLLER, f"{where} [controller]")
        exp = _check_keys(data.get("experiment", {}), _EXPERIMENT, f"{where} [experiment]")
        ref = _check_keys(data.get("reference", {}), set(pc.outputs), f"{where} [reference]")
        self.output_names, self.input_names = tuple(pc.outputs), tuple(pc.inputs)
        ny, nu = len(pc.outputs), len(pc.inputs)

        self.linearisation = model.get("linearisation", "auto")
        if self.linearisation not in ("auto", "casadi", "fmu"):
            raise ConfigError(f"{where} [model] linearisation must be 'auto', 'casadi' or 'fmu', got {self.linearisation!r}")
        casadi_path = Path(model["casadi"]) if "casadi" in model else pc.fmu.with_suffix(".casadi")
        if not casadi_path.is_absolute() and "casadi" in model:
            casadi_path = self.path.parent / casadi_path
        self.casadi_path = casadi_path
        if self.linearisation == "auto":
            self.linearisation = "casadi" if casadi_path.is_file() else "fmu"
        self.state_names = tuple(_name_list(model.get("states", ()), f"{where} [model] states"))
        if self.linearisation == "casadi":
            self._model = self._load_model()
            if not self.state_names:
                self.state_names = tuple(self._model.states)
        if not self.state_names:
            raise ConfigError(f"{where} [model] states: name the FMU variables that hold the state")
        self.state_starts = tuple(_name_list(model.get("state_starts", pc.initial_state), f"{where} [model] state_starts"))
        if len(self.state_starts) != len(self.state_names):
            raise ConfigError(
                f"{where} [model]: {len(self.state_names)} states {list(self.state_names)} but "
                f"{len(self.state_starts)} state_starts {list(self.state_starts)}"
            )
        nx = len(self.state_names)
        self.x_op = self._vec(model.get("x_op", [0.0] * nx), nx, "[model] x_op")
        self.u_op = self._vec(model.get("u_op", [0.0] * nu), nu, "[model] u_op")
        self.theta_space = pc.theta_space()
        nominal = _check_keys(model.get("nominal_theta", {}), set(self.theta_space.names), f"{where} [model] nominal_theta")
        centre = (self.theta_space.lower + self.theta_space.upper) / 2
        self.nominal = np.array([_number(nominal.get(n, c), f"{where} [model] nominal_theta.{n}")
                                 for n, c in zip(self.theta_space.names, centre)])
        self.mpc_model = self.options.get("mpc_model", model.get("mpc_model", "true"))
        if self.mpc_model not in ("true", "nominal"):
            raise ConfigError(f"mpc_model must be 'true' or 'nominal', got {self.mpc_model!r}")
        vetted = self._vet(where)
        self.internal_step = vetted["step"]
        if "internal_step" in model:
            self.internal_step = _number(model["internal_step"], f"{where} [model] internal_step")
            if not self.internal_step > 0:
                raise ConfigError(f"{where} [model] internal_step must be positive seconds, got {self.internal_step!r}")
        """The FMU's fixed internal step (s), or None: Ts is then a multiple of it."""

        self.controller = {
            "u_max": tuple(self._vec(ctrl.get("u_max", [math.inf] * nu), nu, "[controller] u_max")),
            "du_rate": tuple(self._vec(ctrl.get("du_rate", [1e12] * nu), nu, "[controller] du_rate")),
            "y_max": tuple(self._vec(ctrl.get("y_max", [math.inf] * ny), ny, "[controller] y_max")),
            "slack_weight": _number(ctrl.get("slack_weight", 1e3), f"{where} [controller] slack_weight"),
        }
        self.settings = ExperimentSettings(
            T_exp=float(self.options.get("T_exp", _number(exp.get("T_exp", 10.0), f"{where} [experiment] T_exp"))),
            timing=self.options.get("timing", "model"),
            clock=self.options.get("clock", "wall"),
            y_limits=tuple(self._vec(exp.get("y_limits", [math.inf] * ny), ny, "[experiment] y_limits")),
            perf_weights=tuple(self._vec(exp.get("perf_weights", [1.0] * ny), ny, "[experiment] perf_weights")),
            noise_std=tuple(self._vec(exp.get("noise_std", [0.0] * ny), ny, "[experiment] noise_std")),
            disturbance_std=_number(exp.get("disturbance_std", 0.0), f"{where} [experiment] disturbance_std"),
            disturbance_bandwidth=_number(exp.get("disturbance_bandwidth", 5.0), f"{where} [experiment] disturbance_bandwidth"),
        )
        self.timeout = timeout_setting(self.options, exp, where)
        """Seconds one experiment may take before it is stopped; None: derived from T_exp and the FMU's speed."""
        self._default_timeout: float | None = None
        self.profiles = [_profile(ref.get(o, [[0.0, 0.0]]), f"{where} [reference] {o}") for o in pc.outputs]
        self.osqp = OSQPOptions(**(self.options.get("osqp") or {}))
        self.observer_start = self.options.get("observer_start", "true")

        xs = _check_keys(data.get("x", {}), {v.name for v, _ in _x_variables(pc.outputs, self.state_names)}, f"{where} [x]")
        variables, defaults = [], []
        for var, default in _x_variables(pc.outputs, self.state_names):
            w = f"{where} [x] {var.name}"
            spec = _check_keys(xs.get(var.name, {}), {"lower", "upper", "default"}, w)
            lo = _number(spec.get("lower", var.lower), f"{w}.lower")
            hi = _number(spec.get("upper", var.upper), f"{w}.upper")
            if var.name == "Ts" and self.internal_step is not None and "lower" not in spec:
                lo = max(lo, self.internal_step)  # a shorter Ts would round up to one internal step anyway
            if not lo < hi:
                raise ConfigError(f"{w}: lower must be below upper, got [{lo:g}, {hi:g}]")
            value = _number(spec.get("default", min(max(default, lo), hi)), f"{w}.default")
            if not lo <= value <= hi:
                raise ConfigError(f"{w}: default {value:g} is outside its box [{lo:g}, {hi:g}]")
            variables.append(Variable(var.name, lo, hi, integer=var.integer, unit=var.unit, description=var.description))
            defaults.append(value)
        self.x_space = Space(tuple(variables))
        self.default_x = np.array(defaults)
        self.default_theta = centre
        self._timing = None
        self._plant = None
        self._worker = None

    def _vet(self, where: str) -> dict[str, Any]:
        """Check, before any experiment, everything that would fail every experiment the same way.

        The states and their start values against the model description, and the binary by
        instantiating it once (a binary that does not load is an FMUError here, with the
        loader's own words, not a failed experiment per x). Returns what the FMU declares.
        """
        from calib.plant import FMUPlant
        from calib.plant.session import check_exchangeable, close_matches

        plant = FMUPlant(self.plant_config.fmu)
        try:
            label = f"{where} [model]"
            for key, names in (("states", self.state_names), ("state_starts", self.state_starts)):
                for n in names:
                    if n not in plant.variables:
                        raise FMUError(f"{label} {key}: {n!r} is not a variable of {plant.path.name}"
                                       f"{close_matches(n, plant.variables)}")
                    check_exchangeable(f"{label} {key}", n, plant.variables[n])
            for n in self.state_starts:
                if not plant.variables[n].start_settable:
                    v = plant.variables[n]
                    raise FMUError(f"{label} state_starts: {n!r} ({v.causality}, initial {v.initial or 'unset'!r}) "
                                   "cannot be set before initialisation; name a parameter or a start value")
            cs = plant.model_description.coSimulation
            step = getattr(cs, "fixedInternalStepSize", None) if plant.fmi_version == 3 else None
            return {"step": float(step) if step else None}
        finally:
            plant.close()

    @property
    def fmu_path(self) -> Path:
        return self.plant_config.fmu

    def _vec(self, value, n: int, where: str) -> np.ndarray:
        v = np.atleast_1d(np.asarray(value, dtype=float))
        if v.shape != (n,):
            raise ConfigError(f"{self.path} {where} needs {n} value(s), got {np.asarray(value).tolist()!r}")
        return v

    def _load_model(self):
        from calib.toolchain.casadi_model import load_casadi_model

        return load_casadi_model(self.casadi_path)



    @property
    def timing(self):
        from calib.control.timing import TimingModel, load_timing

        if self._timing is None:
            o = self.options
            if ("c0" in o) != ("c_it" in o):
                raise ConfigError("give both c0 and c_it, or neither")
            if "c0" in o:
                self._timing = TimingModel(c0=float(o["c0"]), c_it=float(o["c_it"]), kappa=float(o.get("kappa", 1.0)), source="explicit")
            else:
                self._timing = load_timing(kappa=float(o.get("kappa", 1.0)), path=o.get("timing_file"))
        return self._timing

    def _session(self):
        from calib.loop import SessionPlant
        from calib.plant import FMUPlant

        if self._plant is None:
            self._plant = _OffsetPlant(SessionPlant(FMUPlant(self.plant_config.fmu), self.input_names, self.output_names))
        return self._plant

    def plant(self, theta: np.ndarray, y_op: np.ndarray):
        plant = self._session()
        plant.configure(self.plant_config.start_values(theta), self.u_op, y_op)
        return plant

    def linear_model(self, theta: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Ad, Bd, C, y_op) of the model the MPC and observer use, at sample time Ts."""
        th = theta if self.mpc_model == "true" else self.nominal
        start = self.plant_config.start_values(th)
        if self.linearisation == "fmu":
            from calib.control.fmu_linear import linearise_fmu

            session = self._session().plant.session
            return linearise_fmu(session, start, self.state_names, self.state_starts, self.input_names,
                                 self.output_names, self.x_op, self.u_op, Ts, internal_step=self.internal_step)
        import casadi as ca

        from calib.control.linear import zoh

        model = getattr(self, "_model", None) or self._load_model()
        self._model = model
        params = model.parameter_vector({k: v for k, v in start.items() if k in model.parameters})
        u_full = np.zeros(len(model.inputs))
        idx_u = [model.inputs.index(n) for n in self.input_names]
        u_full[idx_u] = self.u_op
        order = [model.states.index(n) for n in self.state_names]
        x_full = np.zeros(len(model.states))
        x_full[order] = self.x_op
        x = ca.SX.sym("x", len(model.states))
        u = ca.SX.sym("u", len(model.inputs))
        rhs = model.ode(x, u, params)
        y = model.out(x, u, params)
        idx_y = [model.outputs.index(n) for n in self.output_names]
        f = ca.Function("lin", [x, u], [ca.jacobian(rhs, x), ca.jacobian(rhs, u), ca.jacobian(y, x), y])
        A, B, C, y0 = (np.array(m, dtype=float) for m in f(x_full, u_full))
        A = A[np.ix_(order, order)]
        B = B[np.ix_(order, idx_u)]
        C = C[np.ix_(idx_y, order)]
        Ad, Bd = zoh(A, B, Ts)
        return Ad, Bd, C, y0.ravel()[idx_y]

    def sample_time(self, value: float) -> float:
        """The Ts an x entry means: floored to whole ms, and to whole internal steps of an FMU that
        declares a fixed one (at least one step), so the linearisation over Ts is the FMU's own."""
        Ts = max(1, int(math.floor(float(value) * 1000.0 + 1e-6))) / 1000.0
        h = self.internal_step
        if h is not None:
            Ts = max(1, int(math.floor(Ts / h + 1e-6))) * h
        return Ts

    def design(self, x: np.ndarray, theta: np.ndarray):
        from calib.control.mpc import MPCSettings
        from calib.loop import ControllerDesign

        x = np.asarray(x, float)
        ny, nx = len(self.output_names), len(self.state_names)
        q_du, q_y = x[0], tuple(x[1 : 1 + ny])
        i = 1 + ny
        N_p = int(min(max(round(x[i]), 1), 10_000))
        N_u = int(min(max(round(N_p * x[i + 1]), 1), N_p))
        Ts = self.sample_time(x[i + 2])
        eps_abs, eps_rel = 10.0 ** x[i + 3], 10.0 ** x[i + 4]
        W_w, W_v = x[i + 5 : i + 5 + nx], x[i + 5 + nx : i + 5 + nx + ny]
        Ad, Bd, C, y_op = self.linear_model(theta, Ts)
        mpc = MPCSettings(N_p=N_p, N_u=N_u, Ts=Ts, q_y=q_y, q_du=float(q_du), eps_abs=eps_abs, eps_rel=eps_rel,
                          osqp=self.osqp, **self.controller)
        x0 = np.array([self.plant_config.start_values(theta).get(n, np.nan) for n in self.state_starts]) - self.x_op
        x0_hat = np.nan_to_num(x0) if self.observer_start == "true" else None
        return ControllerDesign(Ad=Ad, Bd=Bd, C=C, mpc=mpc, W_w=np.asarray(W_w), W_v=np.asarray(W_v), x0_hat=x0_hat), y_op

    def experiment(self, x: np.ndarray, theta: np.ndarray, seed: int = 0):
        """One closed-loop experiment (an ExperimentResult). Raises ExperimentTimeout when it overruns
        :meth:`experiment_timeout`, SimulationError 'fmu crashed (signal N, ...)' when the FMU kills
        its process."""
        x = self.x_space.check(np.asarray(x, float), "x")
        theta = self.theta_space.check(np.asarray(theta, float), "theta", outside="allow")
        if self.isolated:
            return self._call("experiment", x, theta, seed)
        from calib.loop import Reference, run_experiment

        design, y_op = self.design(x, theta)
        # Set-points in deviations from the operating point, like the plant outputs the loop sees.
        profiles = [[(t, v - y0) for t, v in p] for p, y0 in zip(self.profiles, y_op)]
        result = run_experiment(self.plant(theta, y_op), design, Reference(profiles), self.settings, self.timing, seed)
        result.cost["Ts"] = design.mpc.Ts
        if self.internal_step is not None:
            result.cost["internal_step"] = self.internal_step
        return result

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation:
        if self.isolated:
            x = self.x_space.check(np.asarray(x, float), "x")
            theta = self.theta_space.check(np.asarray(theta, float), "theta", outside="allow")
            return self._call("evaluate", x, theta, seed)
        from calib.problems.cartpole import evaluation_from

        return evaluation_from(self.experiment(x, theta, seed))

    # -- the child process that runs experiments -------------------------------------------------

    def experiment_timeout(self) -> float:
        """Seconds one experiment may take: [experiment] timeout (or the timeout option), else
        :func:`default_timeout` of T_exp and the FMU's speed, measured once by :meth:`probe`."""
        if self.timeout is not None:
            return self.timeout
        if self._default_timeout is None:
            rate = self._child().call("probe", timeout=PROBE_TIMEOUT)
            self._default_timeout = default_timeout(self.settings.T_exp, rate)
        return self._default_timeout

    def probe(self, seconds: float = 0.5) -> float:
        """Wall seconds per simulated second of the FMU alone, at the nominal plant, inputs held
        at u_op (run in the child: a hang or crash here is the first experiment's failure)."""
        import time

        plant = self.plant(self.default_theta, np.zeros(len(self.output_names)))
        h = self.internal_step or 1e-3
        n = max(1, int(round(min(self.settings.T_exp, seconds) / h)))
        u = np.zeros(len(self.input_names))
        started = time.perf_counter()
        plant.reset()
        for _ in range(n):
            plant.step(u, h)
        return (time.perf_counter() - started) / (n * h)

    def warm(self) -> None:
        """Load what the first experiment needs (the child process calls this before its first call)."""
        import control  # noqa: F401 - the observer design (seconds of imports)
        import scipy.signal  # noqa: F401 - the disturbance filter

        import calib.control.mpc  # noqa: F401
        import calib.loop  # noqa: F401
        import calib.problems.cartpole  # noqa: F401

        self.timing  # noqa: B018 - reads the timing file once
        self._session()
        if self.linearisation == "casadi":
            import casadi  # noqa: F401

    def _child(self):
        from calib.plant.isolated import IsolatedWorker

        if self._worker is None:
            self._worker = IsolatedWorker("calib.problems.toml_family:_isolated_family",
                                          (str(self.path), self.options), label=self.plant_config.fmu.name)
        return self._worker

    def _call(self, method: str, *args):
        timeout = self.experiment_timeout()
        return self._child().call(method, *args, timeout=timeout)

    def close(self) -> None:
        """Stop the child process (the next experiment starts a new one)."""
        if self._worker is not None:
            self._worker.close()


def _isolated_family(path: str, options: dict) -> TomlFamily:
    """The family as the child process holds it: the same file and options, run in process."""
    return TomlFamily(path, isolated=False, **options)


class _OffsetPlant:
    """Deviation variables: the loop sees y - y_op and drives u_op + u."""

    def __init__(self, plant):
        self.plant = plant
        self.u_op = np.zeros(0)
        self.y_op = np.zeros(0)

    def configure(self, start_values, u_op, y_op) -> None:
        self.plant.configure(start_values)
        self.u_op, self.y_op = np.asarray(u_op, float), np.asarray(y_op, float)

    def reset(self) -> np.ndarray:
        return self.plant.reset() - self.y_op

    def step(self, u: np.ndarray, dt: float) -> np.ndarray:
        return self.plant.step(self.u_op + u, dt) - self.y_op


def family_from_toml(path: str | Path, **options: Any):
    """The family described by a TOML file: the MPC family (see the module docstring), or with
    ``[objective] kind = "tracking"`` or ``"fit"`` a :class:`~calib.problems.toml_objectives.ParameterFamily`."""
    from calib.problems.toml_objectives import ParameterFamily, objective_kind

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"problem file {str(path)!r} does not exist")
    data = read_toml(path)
    if objective_kind(data, str(path)) != "mpc":
        return ParameterFamily(path, **options)
    return TomlFamily(path, **options)
