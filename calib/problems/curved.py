"""A family whose optima lie on a curved low-dimensional manifold (not tested in the paper).

The Rosenbrock optima cluster tightly, so a linear (PCA) latent already contains them. Here the
optimum of plant theta is x*(theta) = 0.5 + 0.35 sin(2 pi W theta + phi), a d-dimensional curved
surface winding through [0, 1]^n (n = 20 by default): no d-dimensional affine subspace contains
it, so the best point any search in a linear latent can reach stays away from x*.

The landscape around x* is a shifted, rotated Rastrigin-type function
    f(x; theta) = 1 + sum_j c_j r_j^2 + a sum_j (1 - cos(2 pi k r_j)),   r = R (x - x*(theta)),
ill-conditioned (c_j spans two decades) and multimodal, so full-space optimisers with tens of
evaluations struggle. The minimum is exactly 1 at x*(theta), which keeps relative gaps Psi
meaningful (no division by ~0).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calib.errors import ConfigError
from calib.problems.base import BaseFamily, Evaluation
from calib.space import Space, Variable

F_STAR = 1.0
"""Optimal value of every plant of the family."""


class CurvedFamily(BaseFamily):
    """Optima on a curved d-manifold in [0, 1]^n; multimodal, ill-conditioned landscape."""

    vectorised = True

    def __init__(self, n: int = 20, d: int = 3, ripple: float = 0.5, frequency: float = 3.0):
        n, d = int(n), int(d)
        if n < 2 or not 1 <= d < n:
            raise ConfigError(f"curved family needs n >= 2 and 1 <= d < n, got n={n}, d={d}")
        if ripple < 0 or frequency <= 0:
            raise ConfigError(f"ripple must be >= 0 and frequency > 0, got {ripple}, {frequency}")
        self.n, self.d, self.ripple, self.frequency = n, d, float(ripple), float(frequency)
        self.name = "curved"
        self.x_space = Space(tuple(Variable(f"x{i + 1}", 0.0, 1.0) for i in range(n)))
        self.theta_space = Space(tuple(Variable(f"t{i + 1}", 0.0, 1.0) for i in range(d)))
        self.failure_value = 1e6
        # The family's shape is fixed by its options alone (a constant seed), so every process
        # that rebuilds it from its spec gets the same manifold.
        rng = np.random.default_rng(20240611 + 7919 * n + d)
        # Scale 0.35: a PCA with d components explains about 70 % of the optima (Rosenbrock: 97 %),
        # yet the surface is smooth enough to learn from a few hundred plants.
        self._W = rng.normal(size=(n, d)) * 0.35
        self._phi = rng.uniform(0, 2 * np.pi, size=n)
        q, _ = np.linalg.qr(rng.normal(size=(n, n)))
        self._R = q
        self._c = np.logspace(0, 2, n) * 4.0

    @property
    def spec(self) -> dict[str, Any]:
        return {
            "name": "curved",
            "options": {"n": self.n, "d": self.d, "ripple": self.ripple, "frequency": self.frequency},
        }

    def optimum(self, theta: np.ndarray) -> np.ndarray:
        """x*(theta), the unique minimiser, for one theta (d,) or a batch (k, d)."""
        theta = np.asarray(theta, dtype=float)
        return 0.5 + 0.35 * np.sin(2 * np.pi * theta @ self._W.T + self._phi)

    def values(self, X: np.ndarray, theta: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        r = (X - self.optimum(theta)) @ self._R.T
        bumps = np.sum(1.0 - np.cos(2 * np.pi * self.frequency * r), axis=1)
        return F_STAR + np.sum(self._c * r**2, axis=1) + self.ripple * bumps

    def evaluate(self, x: np.ndarray, theta: np.ndarray, seed: int = 0) -> Evaluation:
        x = self.x_space.check(x)
        return self.guard(self.values(x[None, :], theta)[0])
