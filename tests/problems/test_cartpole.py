"""The cart-pole family: spaces, decoding, the plant's CasADi model, evaluations as data."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from calib.errors import ConfigError
from calib.problems import cached_family, resolve_family
from calib.problems.base import CRASH_VALUE, Family
from calib.problems.cartpole import AUTHORS_WARM_START, GOOD_X, THETA_O, CartPoleFamily, decode_x

FAST = dict(T_exp=1.0, c0=5e-5, c_it=3e-8)


def test_spaces_follow_reference_sections_1_and_3():
    fam = CartPoleFamily(**FAST)
    assert isinstance(fam, Family)
    assert fam.x_space.dim == 14 and fam.theta_space.dim == 5
    assert fam.x_space.names[3] == "N_p" and fam.x_space.integer.tolist() == [i == 3 for i in range(14)]
    np.testing.assert_allclose(fam.theta_space.lower, [0.5, 0.2, 0.1, 0.1, 0.3])
    np.testing.assert_allclose(fam.theta_space.upper, [2.5, 1.0, 0.5, 0.5, 1.5])
    np.testing.assert_allclose((fam.theta_space.lower + fam.theta_space.upper) / 2, THETA_O)
    th = fam.sample_theta(50, seed=0)
    assert th.shape == (50, 5) and np.all(fam.theta_space.contains(th))
    assert fam.failure_value == CRASH_VALUE
    assert fam.x_space.contains(GOOD_X)
    # The authors' vector has W_w[1] = 5.55e-17, just below the 1e-16 bound: evaluated as given.
    assert not fam.x_space.contains(AUTHORS_WARM_START) and fam.x_space.contains(AUTHORS_WARM_START, tol=1e-15)


def test_decoding_rounds_floors_and_exponentiates():
    d = decode_x(AUTHORS_WARM_START)
    assert (d.N_p, d.N_u) == (156, round(156 * 0.70308))
    assert d.Ts == 0.034
    assert d.eps_abs == pytest.approx(1e-7) and d.eps_rel == pytest.approx(1e-1)
    x = GOOD_X.copy()
    x[5] = 0.0209999
    assert decode_x(x).Ts == 0.020
    x[5] = 0.020
    assert decode_x(x).Ts == 0.020
    x[3], x[4] = 5.4, 0.3
    assert (decode_x(x).N_p, decode_x(x).N_u) == (5, 2)
    with pytest.raises(ConfigError, match="shape"):
        decode_x(np.zeros(13))


def test_linearisation_of_the_plant_model():
    fam = CartPoleFamily(**FAST)
    design = fam.design(GOOD_X, THETA_O)
    from calib.control.linear import zoh

    # Closed form of the REFERENCE.md equations at theta_o, upright: A[1,2] = -m g / M etc.
    M, m, b, f, L, g = 1.5, 0.6, 0.3, 0.3, 0.9, 9.81
    A = np.array(
        [[0, 1, 0, 0], [0, -b / M, -m * g / M, m * f / M], [0, 0, 0, 1],
         [0, b / (M * L), (M + m) * g / (M * L), -(M + m) * f / (M * L)]]
    )
    B = np.array([[0], [1 / M], [0], [-1 / (M * L)]])
    Ad, Bd = zoh(A, B, 0.02)
    np.testing.assert_allclose(design.Ad, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(design.Bd, Bd, rtol=1e-12, atol=1e-14)


def test_nominal_model_differs_from_true_model():
    theta = np.array([2.5, 1.0, 0.5, 0.5, 1.5])
    true = CartPoleFamily(**FAST).design(GOOD_X, theta)
    nominal = CartPoleFamily(mpc_model="nominal", **FAST).design(GOOD_X, theta)
    same = CartPoleFamily(mpc_model="nominal", **FAST).design(GOOD_X, THETA_O)
    assert not np.allclose(true.Ad, nominal.Ad)
    np.testing.assert_allclose(nominal.Ad, same.Ad)


def test_resolve_spec_and_pickle_roundtrip():
    fam = resolve_family("cartpole", {"T_exp": 1.0, "c0": 5e-5, "c_it": 3e-8, "reference": "validation"})
    again = resolve_family(fam.spec)
    assert again.spec == fam.spec
    ev1 = fam.evaluate(GOOD_X, THETA_O, seed=2)
    clone = pickle.loads(pickle.dumps(fam))
    ev2 = clone.evaluate(GOOD_X, THETA_O, seed=2)
    ev3 = cached_family(fam.spec).evaluate(GOOD_X, THETA_O, seed=2)
    assert ev1.value == ev2.value == ev3.value
    assert ev1.info["osqp_iterations_total"] == ev2.info["osqp_iterations_total"]
    for key in ("J_perf", "J_calc", "J_stop", "stop_time", "solver_failures", "worst_compute_time",
                "osqp_iterations_median"):
        assert key in ev1.info


def test_bad_options_are_one_clear_error():
    with pytest.raises(ConfigError, match="mpc_model"):
        CartPoleFamily(mpc_model="guess")
    with pytest.raises(ConfigError, match="c0 and c_it"):
        CartPoleFamily(c0=1e-5)
    with pytest.raises(ConfigError, match="unknown option"):
        resolve_family("cartpole", {"horizon": 3})
    fam = CartPoleFamily(**FAST)
    with pytest.raises(ConfigError, match="theta has shape"):
        fam.evaluate(GOOD_X, np.array([1.5, 0.6, 0.3]))


# --- profile=authors: what the authors' code ran (tests/data/authors_configs.json) ---------------

AUTHORS = json.loads((Path(__file__).resolve().parents[1] / "data" / "authors_configs.json").read_text())
AUTHORS_BY_ID = {c["id"]: c for c in AUTHORS["configs"]}


def test_authors_decoding_floors_ts_twice_and_swaps_the_tolerances():
    x = np.array(AUTHORS_BY_ID["rand_00"]["x"])
    assert decode_x(x).Ts == 0.030 and decode_x(x, authors=True).Ts == 0.029  # 30.18 ms
    assert decode_x(np.array(AUTHORS_BY_ID["rand_03"]["x"]), authors=True).Ts == 0.022  # 23.5 ms
    assert decode_x(GOOD_X, authors=True).Ts == 0.020
    d, a = decode_x(AUTHORS_WARM_START), decode_x(AUTHORS_WARM_START, authors=True)
    assert (a.eps_abs, a.eps_rel) == (d.eps_rel, d.eps_abs) == pytest.approx((1e-1, 1e-7))


def test_profile_sets_its_parts_and_keeps_the_default_spec():
    default = CartPoleFamily(**FAST)
    assert default.spec["options"] == {"T_exp": 1.0, "timing": "model", "kappa": 1.0, "c0": 5e-5, "c_it": 3e-8,
                                       "mpc_model": "true", "reference": "calibration", "observer_start": "true",
                                       "clock": "wall", "disturbance_std": 0.1}
    fam = CartPoleFamily(profile="authors", T_exp=1.0)
    assert fam.options["disturbance_std"] == 1e-4 and fam.discretisation == "euler"
    assert fam.settings.first_input == "cold_start" and fam.settings.noise_stream == "authors"
    assert fam.osqp.warm_start == "previous" and fam.osqp.check_termination == 25
    assert fam.timing.source == "profile authors"
    assert type(fam.plant(THETA_O)).__name__ == "VodePlant" and fam.options["plant"] is None
    design = fam.design(GOOD_X, THETA_O)
    assert design.mpc.formulation == "pympc" and not design.mpc.accept_inaccurate
    # Forward Euler: Ad = I + A Ts, Bd = B Ts, so no Ts^2 / 2 input term on the position.
    assert design.Ad[0, 1] == 0.020 and design.Bd[0, 0] == 0.0 and design.Bd[1, 0] == pytest.approx(0.020 / 1.5)
    # Overrides win over the profile, and the spec rebuilds the same family.
    mixed = CartPoleFamily(profile="authors", disturbance_std=0.1, discretisation="zoh", T_exp=1.0)
    assert mixed.options["disturbance_std"] == 0.1 and mixed.discretisation == "zoh"
    again = resolve_family(mixed.spec)
    assert again.spec == mixed.spec and again.discretisation == "zoh" and again.settings.noise_stream == "authors"
    on_fmu = resolve_family({"name": "cartpole", "options": {"profile": "authors", "plant": "fmu", "T_exp": 1.0}})
    assert type(on_fmu.plant(THETA_O)).__name__ == "SessionPlant" and on_fmu.spec["options"]["plant"] == "fmu"
    with pytest.raises(ConfigError, match="plant must be 'fmu' or 'vode'"):
        CartPoleFamily(plant="euler")
    with pytest.raises(ConfigError, match="profile"):
        CartPoleFamily(profile="paper")
    with pytest.raises(ConfigError, match="discretisation"):
        CartPoleFamily(discretisation="tustin")


def test_untimed_cold_start_is_not_capped_at_the_deadline():
    # A timing model whose deadline allows 61 iterations: the good configuration's cold start
    # needs about 115, its warm steps 15-45. Capped at 61, the cold start ended unsolved and the
    # first timed step, without a warm start, stopped the experiment at t = 0.
    fam = CartPoleFamily(T_exp=0.5, c0=0.0, c_it=40e-3 / (60 * 364))
    design = fam.design(GOOD_X, THETA_O)
    from calib.control.mpc import MPCController

    cold = MPCController(design.mpc, design.Ad, design.Bd, design.C).step(design.x0_hat, np.zeros(1), np.zeros((60, 2)))
    res = fam.experiment(GOOD_X, THETA_O, 0)
    assert res.info["max_iter"] == 61 and cold.iterations > res.info["max_iter"]
    assert res.cost["stop_reason"] == "" and res.iterations.max() < 61


def test_authors_profile_adapts_rho_at_the_interval_osqp_067_picked():
    # OSQP 0.6.7 picked its adaptive-rho interval from measured time: 25 on pyMPC's QP. rand_06
    # is where it shows first: over 5 s their loop gives J 1.616 at interval 25 and 1.135 at a
    # fixed 100 (the profile's interval before), and over 40 s 0.583 (recorded: 0.579) and 0.080.
    short = {run["adaptive_rho_interval"]: run for run in AUTHORS["short_runs"]["runs"] if run["id"] == "rand_06"}
    fam = CartPoleFamily(profile="authors", T_exp=short[25]["T_exp"])
    assert fam.osqp.adaptive_rho_interval == 25
    res = fam.experiment(np.array(AUTHORS_BY_ID["rand_06"]["x"]), np.array(AUTHORS["theta"]), AUTHORS["seed"])
    assert res.cost["stop_reason"] == "", res.cost["stop_detail"]
    J = math.log(res.cost["J_perf"])
    assert abs(J - short[25]["J"]) <= 0.15 < abs(J - short[100]["J"])


@pytest.mark.slow
@pytest.mark.parametrize("config", ["rand_00", "rand_06", "rand_09", "rand_10", "rand_12", "good_Np60_Ts20", "warm"])
def test_authors_profile_reproduces_their_outcome(config):
    """Full 40 s experiments: their stop (reason and time) or, where none, their J within 0.3.

    One configuration per cause found (bench/authors_fidelity.py runs all 22): rand_00 kept its
    cart only with pyMPC's QP; rand_06 gets their J only at OSQP 0.6.7's adaptive-rho interval
    (0.50 against 0.579; 0.06 at 100); rand_09 loses the pole at 0.69 s in both; rand_10's QP is
    'solved inaccurate' at 17.29 s only on their integrator's trajectory (the vode plant; on the
    FMU's the hardest step takes 2950 iterations, not the cap of 4000); the rest run to the end.
    """
    ref = AUTHORS_BY_ID[config]
    fam = CartPoleFamily(profile="authors")
    res = fam.experiment(np.array(ref["x"]), np.array(AUTHORS["theta"]), AUTHORS["seed"])
    c = res.cost
    if ref["stop"] is None:
        assert c["stop_reason"] == "", c["stop_detail"]
        # Their J leaves out J_calc (it came from their wall clock).
        assert abs(math.log(c["J_perf"]) - ref["J"]) <= 0.3
    else:
        assert c["stop_reason"] == ref["stop"]
        assert abs(c["stop_time"] - ref["stop_time"]) <= 0.1


def test_authors_noise_stream_is_their_draw_order():
    # Their code: np.random.seed(seed); randn(40 s / 1 ms + 3999) for the disturbance, then at each
    # sample one randn() for p and one for psi (pendulum_MPC_sim.py).
    from calib.loop import ExperimentSettings, Noise

    settings = ExperimentSettings(T_exp=40.0, noise_stream="authors")
    noise = Noise(3, 50, 0.02, settings)
    np.random.seed(3)
    np.random.randn(39999 + 3999)
    expected = [[0.02 * np.random.randn(), 0.01 * np.random.randn()] for _ in range(50)]
    np.testing.assert_array_equal(noise.v, expected)
    with pytest.raises(ConfigError, match="noise_stream"):
        ExperimentSettings(noise_stream="numpy")
