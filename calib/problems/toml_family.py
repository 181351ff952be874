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

    [reference]                              # piecewise-linear (t, value) per output; default 0
    omega = [[0, 0], [1, 50], [5, 50]]

    [x]                                      # boxes (and defaults) of the hyperparameters
    N_p = { lower = 5, upper = 100, default = 30 }

The hyperparameters, in vector order: Q_du, q_y_<output>..., N_p, N_u_fraction, Ts,
log10_eps_abs, log10_eps_rel, W_w_<state>..., W_v_<output>... (REFERENCE.md section 3 made
generic). Options passed to :func:`family_from_toml` override the experiment and timing settings
(T_exp, timing, kappa, c0, c_it, timing_file, clock, osqp, mpc_model).
"""

from __future__ import annotations

import math

import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import ConfigError
from calib.problems.base import CRASH_VALUE, BaseFamily, Evaluation
from calib.space import Space, Variable

# "sweep" belongs to `calib dataset` (calib.dataset.sweep_section), which reads it from the same file.
_TOP = {"name", "plant", "model", "controller", "experiment", "reference", "x", "sweep"}
_MODEL = {"states", "state_starts", "linearisation", "casadi", "x_op", "u_op", "mpc_model", "nominal_theta"}
_CONTROLLER = {"u_max", "du_rate", "y_max", "slack_weight"}
_EXPERIMENT = {"T_exp", "y_limits", "perf_weights", "noise_std", "disturbance_std", "disturbance_bandwidth"}
_OPTIONS = {"T_exp", "timing", "kappa", "c0", "c_it", "timing_file", "clock", "osqp", "mpc_model", "observer_start"}


def _check_keys(table: Any, allowed: set[str], where: str) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    unknown = set(table) - allowed
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    return table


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


class TomlFamily(BaseFamily):
    """An MPC calibration family over a user's FMU, described by a TOML file."""

    failure_value = CRASH_VALUE

    def __init__(self, path: str | Path, **options: Any):
        from calib.control.mpc import OSQPOptions
        from calib.loop import ExperimentSettings
        from calib.plant import PlantConfig

        self.path = Path(path)
        unknown = set(options) - _OPTIONS
        if unknown:
            raise ConfigError(f"unknown option(s) {sorted(unknown)} for problem {str(self.path)!r}; it accepts {sorted(_OPTIONS)}")
        self.options = dict(options)
        try:
            data = tomllib.loads(self.path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{self.path}: invalid TOML: {exc}") from exc
        _check_keys(data, _TOP, str(self.path))
        if "plant" not in data:
            raise ConfigError(f"{self.path}: no [plant] section")
        where = str(self.path)
        self.plant_config = PlantConfig.from_dict(data["plant"], base_dir=self.path.parent, where=f"{where} [plant]")
        pc = self.plant_config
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
        self.state_names = tuple(model.get("states", ()))
        if self.linearisation == "casadi":
            self._model = self._load_model()
            if not self.state_names:
                self.state_names = tuple(self._model.states)
        if not self.state_names:
            raise ConfigError(f"{where} [model] states: name the FMU variables that hold the state")
        self.state_starts = tuple(model.get("state_starts", pc.initial_state))
        if len(self.state_starts) != len(self.state_names):
            raise ConfigError(
                f"{where} [model]: {len(self.state_names)} states {list(self.state_names)} but "
                f"{len(self.state_starts)} state_starts {list(self.state_starts)}"
            )
        nx = len(self.state_names)
        self.x_op = self._vec(model.get("x_op", [0.0] * nx), nx, "[model] x_op")
        self.u_op = self._vec(model.get("u_op", [0.0] * nu), nu, "[model] u_op")
        self.theta_space = pc.theta_space()
        nominal = model.get("nominal_theta", {})
        centre = (self.theta_space.lower + self.theta_space.upper) / 2
        self.nominal = np.array([float(nominal.get(n, c)) for n, c in zip(self.theta_space.names, centre)])
        self.mpc_model = self.options.get("mpc_model", model.get("mpc_model", "true"))
        if self.mpc_model not in ("true", "nominal"):
            raise ConfigError(f"mpc_model must be 'true' or 'nominal', got {self.mpc_model!r}")

        self.controller = {
            "u_max": tuple(self._vec(ctrl.get("u_max", [math.inf] * nu), nu, "[controller] u_max")),
            "du_rate": tuple(self._vec(ctrl.get("du_rate", [1e12] * nu), nu, "[controller] du_rate")),
            "y_max": tuple(self._vec(ctrl.get("y_max", [math.inf] * ny), ny, "[controller] y_max")),
            "slack_weight": float(ctrl.get("slack_weight", 1e3)),
        }
        self.settings = ExperimentSettings(
            T_exp=float(self.options.get("T_exp", exp.get("T_exp", 10.0))),
            timing=self.options.get("timing", "model"),
            clock=self.options.get("clock", "wall"),
            y_limits=tuple(self._vec(exp.get("y_limits", [math.inf] * ny), ny, "[experiment] y_limits")),
            perf_weights=tuple(self._vec(exp.get("perf_weights", [1.0] * ny), ny, "[experiment] perf_weights")),
            noise_std=tuple(self._vec(exp.get("noise_std", [0.0] * ny), ny, "[experiment] noise_std")),
            disturbance_std=float(exp.get("disturbance_std", 0.0)),
            disturbance_bandwidth=float(exp.get("disturbance_bandwidth", 5.0)),
        )
        self.profiles = [ref.get(o, [[0.0, 0.0]]) for o in pc.outputs]
        self.osqp = OSQPOptions(**(self.options.get("osqp") or {}))
        self.observer_start = self.options.get("observer_start", "true")

        xs = _check_keys(data.get("x", {}), {v.name for v, _ in _x_variables(pc.outputs, self.state_names)}, f"{where} [x]")
        variables, defaults = [], []
        for var, default in _x_variables(pc.outputs, self.state_names):
            spec = _check_keys(xs.get(var.name, {}), {"lower", "upper", "default"}, f"{where} [x] {var.name}")
            lo, hi = float(spec.get("lower", var.lower)), float(spec.get("upper", var.upper))
            variables.append(Variable(var.name, lo, hi, integer=var.integer, unit=var.unit, description=var.description))
            defaults.append(min(max(float(spec.get("default", default)), lo), hi))
        self.x_space = Space(tuple(variables))
        self.default_x = np.array(defaults)
        self.default_theta = centre
        self._timing = None
        self._plant = None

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
    def spec(self) -> dict[str, Any]:
        return {"name": str(self.path), "options": dict(self.options)}

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_plant"] = None
        state.pop("_model", None)
        return state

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
                                 self.output_names, self.x_op, self.u_op, Ts)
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

    def design(self, x: np.ndarray, theta: np.ndarray):
        from calib.control.mpc import MPCSettings
        from calib.loop import ControllerDesign

        x = np.asarray(x, float)
        ny, nx = len(self.output_names), len(self.state_names)
        q_du, q_y = x[0], tuple(x[1 : 1 + ny])
        i = 1 + ny
        N_p = int(min(max(round(x[i]), 1), 10_000))
        N_u = int(min(max(round(N_p * x[i + 1]), 1), N_p))
        Ts = max(1, int(math.floor(x[i + 2] * 1000.0 + 1e-6))) / 1000.0
        eps_abs, eps_rel = 10.0 ** x[i + 3], 10.0 ** x[i + 4]
        W_w, W_v = x[i + 5 : i + 5 + nx], x[i + 5 + nx : i + 5 + nx + ny]
        Ad, Bd, C, y_op = self.linear_model(theta, Ts)
        mpc = MPCSettings(N_p=N_p, N_u=N_u, Ts=Ts, q_y=q_y, q_du=float(q_du), eps_abs=eps_abs, eps_rel=eps_rel,
                          osqp=self.osqp, **self.controller)
        x0 = np.array([self.plant_config.start_values(theta).get(n, np.nan) for n in self.state_starts]) - self.x_op
        x0_hat = np.nan_to_num(x0) if self.observer_start == "true" else None
        return ControllerDesign(Ad=Ad, Bd=Bd, C=C, mpc=mpc, W_w=np.asarray(W_w), W_v=np.asarray(W_v), x0_hat=x0_hat), y_op

    def experiment(self, x: np.ndarray, theta: np.ndarray, seed: int = 0):
        from calib.loop import Reference, run_experiment

        x = self.x_space.check(np.asarray(x, float), "x")
        theta = self.theta_space.check(np.asarray(theta, float), "theta", outside="allow")
        design, y_op = self.design(x, theta)
        # Set-points in deviations from the operating point, like the plant outputs the loop sees.
        profiles = [[(t, v - y0) for t, v in p] for p, y0 in zip(self.profiles, y_op)]
        return run_experiment(self.plant(theta, y_op), design, Reference(profiles), self.settings, self.timing, seed)

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation:
        from calib.problems.cartpole import evaluation_from

        return evaluation_from(self.experiment(x, theta, seed))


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


def family_from_toml(path: str | Path, **options: Any) -> TomlFamily:
    """The family described by a TOML file (see the module docstring for the format)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"problem file {str(path)!r} does not exist")
    return TomlFamily(path, **options)
