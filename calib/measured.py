"""The cost J of a closed-loop run measured outside calib, with the family's own cost.

A measured trajectory (one row per controller sample) is scored by the closed loop's own
:class:`calib.loop.CostMeter` and turned into an Evaluation by the closed-loop families' rule,
so a run on a real machine and the same run simulated by calib get the same J.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from calib.errors import ConfigError
from calib.problems.base import BaseFamily, Evaluation


def read_trajectory(path: str | Path) -> pd.DataFrame:
    """A measured trajectory (CSV or Parquet), floats read back exactly as they were written."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".parquet":
            return pd.read_parquet(path)
        # pandas 3 reads floats back exactly by default (and deprecates the option); pandas 2 needs it.
        exact = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
        return pd.read_csv(path, **exact)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"trajectory file {path} cannot be read: {exc}") from None


def closed_loop(family) -> tuple[Any, tuple[str, ...]]:
    """The experiment settings and output names of a closed-loop family; refused for others."""
    exp = getattr(family, "settings", None)
    outputs = getattr(family, "output_names", None)
    if not outputs or exp is None or not hasattr(exp, "T_exp"):
        raise ConfigError(f"problem {getattr(family, 'name', '?')!r} has no closed-loop cost to score a trajectory "
                          "with; tell the cost with --cost J")
    return exp, tuple(outputs)


def trajectory_evaluation(family, table: pd.DataFrame, where: str = "the trajectory",
                          x: np.ndarray | None = None) -> Evaluation:
    """J of a measured closed-loop run, with the family's own cost (:class:`calib.loop.CostMeter`).

    The table has one row per controller sample: ``t`` (s), each output and its ``<name>_ref``,
    and optionally ``compute_time`` (s per step; without it J_calc is 0), ``osqp_iterations``,
    ``qp_status`` and ``ok`` (False on any row: the plant crashed). The sample time is the one
    the family declares for ``x`` (checked against the step of ``t``), else the step of ``t``. A
    run that ends before T_exp was stopped at its last sample, exactly as the closed loop scores
    its own stops.
    """
    from types import SimpleNamespace

    from calib.loop import CostMeter
    from calib.problems.cartpole import evaluation_from

    exp, outputs = closed_loop(family)
    needed = ["t", *outputs, *(f"{o}_ref" for o in outputs)]
    missing = [c for c in needed if c not in table.columns]
    if missing:
        raise ConfigError(f"{where} has no column(s) {', '.join(missing)}; a trajectory needs {', '.join(needed)}")
    if table.empty:
        raise ConfigError(f"{where} holds no samples")
    t = table["t"].to_numpy(dtype=float)
    y = table[list(outputs)].to_numpy(dtype=float)
    r = table[[f"{o}_ref" for o in outputs]].to_numpy(dtype=float)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y)) and np.all(np.isfinite(r))):
        raise ConfigError(f"{where} has missing or non-finite values in {', '.join(needed)}; "
                          "cut the file at the last good sample, or tell --failed")
    if np.any(np.diff(t) <= 0):
        raise ConfigError(f"{where}: t must increase from row to row")
    t = t - t[0]
    # Rounded to the ns: a real logger's timestamps jitter, a simulated one is k Ts exactly.
    step = round(float(np.median(np.diff(t))), 9) if len(t) > 1 else None
    Ts = family.sample_time(x) if x is not None and isinstance(family, BaseFamily) else None
    if Ts is None:
        if step is None:
            raise ConfigError(f"{where} holds one sample, too few to tell the sample time; tell --cost J or --failed")
        Ts = step
    elif step is not None and abs(step - Ts) > 0.01 * Ts:
        raise ConfigError(f"{where} has a time step of {step:g} s, but the asked settings have Ts = {Ts:g} s; "
                          "tell the trajectory of the asked settings")
    has_compute = "compute_time" in table.columns
    compute = table["compute_time"].to_numpy(dtype=float) if has_compute else np.zeros(len(t))
    meter = CostMeter(exp, Ts)
    meter.record(y, r, compute)
    n_steps = int(math.floor(exp.T_exp / Ts + 1e-9))
    crashed = "ok" in table.columns and not table["ok"].astype(bool).all()
    t_end = float(t[-1])
    if crashed:
        meter.stop(t_end, "crashed", f"the trajectory marks the plant as crashed at t = {t_end:.3f} s")
    elif len(t) < n_steps:
        reason, detail = _stop_of(table, y[-1], compute[-1], exp, Ts, t_end)
        # A stop the loop itself could make carries its reason; an emergency stop or an aborted
        # run is scored the same way (J_stop from its time) under its own name.
        meter.stop_time, meter.stop_reason, meter.stop_detail = t_end, reason, detail
    cost = meter.breakdown()
    status = table["qp_status"].astype(str).tolist() if "qp_status" in table.columns else []
    it = table["osqp_iterations"].to_numpy(dtype=float) if "osqp_iterations" in table.columns else np.zeros(0)
    cost.update(solver_failures=int(sum(s not in ("solved", "not run") for s in status)),
                osqp_iterations_median=float(np.median(it)) if len(it) else 0.0,
                osqp_iterations_max=int(it.max()) if len(it) else 0,
                osqp_iterations_total=int(it.sum()) if len(it) else 0)
    ev = evaluation_from(SimpleNamespace(cost=cost, info={}))
    info = dict(ev.info)
    info["compute_times"] = bool(has_compute)
    return Evaluation(ev.value, ev.ok, ev.reason, info)


def _stop_of(table: pd.DataFrame, y_last: np.ndarray, compute_last: float, exp, Ts: float, t: float) -> tuple[str, str]:
    for i, (value, limit) in enumerate(zip(y_last, exp.y_limits)):
        if abs(value) > limit:
            return "output_limit", f"|y[{i}]| = {abs(value):.4g} > {limit:.4g} at t = {t:.3f} s"
    limit = exp.compute_limit * Ts
    if compute_last > limit:
        return "compute_time", f"step took {compute_last * 1e3:.3g} ms > {limit * 1e3:.3g} ms at t = {t:.3f} s"
    if "qp_status" in table.columns and str(table["qp_status"].iloc[-1]) not in ("solved", "not run"):
        return "qp_failed", f"OSQP status {str(table['qp_status'].iloc[-1])!r} at t = {t:.3f} s"
    return "stopped", f"the run ends at t = {t:.3f} s, before T_exp = {exp.T_exp:g} s (emergency stop or aborted run)"


__all__ = ["closed_loop", "read_trajectory", "trajectory_evaluation"]
