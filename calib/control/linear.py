"""Linear models for the MPC: linearisation of a nonlinear model and its discretisation (exact ZOH, or forward Euler as in the authors' code).

The MPC and the observer work on the plant linearised at an operating point (the upright
equilibrium for the cart-pole) and discretised with a zero-order hold at the sample time Ts.
Linearisation comes either from a CasADi model (exact Jacobians) or, for an FMU without one,
from finite differences of the FMU's own derivatives (see :mod:`calib.control.fmu_linear`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from calib.errors import ConfigError


@dataclass(frozen=True)
class LinearModel:
    """Continuous-time x' = A x + B u, y = C x around an operating point (deviation variables)."""

    A: np.ndarray
    """State matrix, shape (nx, nx)."""
    B: np.ndarray
    """Input matrix, shape (nx, nu)."""
    C: np.ndarray
    """Output matrix mapping states to the measured and tracked outputs, shape (ny, nx)."""

    def __post_init__(self) -> None:
        A, B, C = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (self.A, self.B, self.C))
        nx = A.shape[0]
        if A.shape != (nx, nx) or B.shape[0] != nx or C.shape[1] != nx:
            raise ConfigError(f"inconsistent linear model shapes A {A.shape}, B {B.shape}, C {C.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ConfigError("linearised model has non-finite entries")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def ny(self) -> int:
        return self.C.shape[0]


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: expm of the augmented matrix [[A, B], [0, 0]] Ts."""
    if not Ts > 0:
        raise ConfigError(f"sample time must be positive, got {Ts!r}")
    nx, nu = A.shape[0], B.shape[1]
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx] = A
    M[:nx, nx:] = B
    E = scipy.linalg.expm(M * Ts)
    return E[:nx, :nx].copy(), E[:nx, nx:].copy()


def euler(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward-Euler discretisation (I + A Ts, B Ts): what the authors' reference code uses.

    Cruder than :func:`zoh` (Bd has no Ts^2 / 2 term, so the model sees no direct effect of
    the input on the position within one sample); kept to reproduce their experiment.
    """
    if not Ts > 0:
        raise ConfigError(f"sample time must be positive, got {Ts!r}")
    A = np.asarray(A, dtype=float)
    return np.eye(A.shape[0]) + A * Ts, np.asarray(B, dtype=float) * Ts


DISCRETISATIONS = {"zoh": zoh, "euler": euler}
"""Discretisations by name (the cart-pole's ``discretisation`` option)."""


def linearise_casadi(f, x0: np.ndarray, u0: np.ndarray, params: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians (df/dx, df/du) of a CasADi function f(x, u[, params]) -> x' at (x0, u0)."""
    import casadi as ca

    nx, nu = len(x0), len(u0)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    args = [x, u] if params is None else [x, u, ca.DM(np.asarray(params, dtype=float))]
    rhs = f(*args)
    jac = ca.Function("linearise", [x, u], [ca.jacobian(rhs, x), ca.jacobian(rhs, u)])
    A, B = jac(np.asarray(x0, dtype=float), np.asarray(u0, dtype=float))
    return np.array(A, dtype=float), np.array(B, dtype=float)
