"""Baseline optimisers: random search, stored portfolio, CMA-ES, differential evolution, Nelder-Mead.

Random search, the stored portfolio and CMA-ES are ask/tell. Differential evolution and
Nelder-Mead wrap scipy loops that call the objective themselves, so they are driven
optimisers: :func:`calib.optim.base.run` hands them an evaluate function that records every
point and stops the scipy loop when the evaluation budget is spent.
"""

from __future__ import annotations

import math

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution, minimize
from scipy.stats import qmc

from calib.errors import ConfigError
from calib.optim.base import AskTellOptimizer, DrivenOptimizer, single_thread_blas


# --- random search ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RandomSettings:
    """Settings of random search."""

    method: str = "uniform"
    """'uniform' i.i.d. points or 'lhs' Latin hypercube blocks of ``block`` points."""
    block: int = 100
    """Points per Latin hypercube block ('lhs' only): each block is stratified on its own."""

    def __post_init__(self) -> None:
        if self.method not in ("uniform", "lhs"):
            raise ConfigError(f"method must be 'uniform' or 'lhs', got {self.method!r}")
        if not isinstance(self.block, (int, np.integer)) or self.block < 1:
            raise ConfigError(f"block must be a positive integer, got {self.block!r}")


class RandomSearch(AskTellOptimizer):
    """Evaluate x0 first, then random points of the box."""

    name = "random"

    def __init__(self, lower: Any, upper: Any, seed: int | np.random.Generator = 0, x0: Any = None,
                 settings: RandomSettings | None = None):
        super().__init__(lower, upper, seed, x0)
        self.settings = settings or RandomSettings()
        self._queue: list[np.ndarray] = list(self.x0)

    def ask(self) -> np.ndarray:
        if not self._queue:
            s = self.settings
            if s.method == "lhs":
                U = qmc.LatinHypercube(d=self.dim, rng=self.rng).random(s.block)
            else:
                U = self.rng.random((1, self.dim))
            self._queue.extend(self.lower + (self.upper - self.lower) * U)
        return self._queue.pop(0).copy()


# --- stored portfolio -------------------------------------------------------------------------
@dataclass(frozen=True)
class StoredSettings:
    """The stored portfolio has no settings: its candidates are the x0 points."""


class StoredPortfolio(AskTellOptimizer):
    """Evaluate the given candidate points (x0, e.g. stored optima of training instances) in order."""

    name = "stored"

    def __init__(self, lower: Any, upper: Any, seed: int | np.random.Generator = 0, x0: Any = None,
                 settings: StoredSettings | None = None):
        super().__init__(lower, upper, seed, x0)
        self.settings = settings or StoredSettings()
        if len(self.x0) == 0:
            raise ConfigError("optimiser 'stored' needs its candidate points as x0, shape (k, n)")
        self.capacity = len(self.x0)
        self._next = 0

    def ask(self) -> np.ndarray:
        if self._next >= len(self.x0):
            raise ConfigError(f"stored portfolio has only {len(self.x0)} candidate points")
        x = self.x0[self._next]
        self._next += 1
        return x.copy()


# --- CMA-ES -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class CMAESSettings:
    """Settings of CMA-ES (the ``cma`` package), run in box coordinates scaled to [0, 1]^n."""

    sigma0: float = 0.3
    """Initial step size as a fraction of the box width."""
    popsize: int | None = None
    """Population size lambda; None means cma's default 4 + 3 ln n."""

    def __post_init__(self) -> None:
        if not self.sigma0 > 0:
            raise ConfigError(f"sigma0 must be > 0, got {self.sigma0!r}")
        if self.popsize is not None and (not isinstance(self.popsize, (int, np.integer)) or self.popsize < 2):
            raise ConfigError(f"popsize must be an integer >= 2 or None, got {self.popsize!r}")


