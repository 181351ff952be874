"""TOML families whose x are FMU parameters: ``[objective] kind = "tracking"`` or ``"fit"``.

The MPC family (:mod:`calib.problems.toml_family`) tunes calib's controller around a plant. Many
plants users have carry their controller inside the model (a PI loop in Modelica) or are models
to be calibrated against measurements. For those, x are parameters of the FMU itself and one
experiment is one open-loop run of the FMU:

``tracking``
    x are e.g. controller gains inside the model. The FMU runs for T_exp with its inputs (if
    any) following ``[objective] inputs``; the cost is the weighted mean absolute tracking error
    of the outputs against ``[reference]`` plus ``effort_weight`` times the mean square of the
    ``effort`` variables. A run whose tracking error leaves ``y_limits`` is unstable: it stops
    there and pays ``stop_penalty`` times the fraction of T_exp it did not run.

``fit``
    x are model parameters. The FMU is driven by the measured inputs of a CSV file (held between
    samples) and scored against the measured outputs: sum_i w_i RMSE_i / std_i, the weighted
    root-mean-square error normalised by the spread of each measured output.

Example::

    name = "pi-motor"
    [objective]
    kind = "tracking"
    effort = ["V"]                    # variables whose mean square is the input effort
    effort_weight = 1e-3
    y_limits = [50.0]                 # |r - y| beyond this: unstable, the run stops early
    [plant]
    fmu = "../fmus/PIMotor.fmu"
    outputs = ["omega"]               # no inputs needed
    [plant.theta]
    J = { lower = 0.005, upper = 0.02 }
    [x]                               # FMU parameters tuned
    Kp = { lower = 0.01, upper = 10, default = 1 }
    Ki = { lower = 0.0, upper = 50, default = 5 }
    [experiment]
    T_exp = 2.0
    step = 0.001                      # communication step (default: the FMU's internal or default step)
    [reference]
    omega = [[0, 0], [0.1, 10], [2, 10]]

A fit family reads ``[objective] data = "measured.csv"`` (relative to the TOML file), ``time``
(its time column, default "time") and ``weights`` (per output, default 1); the CSV holds a column
per input and per output of ``[plant]``; T_exp is the last time of the file.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import ConfigError, FMUError, SimulationError
from calib.problems.base import Evaluation
from calib.problems.toml_common import PROBE_TIMEOUT, TomlFileFamily, _check_keys, check_options, read_toml, timeout_setting, _name_list, _number, _profile, default_timeout
from calib.space import Space, Variable

KINDS = ("mpc", "tracking", "fit")
_TOP = {"name", "objective", "plant", "experiment", "reference", "x", "sweep"}
_OBJECTIVE = {
    "tracking": {"kind", "weights", "effort", "effort_weight", "inputs", "y_limits", "stop_penalty"},
    "fit": {"kind", "data", "time", "weights"},
}
_EXPERIMENT = {"tracking": {"T_exp", "step", "timeout"}, "fit": {"step", "timeout"}}
_OPTIONS = {"T_exp", "timeout"}
FAILURE_VALUE = 1e3
"""Value told to optimisers for a run that failed (the FMU crashed, or gave NaN)."""


class ParameterFamily(TomlFileFamily):
    """A family whose x are FMU parameters, scored by tracking or by a fit to measured data."""

    failure_value = FAILURE_VALUE

    def __init__(self, path: str | Path, *, isolated: bool = True, **options: Any):
        from calib.plant import PlantConfig

        self.path = Path(path)
        where = str(self.path)
        check_options(options, _OPTIONS, _OPTIONS, where)
        self.options = dict(options)
        self.isolated = isolated
        data = read_toml(self.path)
        _check_keys(data, _TOP, where)
        objective = data.get("objective", {})
        self.kind = objective.get("kind") if isinstance(objective, dict) else None
        if self.kind not in ("tracking", "fit"):
            raise ConfigError(f"{where} [objective] kind must be 'tracking' or 'fit' here, got {self.kind!r}")
        objective = _check_keys(objective, _OBJECTIVE[self.kind], f"{where} [objective]")
        if "plant" not in data:
            raise ConfigError(f"{where}: no [plant] section")
        self.plant_config = pc = PlantConfig.from_dict(data["plant"], base_dir=self.path.parent, where=f"{where} [plant]")
        if not pc.theta:
            raise ConfigError(f"{where} [plant.theta]: name at least one FMU parameter that varies across the family")
        self.name = str(data.get("name", self.path.stem))
        self.output_names, self.input_names = tuple(pc.outputs), tuple(pc.inputs)
        ny = len(pc.outputs)
        exp = _check_keys(data.get("experiment", {}), _EXPERIMENT[self.kind], f"{where} [experiment]")

        xs = _check_keys(data.get("x", {}), set(data.get("x", {})), f"{where} [x]")
        if not xs:
            raise ConfigError(f"{where} [x]: name the FMU parameters to tune, e.g. Kp = {{ lower = 0.1, upper = 10 }}")
        variables, defaults = [], []
        for name, spec in xs.items():
            w = f"{where} [x] {name}"
            spec = _check_keys(spec, {"lower", "upper", "default", "description"}, w)
            if "lower" not in spec or "upper" not in spec:
                raise ConfigError(f"{w} needs lower and upper")
            lo, hi = _number(spec["lower"], f"{w}.lower"), _number(spec["upper"], f"{w}.upper")
            if not lo < hi:
                raise ConfigError(f"{w}: lower must be below upper, got [{lo:g}, {hi:g}]")
            value = _number(spec.get("default", (lo + hi) / 2), f"{w}.default")
            if not lo <= value <= hi:
                raise ConfigError(f"{w}: default {value:g} is outside its box [{lo:g}, {hi:g}]")
            variables.append(Variable(str(name), lo, hi, description=str(spec.get("description", ""))))
            defaults.append(value)
        clash = {v.name for v in variables} & set(pc.theta_names)
        if clash:
            raise ConfigError(f"{where}: {sorted(clash)} are both in [x] and [plant.theta]")
        self.x_space = Space(tuple(variables))
        self.default_x = np.array(defaults)
        self.theta_space = pc.theta_space()
        self.default_theta = (self.theta_space.lower + self.theta_space.upper) / 2

        self.weights = np.asarray([_number(v, f"{where} [objective] weights") for v in objective.get("weights", [1.0] * ny)])
        if self.weights.shape != (ny,):
            raise ConfigError(f"{where} [objective] weights needs {ny} value(s), got {objective['weights']!r}")
        if self.kind == "tracking":
            ref = _check_keys(data.get("reference", {}), set(pc.outputs), f"{where} [reference]")
            self.profiles = [_profile(ref.get(o, 0.0), f"{where} [reference] {o}") for o in pc.outputs]
            self.effort_names = tuple(_name_list(objective.get("effort", []), f"{where} [objective] effort"))
            self.effort_weight = _number(objective.get("effort_weight", 0.0), f"{where} [objective] effort_weight")
            inputs = _check_keys(objective.get("inputs", {}), set(pc.inputs), f"{where} [objective] inputs")
            self.input_profiles = [_profile(inputs.get(u, 0.0), f"{where} [objective] inputs.{u}") for u in pc.inputs]
            limits = objective.get("y_limits", [math.inf] * ny)
            self.y_limits = np.asarray([float(v) for v in limits]) if isinstance(limits, list) else None
            if self.y_limits is None or self.y_limits.shape != (ny,):
                raise ConfigError(f"{where} [objective] y_limits needs {ny} value(s), got {limits!r}")
            self.stop_penalty = _number(objective.get("stop_penalty", 1e3), f"{where} [objective] stop_penalty")
            T_exp = self.options.get("T_exp", exp.get("T_exp", 10.0))
            self.T_exp = _number(T_exp, f"{where} [experiment] T_exp")
            self.data = None
        else:
            self.effort_names, self.effort_weight, self.input_profiles = (), 0.0, []
            self.data = self._read_data(objective, where)
            self.T_exp = float(self.data["time"][-1] - self.data["time"][0])
        if not self.T_exp > 0:
            raise ConfigError(f"{where} [experiment] T_exp must be positive, got {self.T_exp!r}")
        self.step = self._vet(exp, where)
        self.timeout = timeout_setting(self.options, exp, where)
        self._default_timeout: float | None = None
        self._plant = None
        self._worker = None

    # -- construction checks ---------------------------------------------------------------------

    def _read_data(self, objective: dict, where: str) -> dict[str, np.ndarray]:
        import pandas as pd

        if "data" not in objective or not isinstance(objective["data"], str):
            raise ConfigError(f"{where} [objective] data: the CSV file of measured inputs and outputs")
        csv = Path(objective["data"])
        csv = csv if csv.is_absolute() else self.path.parent / csv
        if not csv.is_file():
            raise ConfigError(f"{where} [objective] data: {str(csv)!r} does not exist")
        try:
            table = pd.read_csv(csv)
        except (ValueError, OSError) as exc:
            raise ConfigError(f"{where} [objective] data: {csv} is not a readable CSV ({exc})") from None
        time_col = str(objective.get("time", "time"))
        need = [time_col, *self.input_names, *self.output_names]
        missing = [c for c in need if c not in table.columns]
        if missing:
            from calib.plant.session import close_matches

            raise ConfigError(f"{where} [objective] data: {csv.name} has no column {missing[0]!r}"
                              f"{close_matches(missing[0], table.columns)}")
        values = table[need].to_numpy(dtype=float)
        if len(values) < 3 or not np.all(np.isfinite(values)):
            raise ConfigError(f"{where} [objective] data: {csv.name} needs 3 or more rows of finite numbers")
        t = values[:, 0]
        if np.any(np.diff(t) <= 0):
            raise ConfigError(f"{where} [objective] data: the times in {time_col!r} must increase")
        nu = len(self.input_names)
        y = values[:, 1 + nu :]
        spread = y.std(axis=0)
        if np.any(spread == 0):
            flat = self.output_names[int(np.flatnonzero(spread == 0)[0])]
            raise ConfigError(f"{where} [objective] data: the measured {flat!r} is constant; it cannot normalise an error")
        return {"time": t, "u": values[:, 1 : 1 + nu], "y": y, "std": spread}

    def _vet(self, exp: dict, where: str) -> float:
        """Names of x and effort against the FMU, the binary loaded once; returns the step."""
        from calib.plant import FMUPlant
        from calib.plant.config import _check_parameter
        from calib.plant.session import check_exchangeable, close_matches

        plant = FMUPlant(self.plant_config.fmu)
        try:
            for role, names in (("[x]", self.x_space.names), ("[objective] effort", self.effort_names)):
                for n in names:
                    if n not in plant.variables:
                        raise FMUError(f"{where} {role}: {n!r} is not a variable of {plant.path.name}"
                                       f"{close_matches(n, plant.variables)}")
                    v = check_exchangeable(f"{where} {role}", n, plant.variables[n])
                    if role == "[x]":
                        _check_parameter(f"{where} [x]", "parameter", v)
            cs = plant.model_description.coSimulation
            fixed = getattr(cs, "fixedInternalStepSize", None) if plant.fmi_version == 3 else None
            if "step" in exp:
                step = _number(exp["step"], f"{where} [experiment] step")
            elif self.data is not None:
                step = float(np.median(np.diff(self.data["time"])))
            else:
                step = float(fixed or plant.step_size)
            if not step > 0:
                raise ConfigError(f"{where} [experiment] step must be positive seconds, got {step!r}")
            if fixed and abs(step / float(fixed) - round(step / float(fixed))) > 1e-6:
                raise ConfigError(f"{where} [experiment] step {step:g} s is not a whole multiple of the FMU's fixed "
                                  f"internal step {float(fixed):g} s")
            return step
        finally:
            plant.close()

    @property
    def fmu_path(self) -> Path:
        return self.plant_config.fmu



    # -- one run ---------------------------------------------------------------------------------

    def _session(self):
        from calib.plant import FMUPlant

        if self._plant is None:
            plant = FMUPlant(self.plant_config.fmu)
            self._plant = (plant, plant.input_refs(list(self.input_names)),
                           plant.output_refs(list(self.output_names) + list(self.effort_names)))
        return self._plant

    def run(self, x: np.ndarray, theta: np.ndarray) -> dict[str, Any]:
        """One open-loop run: time, outputs, inputs, effort variables, and where it stopped."""
        plant, u_refs, y_refs = self._session()
        start = self.plant_config.start_values(theta)
        start.update(zip(self.x_space.names, map(float, x)))
        plant.setup(start)
        h = self.step
        n = max(1, int(math.floor(self.T_exp / h + 1e-9)))
        t = np.arange(n + 1) * h
        if self.data is not None:  # measured inputs, held between samples
            idx = np.clip(np.searchsorted(self.data["time"] - self.data["time"][0], t, side="right") - 1, 0, None)
            u_all = self.data["u"][idx]
        else:
            u_all = np.column_stack([np.interp(t, *np.asarray(p).T) for p in self.input_profiles]) if self.input_names \
                else np.zeros((n + 1, 0))
        ny = len(self.output_names)
        out = np.full((n + 1, ny + len(self.effort_names)), np.nan)
        out[0] = plant.get_real(y_refs)
        ref = None
        if self.kind == "tracking":
            ref = np.column_stack([np.interp(t, *np.asarray(p).T) for p in self.profiles])
        stop, detail = n, ""
        for k in range(n):
            if self.input_names:
                out[k + 1] = plant.exchange(u_refs, u_all[k], h, y_refs)
            else:
                plant.do_step(h)
                out[k + 1] = plant.get_real(y_refs)
            if ref is not None:
                err = np.abs(out[k + 1, :ny] - ref[k + 1])
                over = np.flatnonzero(~(err <= self.y_limits))
                if len(over):
                    i = int(over[0])
                    stop = k + 1
                    detail = (f"|r - {self.output_names[i]}| = {err[i]:.4g} > {self.y_limits[i]:.4g} "
                              f"at t = {t[k + 1]:.3f} s")
                    break
        return {"time": t[: stop + 1], "y": out[: stop + 1, :ny], "effort": out[: stop + 1, ny:],
                "u": u_all[: stop + 1], "ref": None if ref is None else ref[: stop + 1], "stopped": detail}

    def score(self, run: dict[str, Any]) -> Evaluation:
        """The cost of a run (see the module docstring) with its parts in ``info``."""
        y = run["y"]
        if not np.all(np.isfinite(y)):
            return Evaluation(self.failure_value, False, "the FMU's outputs became NaN or infinite", {})
        if self.kind == "fit":
            measured = self.data["y"][np.clip(np.searchsorted(self.data["time"] - self.data["time"][0],
                                                              run["time"] - 1e-12), 0, len(self.data["y"]) - 1)]
            nrmse = np.sqrt(np.mean((y - measured) ** 2, axis=0)) / self.data["std"]
            value = float(np.dot(self.weights, nrmse))
            return Evaluation(value, True, "", {f"nrmse_{n}": float(v) for n, v in zip(self.output_names, nrmse)})
        track = float(np.dot(self.weights, np.mean(np.abs(run["ref"] - y), axis=0)))
        effort = float(self.effort_weight * np.sum(np.mean(run["effort"] ** 2, axis=0))) if self.effort_names else 0.0
        t_stop = float(run["time"][-1])
        stop = self.stop_penalty * max(0.0, self.T_exp - t_stop) / self.T_exp if run["stopped"] else 0.0
        info = {"J_track": track, "J_effort": effort, "J_stop": stop, "stop_time": t_stop,
                "stop_reason": "output_limit" if run["stopped"] else ""}
        return Evaluation(track + effort + stop, True, f"unstable: {run['stopped']}" if run["stopped"] else "", info)

    def _evaluate_here(self, x: np.ndarray, theta: np.ndarray) -> Evaluation:
        try:
            return self.score(self.run(x, theta))
        except SimulationError as exc:
            return Evaluation(self.failure_value, False, f"SimulationError: {exc}", {})

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation:
        """f(x; theta); ``seed`` is unused (the run has no noise)."""
        x = self.x_space.check(np.asarray(x, float), "x")
        theta = self.theta_space.check(np.asarray(theta, float), "theta")
        if not self.isolated:
            return self._evaluate_here(x, theta)
        return self._child().call("_evaluate_here", x, theta, timeout=self.experiment_timeout())

    def experiment(self, x: np.ndarray, theta: np.ndarray, seed: int = 0):
        """One run as an ExperimentResult, for ``calib simulate`` (trajectories, cost, plot)."""
        x = self.x_space.check(np.asarray(x, float), "x")
        theta = self.theta_space.check(np.asarray(theta, float), "theta")
        if self.isolated:
            return self._child().call("_experiment_here", x, theta, timeout=self.experiment_timeout())
        return self._experiment_here(x, theta)

    def _experiment_here(self, x: np.ndarray, theta: np.ndarray):
        from calib.loop import ExperimentResult

        run = self.run(x, theta)
        ev = self.score(run)
        n, nu = len(run["time"]), len(self.input_names)
        if run["ref"] is not None:
            ref = run["ref"]
        else:  # fit: the measurement is what the outputs are held against
            times = self.data["time"] - self.data["time"][0]
            ref = self.data["y"][np.clip(np.searchsorted(times, run["time"] - 1e-12), 0, len(times) - 1)]
        cost = {"J": ev.value, "J_perf": ev.info.get("J_track", ev.value), "J_calc": 0.0,
                "J_stop": ev.info.get("J_stop", 0.0), "stop_reason": "output_limit" if run["stopped"] else "",
                "stop_detail": run["stopped"], "stop_time": float(run["time"][-1]), "objective": self.kind,
                **{k: v for k, v in ev.info.items() if k.startswith("nrmse_") or k == "J_effort"}}
        return ExperimentResult(
            cost=cost, time=run["time"], y=run["y"], y_true=run["y"], ref=ref, u=run["u"].reshape(n, nu),
            d=np.zeros((n, nu)), x_hat=np.zeros((n, 0)), iterations=np.zeros(n, dtype=np.int64),
            compute_time=np.zeros(n), status=["not run"] * n, info={"n_steps": n - 1, "step": self.step},
        )

    def probe(self, seconds: float = 0.5) -> float:
        """Wall seconds per simulated second of the FMU at the default x and theta."""
        import time

        keep = self.T_exp
        self.T_exp = min(keep, seconds)
        try:
            started = time.perf_counter()
            self.run(self.default_x, self.default_theta)
            return (time.perf_counter() - started) / self.T_exp
        finally:
            self.T_exp = keep

    def experiment_timeout(self) -> float:
        if self.timeout is not None:
            return self.timeout
        if self._default_timeout is None:
            rate = self._child().call("probe", timeout=PROBE_TIMEOUT)
            self._default_timeout = default_timeout(self.T_exp, rate)
        return self._default_timeout

    def _child(self):
        from calib.plant.isolated import IsolatedWorker

        if self._worker is None:
            self._worker = IsolatedWorker("calib.problems.toml_objectives:_isolated_family",
                                          (str(self.path), self.options), label=self.plant_config.fmu.name)
        return self._worker

    def warm(self) -> None:
        self._session()

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()


def _isolated_family(path: str, options: dict) -> ParameterFamily:
    return ParameterFamily(path, isolated=False, **options)


def objective_kind(data: dict, where: str) -> str:
    """The ``[objective] kind`` of a parsed TOML file ('mpc' when there is no section)."""
    objective = data.get("objective", {})
    if not isinstance(objective, dict):
        raise ConfigError(f"{where} [objective] must be a table")
    kind = objective.get("kind", "mpc")
    if kind not in KINDS:
        from calib.plant.session import close_matches

        raise ConfigError(f"{where} [objective] kind must be one of {list(KINDS)}, got {kind!r}"
                          f"{close_matches(str(kind), KINDS)}")
    if kind == "mpc" and set(objective) - {"kind"}:
        raise ConfigError(f"{where} [objective]: unknown key(s) {sorted(set(objective) - {'kind'})} for kind 'mpc'")
    return kind


__all__ = ["KINDS", "ParameterFamily", "objective_kind"]
