import numpy as np
import pytest

from calib.errors import ConfigError
from calib.problems import parse_options, resolve_family
from calib.problems.curved import F_STAR, CurvedFamily
from calib.problems.rosenbrock import RosenbrockFamily


def test_rosenbrock_matches_formula_by_hand():
    theta = np.array([100.0, 2.0, 1.0, 3.0])  # n = 3: A, B, s1, s2
    x = np.array([0.5, -1.0, 2.0])
    expected = 100 * (-1.0 - 0.25) ** 2 + 2 * (1.0 - 0.5) ** 2 + 100 * (2.0 - 1.0) ** 2 + 2 * (3.0 + 1.0) ** 2
    fam = RosenbrockFamily(3)
    assert fam.evaluate(x, theta).value == pytest.approx(expected)
    assert fam.vectorised and fam.values(np.stack([x, x]), theta) == pytest.approx([expected, expected])


def test_rosenbrock_spaces_follow_reference():
    fam = RosenbrockFamily()
    assert fam.x_space.dim == 20 and fam.theta_space.dim == 21
    np.testing.assert_array_equal(fam.x_space.lower, -2.5)
    assert fam.theta_space.variables[0].lower == 10 and fam.theta_space.variables[0].upper == 1000
    th = fam.sample_theta(200, seed=1)
    assert fam.theta_space.contains(th).all()
    np.testing.assert_array_equal(th, fam.sample_theta(200, seed=1))
    assert not np.array_equal(th, fam.sample_theta(200, seed=2))


def test_nan_objective_is_a_recorded_failure():
    fam = RosenbrockFamily(3)
    ev = fam.guard(float("nan"))
    assert not ev.ok and "nan" in ev.reason and ev.value == fam.failure_value


def test_wrong_shape_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"shape \(4,\), expected \(\.\.\., 3\)"):
        RosenbrockFamily(3).evaluate(np.zeros(4), np.ones(4))


def test_resolver_builtin_options_and_errors():
    fam = resolve_family("rosenbrock", parse_options(["n=5"]))
    assert fam.x_space.dim == 5 and fam.spec == {"name": "rosenbrock", "options": {"n": 5}}
    assert resolve_family(fam.spec).x_space.dim == 5
    with pytest.raises(ConfigError, match="unknown option"):
        resolve_family("rosenbrock", {"dim": 3})
    with pytest.raises(ConfigError, match="unknown problem"):
        resolve_family("rosenbrok")
    with pytest.raises(ConfigError, match="cannot import"):
        resolve_family("no_such_pkg.mod:factory")
    user = resolve_family("calib.problems.rosenbrock:RosenbrockFamily", {"n": 4})
    assert user.x_space.dim == 4


def test_curved_minimum_is_on_the_manifold():
    fam = CurvedFamily()
    theta = fam.sample_theta(5, seed=3)
    for th in theta:
        xs = fam.optimum(th)
        assert fam.evaluate(xs, th).value == pytest.approx(F_STAR)
        rng = np.random.default_rng(0)
        nearby = np.clip(xs + rng.normal(scale=0.05, size=(50, fam.n)), 0, 1)
        assert np.all(fam.values(nearby, th) > F_STAR)


def test_curved_optima_are_not_in_a_linear_subspace():
    fam = CurvedFamily(n=20, d=3)
    X = fam.optimum(fam.sample_theta(2000, seed=0))
    s = np.linalg.svd(X - X.mean(0), compute_uv=False)
    explained = np.sum(s[:3] ** 2) / np.sum(s**2)
    assert explained < 0.8  # Rosenbrock optima: about 0.97 with three components