class CMAES(AskTellOptimizer):
    """CMA-ES from x0 (the mean of the x0 rows; the box centre without x0), ask/tell one point at a time.

    cma samples a whole population at once; ask() hands its points out one by one and the
    population is told to cma when all its values are in. Random numbers come from this
    optimiser's generator (cma's ``randn`` option), never from numpy's global state.
    """

    name = "cmaes"

    def __init__(self, lower: Any, upper: Any, seed: int | np.random.Generator = 0, x0: Any = None,
                 settings: CMAESSettings | None = None):
        super().__init__(lower, upper, seed, x0)
        import cma

        self.settings = settings or CMAESSettings()
        s = self.settings
        start = self.x0.mean(axis=0) if len(self.x0) else (self.lower + self.upper) / 2.0
        u0 = (start - self.lower) / (self.upper - self.lower)
        rng = self.rng
        opts: dict[str, Any] = {
            "bounds": [0.0, 1.0],
            "seed": float("nan"),
            "randn": lambda *shape: rng.standard_normal(shape),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "tolfun": 0.0,
            "tolx": 0.0,
            "tolflatfitness": 10**9,
            "tolstagnation": 10**9,
        }
        if s.popsize is not None:
            opts["popsize"] = int(s.popsize)
        self._es = cma.CMAEvolutionStrategy(np.clip(u0, 0.0, 1.0).tolist(), s.sigma0, opts)
        self._pending: list[np.ndarray] = []
        self._asked: list[np.ndarray] = []
        self._told: dict[int, float] = {}

    def _to_x(self, u: np.ndarray) -> np.ndarray:
        return np.clip(self.lower + (self.upper - self.lower) * np.asarray(u), self.lower, self.upper)

    def ask(self) -> np.ndarray:
        if not self._pending:
            if self._asked:
                raise ConfigError("CMA-ES: tell the values of the current population before asking for more")
            with single_thread_blas():
                self._asked = [np.asarray(u, dtype=float) for u in self._es.ask()]
            self._pending = list(range(len(self._asked)))
            self._told = {}
        i = self._pending.pop(0)
        return self._to_x(self._asked[i])

    def tell(self, x: Any, value: Any) -> None:
        self.history.add(x, value)
        x = np.asarray(x, dtype=float).reshape(-1)
        match = [i for i, u in enumerate(self._asked) if i not in self._told and np.allclose(self._to_x(u), x)]
        if not match:
            # A point CMA-ES did not ask for is recorded in the history but cannot update the
            # search distribution (cma's tell takes its own population only).
            return
        self._told[match[0]] = len(self.history) - 1
        if len(self._told) == len(self._asked):
            idx = [self._told[i] for i in range(len(self._asked))]
            F = self.history.F
            with single_thread_blas():
                self._es.tell(self._asked, [float(F[j]) for j in idx])
            self._asked, self._told = [], {}


# --- differential evolution -------------------------------------------------------------------
@dataclass(frozen=True)
class DESettings:
    """Settings of scipy's differential evolution (the meta-dataset's reference optimiser)."""

    popsize: int = 10
    """Population size per dimension (scipy's multiplier): population = popsize * n."""
    maxiter: int = 1000
    """Maximum generations; the evaluation budget of run() usually stops it earlier."""
    strategy: str = "best1bin"
    """scipy strategy name."""
    mutation: tuple[float, float] | float = (0.5, 1.0)
    """Differential weight, or (min, max) for dithering."""
    recombination: float = 0.7
    """Crossover probability."""
    tol: float = 0.0
    """Relative convergence tolerance on the population's spread (0: run to the budget)."""
    init: str = "latinhypercube"
    """Initial population: 'latinhypercube', 'sobol', 'halton' or 'random'; x0 rows replace its first members."""
    polish: bool = False
    """Polish the result with L-BFGS-B (its evaluations count against the budget too)."""

    def __post_init__(self) -> None:
        if not isinstance(self.popsize, (int, np.integer)) or self.popsize < 1:
            raise ConfigError(f"popsize must be a positive integer, got {self.popsize!r}")
        if not isinstance(self.maxiter, (int, np.integer)) or self.maxiter < 1:
            raise ConfigError(f"maxiter must be a positive integer, got {self.maxiter!r}")
        if self.init not in ("latinhypercube", "sobol", "halton", "random"):
            raise ConfigError(f"init must be latinhypercube, sobol, halton or random, got {self.init!r}")
        if isinstance(self.mutation, list):
            object.__setattr__(self, "mutation", tuple(self.mutation))
        if not 0 <= self.recombination <= 1:
            raise ConfigError(f"recombination must be in [0, 1], got {self.recombination!r}")


