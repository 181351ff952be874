"""The Rosenbrock family of the Meta-GLIS paper (REFERENCE.md section 6).

f(x; theta) = sum_{i=1}^{n-1} [A (x_{i+1} - x_i^2)^2 + B (s_i - x_i)^2], x in [-2.5, 2.5]^n,
theta = (A, B, s_1, ..., s_{n-1}) with A ~ U[10, 1000], B ~ U[0.1, 10], s_i ~ U[0.1, 10].
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calib.errors import ConfigError
from calib.problems.base import BaseFamily, Evaluation
from calib.space import Space, Variable


def rosenbrock_values(X: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Vectorised objective: X has shape (k, n), theta (n + 1,); returns (k,)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    a, b, s = theta[0], theta[1], np.asarray(theta[2:], dtype=float)
    head, tail = X[:, :-1], X[:, 1:]
    return np.sum(a * (tail - head**2) ** 2 + b * (s - head) ** 2, axis=1)


class RosenbrockFamily(BaseFamily):
    """Parametrised n-dimensional Rosenbrock functions (n = 20 in the paper)."""

    vectorised = True

    def __init__(self, n: int = 20):
        n = int(n)
        if n < 2:
            raise ConfigError(f"Rosenbrock dimension n must be >= 2, got {n}")
        self.n = n
        self.name = "rosenbrock"
        self.x_space = Space(tuple(Variable(f"x{i + 1}", -2.5, 2.5) for i in range(n)))
        self.theta_space = Space(
            (Variable("A", 10.0, 1000.0), Variable("B", 0.1, 10.0))
            + tuple(Variable(f"s{i + 1}", 0.1, 10.0) for i in range(n - 1))
        )
        # Worst value on the box is far below this, so a failure is always the worst point.
        self.failure_value = 1e9

    @property
    def spec(self) -> dict[str, Any]:
        return {"name": "rosenbrock", "options": {"n": self.n}}

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation:
        x = self.x_space.check(x)
        return self.guard(rosenbrock_values(x[None, :], theta)[0])

    def values(self, X: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Raw vectorised values, for optimisers that evaluate whole populations."""
        return rosenbrock_values(X, theta)
