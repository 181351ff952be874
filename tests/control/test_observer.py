import numpy as np
import pytest

from calib.control.linear import zoh
from calib.control.observer import KalmanPredictor, ObserverDesignError, check_stabilising, kalman_predictor_gain


def test_gain_stabilises_and_matches_riccati(cartpole_linear):
    A, B, C = cartpole_linear
    Ad, Bd = zoh(A, B, 0.02)
    W_w, W_v = np.diag([0.1, 0.4, 0.1, 0.4]), np.diag([0.5, 0.5])
    L = kalman_predictor_gain(Ad, C, W_w, W_v)
    assert np.max(np.abs(np.linalg.eigvals(Ad - L @ C))) < 1
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(Ad.T, C.T, W_w, W_v)
    np.testing.assert_allclose(L, Ad @ P @ C.T @ np.linalg.inv(C @ P @ C.T + W_v), rtol=1e-6)


def test_predictor_converges_on_the_noise_free_model(cartpole_linear):
    A, B, C = cartpole_linear
    Ad, Bd = zoh(A, B, 0.02)
    L = kalman_predictor_gain(Ad, C, np.eye(4) * 0.1, np.eye(2) * 0.5)
    obs = KalmanPredictor(Ad, Bd, C, L)
    x = np.array([0.1, 0.0, 0.05, 0.0])
    u = np.zeros(1)
    for _ in range(400):
        obs.step(C @ x, u)
        x = Ad @ x + Bd @ u
    np.testing.assert_allclose(obs.x_hat, x, atol=1e-8)


def test_undetectable_pair_is_an_error():
    # An unstable mode that no output sees: no gain can stabilise the error, on any version of
    # python-control or scipy. The design either fails or returns rho >= 1; both are this error.
    Ad = np.diag([1.5, 0.5])
    C = np.array([[0.0, 1.0]])
    with pytest.raises(ObserverDesignError):
        kalman_predictor_gain(Ad, C, np.eye(2), np.eye(1))


def test_a_non_stabilising_gain_is_refused_by_spectral_radius():
    Ad = np.diag([1.5, 0.5])
    C = np.array([[1.0, 1.0]])
    with pytest.raises(ObserverDesignError, match="spectral radius 1.5 >= 1"):
        check_stabilising(Ad, C, np.zeros((2, 1)))
    L = np.array([[1.2], [0.0]])
    np.testing.assert_array_equal(check_stabilising(Ad, C, L), L)


@pytest.mark.parametrize("Ts", [0.002, 0.01, 0.05])
@pytest.mark.parametrize("w_v", [4.94967238e-12, 3.7792242e-09, 1e-16])
def test_tiny_variances_give_a_stabilising_gain_or_an_error(cartpole_linear, Ts, w_v):
    # At variances near 1e-16 the Riccati solution is at the edge of what floating point
    # resolves; which designs fail differs between library releases (control 0.10.1 returned an
    # unstable gain for some, 0.10.2 a stable one). What calib promises holds on every release:
    # a gain it returns stabilises the error dynamics, otherwise the design is an error.
    A, B, C = cartpole_linear
    Ad, _ = zoh(A, B, Ts)
    try:
        L = kalman_predictor_gain(Ad, C, np.diag([1e-16] * 4), np.diag([w_v, 1e-16]))
    except ObserverDesignError:
        return
    assert np.max(np.abs(np.linalg.eigvals(Ad - L @ C))) < 1