class DifferentialEvolution(DrivenOptimizer):
    """scipy.optimize.differential_evolution, stopped after the evaluation budget."""

    name = "de"

    def __init__(self, lower: Any, upper: Any, seed: int | np.random.Generator = 0, x0: Any = None,
                 settings: DESettings | None = None):
        super().__init__(lower, upper, seed, x0)
        self.settings = settings or DESettings()

    def _initial_population(self, popsize: int) -> str | np.ndarray:
        s = self.settings
        if len(self.x0) == 0:
            return s.init
        size = max(5, popsize * self.dim)
        if s.init == "random":
            U = self.rng.random((size, self.dim))
        else:
            engine = {"latinhypercube": qmc.LatinHypercube, "sobol": qmc.Sobol, "halton": qmc.Halton}[s.init]
            U = engine(d=self.dim, rng=self.rng).random(size)
        pop = self.lower + (self.upper - self.lower) * U
        k = min(len(self.x0), size)
        pop[:k] = self.x0[:k]
        return pop

    def drive(self, evaluate: Callable[[np.ndarray], float], budget: int) -> None:
        self._scipy(evaluate, self.settings.popsize, self.settings.maxiter, batch=False)

    def drive_batch(self, evaluate: Callable[[np.ndarray], np.ndarray], budget: int) -> None:
        """The same DE a generation at a time: ``evaluate`` takes a population (m, n) and returns
        its m values, so a vectorised objective (or a batch of simulations) sees whole
        generations. The budget sets the number of generations (``maxiter`` is not used), and a
        budget below two generations of the population shrinks the population instead."""
        popsize = max(1, min(self.settings.popsize, budget // (2 * self.dim)))
        if popsize * self.dim < 5:
            # scipy's DE needs a population of at least 5, run for at least two generations.
            needed = 2 * self.dim * math.ceil(5 / self.dim)
            raise ConfigError(f"budget {budget} is too small for DE in {self.dim} dimensions "
                              f"(needs >= {needed}: two generations of a population of at least 5)")
        self._scipy(lambda X_t: evaluate(np.asarray(X_t).T), popsize, budget // (popsize * self.dim) + 1, batch=True)

    def _scipy(self, fun: Callable, popsize: int, maxiter: int, batch: bool) -> None:
        s = self.settings
        differential_evolution(
            fun,
            bounds=list(zip(self.lower, self.upper)),
            strategy=s.strategy,
            maxiter=maxiter,
            popsize=popsize,
            tol=s.tol,
            atol=0.0,
            mutation=s.mutation,
            recombination=s.recombination,
            rng=self.rng,
            polish=s.polish,
            init=self._initial_population(popsize),
            # scipy evaluates a vectorised population only with deferred updating.
            vectorized=batch,
            updating="deferred" if batch else "immediate",
        )


# --- Nelder-Mead ------------------------------------------------------------------------------
@dataclass(frozen=True)
class NelderMeadSettings:
    """Settings of scipy's bounded Nelder-Mead."""

    initial_step: float = 0.1
    """Initial simplex edge as a fraction of the box width."""
    xatol: float = 1e-8
    """Absolute tolerance on x (fraction of the box width) to declare convergence."""
    fatol: float = 1e-10
    """Absolute tolerance on f to declare convergence."""
    restart: bool = True
    """After convergence, restart from a uniform random point until the budget is spent."""

    def __post_init__(self) -> None:
        if not 0 < self.initial_step <= 1:
            raise ConfigError(f"initial_step must be in (0, 1], got {self.initial_step!r}")


class NelderMead(DrivenOptimizer):
    """scipy.optimize.minimize(method='Nelder-Mead') from x0 (first row; box centre without x0)."""

    name = "nelder-mead"

    def __init__(self, lower: Any, upper: Any, seed: int | np.random.Generator = 0, x0: Any = None,
                 settings: NelderMeadSettings | None = None):
        super().__init__(lower, upper, seed, x0)
        self.settings = settings or NelderMeadSettings()

    def drive(self, evaluate: Callable[[np.ndarray], float], budget: int) -> None:
        s = self.settings
        span = self.upper - self.lower
        start = self.x0[0] if len(self.x0) else (self.lower + self.upper) / 2.0
        while len(self.history) < budget:
            # Work in [0, 1]^n so the simplex and tolerances are relative to the box.
            u0 = (start - self.lower) / span
            simplex = np.vstack([u0, u0 + s.initial_step * np.eye(self.dim)])
            over = simplex > 1.0
            simplex[over] = simplex[over] - 2 * s.initial_step  # step inwards at the upper wall
            simplex = np.clip(simplex, 0.0, 1.0)
            minimize(
                lambda u: evaluate(self.lower + span * u),
                u0,
                method="Nelder-Mead",
                bounds=[(0.0, 1.0)] * self.dim,
                options={"initial_simplex": simplex, "xatol": s.xatol, "fatol": s.fatol,
                         "maxfev": budget - len(self.history), "maxiter": 10**9},
            )
            if not s.restart:
                return
            start = self.lower + span * self.rng.random(self.dim)


__all__ = [
    "CMAES",
    "CMAESSettings",
    "DESettings",
    "DifferentialEvolution",
    "NelderMead",
    "NelderMeadSettings",
    "RandomSearch",
    "RandomSettings",
    "StoredPortfolio",
    "StoredSettings",
]
