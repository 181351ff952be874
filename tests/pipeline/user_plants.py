"""A family as a user writes it from the README (``user_plants:make``): a plain object with
``theta_space``, ``x_space``, ``sample_theta`` and ``evaluate``, no calib base class, no ``spec``.

f(x; theta) = |x - x*(theta)|^2 + 0.1, with the optima x*(theta) on a curved 2-D surface of the
4-D box, so a latent space of 2 holds them. ``evaluate`` returns a plain float.
"""

from __future__ import annotations

import numpy as np

from calib.space import Space, Variable


def optimum(theta: np.ndarray) -> np.ndarray:
    a, b = float(theta[0]), float(theta[1])
    return np.array([a, b, 0.5 * (a * a - b), 0.3 * np.sin(2.0 * a) + 0.2 * b])


class Valley:
    def __init__(self, floor: float = 0.1):
        self.floor = float(floor)
        self.theta_space = Space((Variable("a", -1.0, 1.0), Variable("b", -1.0, 1.0)))
        self.x_space = Space(tuple(Variable(f"x{i}", -2.0, 2.0) for i in range(1, 5)))

    def sample_theta(self, n: int, seed) -> np.ndarray:
        return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 2))

    def evaluate(self, x, theta, seed=0) -> float:
        return float(np.sum((np.asarray(x, dtype=float) - optimum(theta)) ** 2) + self.floor)


def make(floor: float = 0.1) -> Valley:
    return Valley(floor)
