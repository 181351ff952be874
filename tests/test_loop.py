"""The closed loop on the real cart-pole FMU: golden trajectory, reproducibility, every stop reason."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.control.timing import TimingModel
from calib.loop import STOP_REASONS, ExperimentSettings, run_experiment
from calib.problems.base import CRASH_VALUE
from calib.problems.cartpole import GOOD_X, THETA_O, CartPoleFamily

GOLDEN = Path(__file__).parent / "data" / "cartpole_golden.csv"
GOLDEN_TOL = 1e-6
"""Tolerance on p, psi and u against the stored trajectory (OSQP and the FMU are deterministic;
the margin covers a different libm or compiler on another machine)."""
TIMING = dict(c0=5e-5, c_it=3e-8)
"""Fixed timing constants: J is then bit-reproducible and independent of this machine."""


@pytest.fixture(scope="module")
def family():
    return CartPoleFamily(T_exp=3.0, **TIMING)


def _design(family, x=GOOD_X, theta=THETA_O, **mpc_changes):
    design = family.design(np.asarray(x, float), np.asarray(theta, float))
    if mpc_changes:
        from dataclasses import replace

        design = replace(design, mpc=replace(design.mpc, **mpc_changes))
    return design


def test_golden_closed_loop(family):
    res = family.experiment(GOOD_X, THETA_O, seed=0)
    table = pd.DataFrame({k: v for k, v in res.columns(("p", "psi"), ("u",)).items() if k in ("t", "p", "psi", "u", "osqp_iterations")})
    if os.environ.get("CALIB_REGEN_GOLDEN") == "1":  # regenerate: CALIB_REGEN_GOLDEN=1 pytest tests/test_loop.py
        table.to_csv(GOLDEN, index=False, float_format="%.17g")
    golden = pd.read_csv(GOLDEN)
    assert len(table) == len(golden) == 150
    for col in ("t", "p", "psi", "u"):
        np.testing.assert_allclose(table[col].to_numpy(), golden[col].to_numpy(), atol=GOLDEN_TOL, rtol=0, err_msg=col)
    np.testing.assert_array_equal(table["osqp_iterations"].to_numpy(), golden["osqp_iterations"].to_numpy())
    # The loop balances the pole: it starts at 10 degrees and is near upright after 3 s.
    assert abs(res.y_true[0, 1] - math.radians(10)) < 1e-12
    assert abs(res.y_true[-1, 1]) < math.radians(3)
    assert res.cost["stop_reason"] == ""


def test_same_seed_same_cost_and_iterations(family):
    a = family.experiment(GOOD_X, THETA_O, seed=3)
    b = family.experiment(GOOD_X, THETA_O, seed=3)
    c = family.experiment(GOOD_X, THETA_O, seed=4)
    assert a.J == b.J
    np.testing.assert_array_equal(a.iterations, b.iterations)
    np.testing.assert_array_equal(a.y, b.y)
    assert a.J != c.J


def test_cost_is_the_formula_of_section_4(family):
    res = family.experiment(GOOD_X, THETA_O, seed=1)
    c = res.cost
    j_perf = 10 * np.mean(np.abs(res.ref[:, 0] - res.y[:, 0])) + 30 * np.mean(np.abs(res.y[:, 1]))
    assert c["J_perf"] == pytest.approx(j_perf, rel=1e-12)
    worst = max(TIMING["c0"] + TIMING["c_it"] * res.info["n_var"] * it for it in res.iterations)
    assert c["worst_compute_time"] == pytest.approx(worst, rel=1e-12)
    assert c["J_calc"] == 0.0 and c["J_stop"] == 0.0
    assert c["J"] == pytest.approx(math.log(j_perf), rel=1e-12)


def test_stop_output_limit(family):
    # A 5 ms horizon at 1 ms cannot hold the pole: it falls past 30 degrees.
    x = GOOD_X.copy()
    x[3], x[5] = 5, 0.001
    ev = family.evaluate(x, THETA_O, seed=0)
    assert ev.ok and ev.reason.startswith("output_limit")
    t_stop = ev.info["stop_time"]
    assert 0 < t_stop < 3.0
    assert ev.info["J_stop"] == pytest.approx(1e3 * (3.0 - t_stop) / 3.0)
    assert ev.value > math.log(1 + ev.info["J_stop"])


def test_stop_compute_time_and_iteration_cap(family):
    # On a target 1000x slower every step overruns 2 Ts; OSQP is capped at the count that does.
    slow = TimingModel(kappa=1000.0, **TIMING)
    design = _design(family)
    res = run_experiment(family.plant(THETA_O), design, family.reference(), family.settings, slow, seed=0)
    assert res.cost["stop_reason"] == "compute_time"
    assert res.cost["stop_time"] == 0.0
    assert res.info["max_iter"] == slow.max_iterations(res.info["n_var"], 2 * design.mpc.Ts)
    assert res.iterations[0] <= res.info["max_iter"]
    assert res.cost["J_calc"] > 0


def test_stop_qp_not_solved(family):
    design = _design(family, max_iter=2)
    res = run_experiment(family.plant(THETA_O), design, family.reference(), family.settings, TimingModel(**TIMING), 0)
    assert res.cost["stop_reason"] == "qp_failed"
    assert "maximum iterations" in res.cost["stop_detail"]
    assert res.cost["solver_failures"] == 1


def test_stop_observer_design_failure(family):
    # A model whose outputs see none of its states: no Kalman gain stabilises it on any library
    # release, so the experiment stops at t = 0 on the first measurement.
    design = _design(family)
    from dataclasses import replace

    blind = replace(design, C=np.zeros_like(design.C))
    res = run_experiment(family.plant(THETA_O), blind, family.reference(), family.settings, TimingModel(**TIMING), 0)
    assert res.cost["stop_reason"] == "observer_failed"
    assert res.cost["stop_time"] == 0.0 and res.cost["J_stop"] == 1000.0
    assert res.J == pytest.approx(math.log(res.cost["J_perf"]) + math.log(1001.0))
    assert len(res.time) == 1 and np.isnan(res.x_hat).all()


def test_crash_costs_20_73_and_is_a_failure(family):
    # A zero pole length divides by zero inside the FMU: the run is a crash, recorded, not raised.
    plant = family.plant(THETA_O)
    plant.configure({**plant.start_values, "L": 0.0})
    res = run_experiment(plant, _design(family), family.reference(), family.settings, TimingModel(**TIMING), 0)
    assert res.cost["stop_reason"] == "crashed"
    assert res.J == CRASH_VALUE == pytest.approx(20.73, abs=5e-3)
    from calib.problems.cartpole import evaluation_from

    ev = evaluation_from(res)
    assert not ev.ok and ev.value == CRASH_VALUE and ev.reason.startswith("crashed")
    # The session is usable again for the next run.
    assert family.evaluate(GOOD_X, THETA_O, 0).ok


def test_every_stop_reason_is_covered():
    assert set(STOP_REASONS) == {"output_limit", "qp_failed", "observer_failed", "compute_time", "crashed"}


def test_measured_timing_runs(family):
    fam = CartPoleFamily(T_exp=0.5, timing="measured")
    res = fam.experiment(GOOD_X, THETA_O, seed=0)
    assert np.all(res.compute_time[res.iterations > 0] > 0)
    assert res.cost["worst_compute_time"] == pytest.approx(res.compute_time.max())


def test_noise_statistics_and_seed_streams():
    from calib.loop import Noise

    s = ExperimentSettings()
    n = Noise(0, 40000, 0.02, s)
    assert n.v[:, 0].std() == pytest.approx(0.02, rel=0.03)
    assert n.v[:, 1].std() == pytest.approx(0.01, rel=0.03)
    # Band-limited at 5 rad/s: consecutive 20 ms samples are strongly correlated.
    d = n.d[:, 0]
    assert d.std() == pytest.approx(0.1, rel=0.15)
    assert np.corrcoef(d[:-1], d[1:])[0, 1] > 0.9
    assert not np.array_equal(Noise(1, 100, 0.02, s).v, n.v[:100])
