"""User families from TOML: the cart-pole written as one reproduces the built-in family exactly;
an FMU without a CasADi model is linearised numerically from the FMU itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.errors import ConfigError
from calib.problems import resolve_family
from calib.problems.cartpole import GOOD_X, THETA_O, CartPoleFamily
from calib.problems.toml_family import family_from_toml

DATA = Path(__file__).parents[1] / "data"
TIMING = {"c0": 5e-5, "c_it": 3e-8}


def test_cartpole_as_toml_matches_the_builtin_family():
    fam = resolve_family(str(DATA / "cartpole_family.toml"), {"T_exp": 2.0, **TIMING})
    builtin = CartPoleFamily(T_exp=2.0, **TIMING)
    assert fam.x_space.dim == 14 and fam.x_space.names[1] == "q_y_p"
    np.testing.assert_array_equal(fam.default_x, GOOD_X)
    np.testing.assert_array_equal(fam.theta_space.lower, builtin.theta_space.lower)
    a, b = fam.evaluate(GOOD_X, THETA_O, seed=1), builtin.evaluate(GOOD_X, THETA_O, seed=1)
    assert a.value == b.value and a.info["osqp_iterations_total"] == b.info["osqp_iterations_total"]


def test_numerical_linearisation_of_the_fmu_matches_casadi():
    casadi = family_from_toml(DATA / "cartpole_family.toml", **TIMING)
    theta = np.array([2.0, 0.4, 0.2, 0.4, 1.2])
    Ad, Bd, C, y_op = casadi.linear_model(theta, 0.02)
    casadi.linearisation = "fmu"  # same file, the FMU's own flow map instead of the CasADi model
    Ad_n, Bd_n, C_n, y_op_n = casadi.linear_model(theta, 0.02)
    # RK4 at 1 ms against the exact ZOH of the Jacobian: agreement to ~1e-10.
    np.testing.assert_allclose(Ad_n, Ad, atol=1e-8)
    np.testing.assert_allclose(Bd_n, Bd, atol=1e-8)
    np.testing.assert_allclose(C_n, C, atol=1e-8)
    np.testing.assert_allclose(y_op_n, 0.0, atol=1e-12)


def test_dc_motor_speed_family_tracks_its_reference():
    fam = family_from_toml(DATA / "dcmotor_speed.toml", **TIMING)
    assert fam.linearisation == "fmu" and fam.x_space.names[-1] == "W_v_omega"
    res = fam.experiment(fam.default_x, fam.default_theta, seed=0)
    assert res.cost["stop_reason"] == ""
    late = res.time > 1.0
    err = np.abs(res.y_true[late, 0] - 1.0)
    assert err.max() < 0.15 and err[-10:].max() < 0.02  # settles on 1 rad/s after the ramp
    ev = fam.evaluate(fam.default_x, fam.default_theta, seed=0)
    assert ev.ok and ev.value == res.J


def test_bad_toml_is_one_clear_error(tmp_path):
    text = (DATA / "dcmotor_speed.toml").read_text().replace("../../fmus", str(DATA.parents[1] / "fmus"))
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[controller]", "[controller]\nu_maxx = [1.0]"))
    with pytest.raises(ConfigError, match="u_maxx"):
        family_from_toml(bad)
    bad.write_text(text.replace('u_max = [24.0]', 'u_max = [24.0, 1.0]'))
    with pytest.raises(ConfigError, match="u_max needs 1 value"):
        family_from_toml(bad)
    bad.write_text(text.replace('state_starts = ["i0", "omega0"]', 'state_starts = ["i0"]'))
    with pytest.raises(ConfigError, match="state_starts"):
        family_from_toml(bad)
    with pytest.raises(ConfigError, match="unknown option"):
        family_from_toml(DATA / "dcmotor_speed.toml", horizon=3)


def test_the_readme_example_is_a_working_family(tmp_path):
    # Every key the README's "Your own FMU" section shows, as one file that builds and runs.
    readme = (Path(__file__).parents[2] / "README.md").read_text()
    start = readme.index('```toml\nname = "dcmotor-speed"') + len("```toml\n")
    text = readme[start : readme.index("```", start)]
    path = tmp_path / "readme.toml"
    path.write_text(text.replace('"fmus/DCMotor.fmu"', f'"{DATA.parents[1] / "fmus" / "DCMotor.fmu"}"'))
    fam = family_from_toml(path, **TIMING)
    assert fam.internal_step == 0.001 and fam.timeout == 60.0 and dict(fam.plant_config.parameters) == {"La": 0.5}
    assert fam.evaluate(fam.default_x, fam.default_theta).ok
