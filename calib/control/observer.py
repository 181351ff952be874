"""Steady-state Kalman predictor on the discretised linear model."""

from __future__ import annotations

import warnings

import numpy as np

from calib.errors import CalibError


class ObserverDesignError(CalibError, RuntimeError):
    """The Kalman design failed or gave a gain that does not stabilise the estimation error."""


def kalman_predictor_gain(Ad: np.ndarray, Cd: np.ndarray, W_w: np.ndarray, W_v: np.ndarray) -> np.ndarray:
    """Predictor gain L of x[k+1] = A x[k] + B u[k] + L (y[k] - C x[k]) from the discrete Riccati equation.

    At variances near 1e-16 some releases of ``control.dlqe`` return a gain with rho(A - L C) >= 1
    without raising, so every gain is checked here and such a design is an error.
    """
    import control

    W_w = np.atleast_2d(W_w)
    W_v = np.atleast_2d(W_v)
    nx = Ad.shape[0]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            L, _, _ = control.dlqe(Ad, np.eye(nx), Cd, W_w, W_v)
    except Exception as exc:  # python-control raises ValueError/LinAlgError/ControlArgument
        raise ObserverDesignError(f"Kalman design failed: {type(exc).__name__}: {exc}") from exc
    return check_stabilising(Ad, Cd, np.asarray(L, dtype=float))


def check_stabilising(Ad: np.ndarray, Cd: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Return ``L`` if rho(A - L C) < 1; otherwise the design is an :class:`ObserverDesignError`."""
    if not np.all(np.isfinite(L)):
        raise ObserverDesignError("Kalman design returned a non-finite gain")
    rho = float(np.max(np.abs(np.linalg.eigvals(Ad - L @ Cd))))
    if not rho < 1.0:
        raise ObserverDesignError(f"Kalman gain does not stabilise the error dynamics: spectral radius {rho:.6g} >= 1")
    return L


class KalmanPredictor:
    """x_hat[k+1|k] = A x_hat[k|k-1] + B u[k] + L (y[k] - C x_hat[k|k-1])."""

    def __init__(self, Ad: np.ndarray, Bd: np.ndarray, Cd: np.ndarray, L: np.ndarray, x0: np.ndarray | None = None):
        self.A, self.B, self.C, self.L = Ad, Bd, Cd, L
        # [F B L] against the stacked [x; u; y]: one step is one mat-vec (this runs every sample).
        self._M = np.hstack([Ad - L @ Cd, np.atleast_2d(Bd), L])
        self._v = np.empty(self._M.shape[1])
        self.x_hat = np.zeros(Ad.shape[0]) if x0 is None else np.array(x0, dtype=float)

    def step(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Update with measurement y[k] and the input u[k] applied over [t_k, t_k+1); returns x_hat[k+1|k]
        (a new array: earlier estimates stay valid)."""
        v = self._v
        np.concatenate((self.x_hat, u, y), out=v)
        self.x_hat = x = self._M.dot(v)
        return x
