"""The plant integrated as the authors' code did (calib.plant.vode): the FMU's equations under
scipy's vode, which applies a new input late; and the Python translation of CasADi functions it
calls tens of thousands of times per experiment."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from calib.errors import SimulationError
from calib.loop import SessionPlant
from calib.plant import FMUPlant
from calib.plant.vode import VodePlant, python_function
from calib.toolchain.casadi_model import load_casadi_model

FMUS = Path(__file__).resolve().parents[2] / "fmus"

THETA_O = {"M": 1.5, "m": 0.6, "b": 0.3, "f_psi": 0.3, "L": 0.9}
START = {**THETA_O, "p0": 0.0, "v0": 0.0, "psi0": math.radians(10.0), "w0": 0.0}


@pytest.mark.parametrize("name", ["CartPole", "DCMotor", "MassSpringDamper", "PIMotor"])
def test_the_python_translation_computes_what_casadi_computes(name):
    model = load_casadi_model(FMUS / f"{name}.casadi")
    fast = python_function(model.ode)
    assert fast is not None
    rng = np.random.default_rng(0)
    nx, nu, npar = (model.ode.size1_in(k) for k in range(3))
    for _ in range(50):
        x, u, p = rng.normal(size=nx), rng.normal(size=nu), np.abs(rng.normal(size=npar)) + 0.5
        # The same operations in the same order: equal to the last bit.
        np.testing.assert_array_equal(fast(x, u, p)[0], np.asarray(model.ode(x, u, p), dtype=float).ravel())


def test_a_function_with_an_operation_it_does_not_know_is_left_to_casadi():
    x = ca.SX.sym("x", 2)
    assert python_function(ca.Function("f", [x], [ca.erf(x[0]) + x[1]])) is None
    both = python_function(ca.Function("g", [x], [ca.atan2(x[0], x[1]), ca.fmax(x[0], 0.5) * 2 - 1 / x[1]]))
    assert both([0.3, -0.7]) == ([math.atan2(0.3, -0.7)], [max(0.3, 0.5) * 2 - 1 / -0.7])
    # A piecewise right-hand side (friction that switches with the sign of the velocity).
    branch = ca.Function("h", [x], [ca.if_else(x[0] > x[1], x[0] ** 2, -x[1]) + (x[0] <= 0.1)])
    fast = python_function(branch)
    for point in ([0.3, -0.7], [-0.3, 0.7], [0.1, 0.1]):
        assert fast(point)[0] == np.asarray(branch(point), dtype=float).ravel().tolist()


def _fmu_run(inputs, dt):
    plant = SessionPlant(FMUPlant(FMUS / "CartPole.fmu"), inputs=["F"], outputs=["p", "v"])
    plant.configure({**START, "rk4_step": 1e-3})
    plant.reset()
    return np.array([plant.step(np.array([u]), dt) for u in inputs])


def _vode_run(inputs, dt):
    model = load_casadi_model(FMUS / "CartPole.casadi")
    plant = VodePlant(model, outputs=["p", "v"])
    plant.configure(model.parameter_vector(START))
    assert plant.reset().tolist() == [0.0, 0.0]
    return np.array([plant.step(np.array([u]), dt) for u in inputs])


def test_under_a_held_input_the_vode_plant_follows_the_fmu():
    fmu, vode = _fmu_run([3.0] * 4, 0.05), _vode_run([3.0] * 4, 0.05)
    np.testing.assert_allclose(vode, fmu, atol=2e-5)


def test_the_vode_plant_takes_a_new_input_late_as_the_authors_loop_did():
    # Their first two inputs at theta_o (rand_10, Ts = 43 ms): the input rises by 1.49 N at 43 ms.
    inputs, dt = [3.2984, 4.7918], 0.043
    fmu, vode = _fmu_run(inputs, dt), _vode_run(inputs, dt)
    assert abs(vode[0, 1] - fmu[0, 1]) < 1e-4  # one input from t = 0: no lag yet
    lag_velocity = fmu[1, 1] - vode[1, 1]
    # The velocity the step should have added over the lag: dv = dF / (M + m sin^2 psi) per s.
    lag_seconds = lag_velocity / ((inputs[1] - inputs[0]) / (1.5 + 0.6 * math.sin(START["psi0"]) ** 2))
    assert 0.005 < lag_seconds < 0.02, lag_seconds


def test_an_output_that_is_not_a_state_is_refused():
    with pytest.raises(SimulationError, match="no state 'psi_dot'"):
        VodePlant(load_casadi_model(FMUS / "CartPole.casadi"), outputs=["p", "psi_dot"])
