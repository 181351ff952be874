"""GLIS: global optimisation by inverse distance weighting and RBF surrogates (Bemporad 2020).

The algorithm as summarised in REFERENCE.md section 5:

1. Scale the box to [-1, 1]^n. Evaluate the given initial points (``x0``), then a maximin Latin
   hypercube (scipy.stats.qmc, best of ``lhs_iterations`` designs by smallest pairwise distance)
   up to ``n_initial`` points (2 n by default).
2. Fit the RBF interpolant f_hat to all samples (failures carry their penalised value, see
   :mod:`calib.optim.base`). By default it interpolates log(f - min f + tau) and chooses eps
   (and the ridge) by closed-form leave-one-out (Rippa) on a grid, re-selected each time the
   sample count grew by ``loo_growth``; ``transform="none", eps_selection="fixed"`` is the
   glis package's surrogate.
3. Minimise a(x) = f_hat(x) - delta dF z(x) - alpha s(x) over the box and propose its
   minimiser. The minimiser is vectorised (one call per round on a whole batch): by default a
   random batch plus the jittered best samples, refined by shrinking random steps around an
   elite (``acq_method="search"``); a particle swarm is the alternative (``"pso"``). The glis
   package runs pyswarm, a Python call per particle, stopped at the first small improvement.

The glis package 2.0.2 computes z with 1/d^2 weights and s with exp(-d^2)/d^2 weights; the
defaults here follow the GLIS paper and REFERENCE.md (exp weights in both), and
``exploration_weights="inverse"`` reproduces the package (and the Meta-GLIS paper's h(z)).
The package's other defaults (inverse quadratic RBF, eps = 1, delta = 0.5, svd tol 1e-6, x
scaled to [-1, 1], a maximin LHS of 2 n points, f not rescaled) are calib's too.

Against the package, paired seed by seed on the plain Rosenbrock function and the paper's
family at n = 3 and 20 with the papers' delta = 0.1, the defaults are at least as good at
every budget from 10 to 100; at 100 evaluations their best value is 7-20x lower, except on the
3-D family (about 20 % lower) (``bench/glis_speed.py``). With the package's surrogate (fixed eps,
raw f) calib loses to the package at some budgets at n = 3.

State is incremental: the matrix of squared distances between scaled samples grows by one row
per tell, so a fit costs one factorisation of an N x N matrix (Cholesky when the condition
estimate shows that the truncated solve would drop nothing, else an eigendecomposition).
BLAS runs on one thread inside ask(): small factorisations on a loaded machine are 10-100x
slower with a threaded BLAS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.distance import pdist
from scipy.stats import qmc

from calib.errors import ConfigError
from calib.optim.acqopt import local_search_minimize, pso_minimize
from calib.optim.base import AskTellOptimizer, single_thread_blas
from calib.optim.surrogate import (
    IDW_KINDS,
    RBF_KINDS,
    RBFModel,
    acquisition,
    idw_exploration,
    idw_uncertainty,
    idw_weights,
    rbf_coefficients,
    rbf_fit,
    rbf_kernel,
    rbf_loo_errors,
    rbf_predict,
    select_eps,
    sq_distances,
)

__all__ = [
    "GLIS",
    "GLISSettings",
    "acquisition",
    "idw_exploration",
    "idw_uncertainty",
    "idw_weights",
    "maximin_lhs",
    "rbf_fit",
    "rbf_loo_errors",
    "rbf_predict",
]


@dataclass(frozen=True)
class GLISSettings:
    """Settings of GLIS. Distances and eps refer to the scaled box [-1, 1]^n."""

    n_initial: int | None = None
    """Size of the initial design including the given x0 points; None means 2 n."""
    rbf: str = "inverse_quadratic"
    """RBF: 'inverse_quadratic' 1/(1+(eps r)^2) or 'gaussian' exp(-(eps r)^2)."""
    eps: float = 1.0
    """RBF shape parameter (1.0 Rosenbrock, 0.5 MPC in the papers); the LOO grid centre."""
    delta: float = 0.5
    """Weight of the IDW exploration term, times dF (0.1 Rosenbrock, 0.5 MPC in the papers)."""
    alpha: float = 1.0
    """Weight of the IDW uncertainty term s(x), in units of the objective."""
    svd_tol: float = 1e-6
    """Eigenvalues of Phi + ridge I below this magnitude are dropped (truncated solve)."""
    ridge: float = 0.0
    """Ridge added to the diagonal of Phi (0: interpolation); the LOO grid's first ridge."""
    eps_selection: str = "loo"
    """'loo' picks eps (and ridge) minimising the leave-one-out error on the grid ``eps_factors``
    times ``eps`` (the paper's cross-validation, in Rippa's closed form); 'fixed' uses eps, as
    the glis package does. One fixed width is wrong somewhere: on Rosenbrock with eps = 1 the
    grid settles on eps = 2 (narrower RBFs) at n = 3 and 0.25 (wider) at n = 20."""
    eps_factors: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
    """LOO grid of eps as multiples of ``eps``."""
    ridge_values: tuple[float, ...] = ()
    """Extra ridge values tried by LOO besides ``ridge`` (e.g. (1e-6, 1e-3))."""
    loo_min_samples: int = 5
    """LOO selection starts once this many samples exist (before: fixed eps and ridge)."""
    loo_growth: float = 0.1
    """LOO re-selects eps once the sample count grew by this fraction since the last selection
    (0: at every fit). The LOO optimum moves slowly as data accumulates, so a geometric
    schedule costs O(log N) selections instead of N at nearly the same choices."""
    exploration_weights: str = "exp"
    """IDW weights in z(x): 'exp' exp(-d^2)/d^2 (GLIS paper) or 'inverse' 1/d^2 (glis package)."""
    uncertainty_weights: str = "exp"
    """IDW weights in s(x): 'exp' (GLIS paper and package) or 'inverse'."""
    lhs_iterations: int = 20
    """Latin hypercube designs drawn; the one with the largest smallest distance is used."""
    acq_method: str = "search"
    """Acquisition minimiser: 'search' (random batch + shrinking local refinement) or 'pso'."""
    acq_global: int = 256
    """'search': uniform random points of the first batch."""
    acq_rounds: int = 5
    """'search': refinement rounds after the first batch."""
    acq_elite: int = 8
    """'search': best points refined in each round."""
    acq_children: int = 12
    """'search': random children drawn around each elite point per round. 760 acquisition values
    per proposal by default (280 + 5 x 8 x 12): twice as many (6 rounds of 24) changed no
    budget's verdict against the glis package and cost 20 % more time (bench/glis_speed.py)."""
    acq_step: float = 0.2
    """'search': standard deviation of the first refinement round, fraction of the box width."""
    acq_shrink: float = 0.4
    """'search': factor applied to the refinement step after each round."""
    swarm: int = 64
    """'pso': particles of the vectorised swarm."""
    pso_iterations: int = 150
    """'pso': maximum iterations per proposal."""
    pso_patience: int = 25
    """'pso': stop after this many iterations without improvement larger than pso_tol dF."""
    pso_tol: float = 1e-6
    """'pso': improvement threshold of the stop, relative to dF."""
    seed_best: int = 8
    """The best samples, jittered, start the acquisition search (exploitation starts near them)."""
    transform: str = "log"
    """Values the surrogate interpolates: 'log' log(f - min f + tau) with tau = ``log_offset``
    (median f - min f), recomputed at every fit; 'none' f itself (the glis package and the
    papers). Where f spans decades (Rosenbrock, a decoder's bad corners, crashed experiments)
    the raw interpolant is dominated by the large values and flat where the optimum is; the log
    keeps the order and resolves the bottom. delta dF then weighs exploration in log units."""
    log_offset: float = 0.1
    """'log': tau as a fraction of the spread between the median and the best sample."""

    def __post_init__(self) -> None:
        if self.n_initial is not None and (not isinstance(self.n_initial, (int, np.integer)) or self.n_initial < 1):
            raise ConfigError(f"n_initial must be a positive integer or None, got {self.n_initial!r}")
        if self.rbf not in RBF_KINDS:
            raise ConfigError(f"rbf must be one of {', '.join(RBF_KINDS)}, got {self.rbf!r}")
        for name in ("exploration_weights", "uncertainty_weights"):
            if getattr(self, name) not in IDW_KINDS:
                raise ConfigError(f"{name} must be one of {', '.join(IDW_KINDS)}, got {getattr(self, name)!r}")
        if self.acq_method not in ("search", "pso"):
            raise ConfigError(f"acq_method must be 'search' or 'pso', got {self.acq_method!r}")
        if self.transform not in ("none", "log"):
            raise ConfigError(f"transform must be 'none' or 'log', got {self.transform!r}")
        if not self.log_offset > 0:
            raise ConfigError(f"log_offset must be > 0, got {self.log_offset!r}")
        if self.eps_selection not in ("fixed", "loo"):
            raise ConfigError(f"eps_selection must be 'fixed' or 'loo', got {self.eps_selection!r}")
        if not self.eps > 0:
            raise ConfigError(f"eps must be > 0, got {self.eps!r}")
        for name in ("delta", "alpha", "ridge", "pso_tol", "loo_growth"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.acq_step > 0 or not 0 < self.acq_shrink <= 1:
            raise ConfigError(f"acq_step must be > 0 and acq_shrink in (0, 1], got {self.acq_step!r}, {self.acq_shrink!r}")
        if not self.svd_tol > 0:
            raise ConfigError(f"svd_tol must be > 0, got {self.svd_tol!r}")
        for name in ("eps_factors", "ridge_values"):
            value = getattr(self, name)
            try:
                object.__setattr__(self, name, tuple(float(v) for v in value))
            except (TypeError, ValueError):
                raise ConfigError(f"{name} must be a sequence of numbers, got {value!r}") from None
        if not self.eps_factors or min(self.eps_factors) <= 0:
            raise ConfigError(f"eps_factors must be positive numbers, got {self.eps_factors!r}")
        if self.ridge_values and min(self.ridge_values) < 0:
            raise ConfigError(f"ridge_values must be >= 0, got {self.ridge_values!r}")
        for name in ("lhs_iterations", "swarm", "pso_iterations", "pso_patience", "loo_min_samples",
                     "acq_global", "acq_rounds", "acq_elite", "acq_children"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.seed_best, (int, np.integer)) or self.seed_best < 0:
            raise ConfigError(f"seed_best must be a non-negative integer, got {self.seed_best!r}")


def maximin_lhs(n_points: int, dim: int, rng: np.random.Generator, iterations: int = 20) -> np.ndarray:
    """Latin hypercube in [0, 1]^dim with the largest smallest pairwise distance of ``iterations`` draws."""
    best, best_d = None, -1.0
    for _ in range(iterations):
        U = qmc.LatinHypercube(d=dim, rng=rng).random(n_points)
        d = float(pdist(U).min()) if n_points > 1 else 0.0
        if d > best_d:
            best, best_d = U, d
    return best


class GLIS(AskTellOptimizer):
    """GLIS as an ask/tell optimiser on the box [lower, upper]."""

    name = "glis"

    def __init__(
        self,
        lower: Any,
        upper: Any,
        seed: int | np.random.Generator = 0,
        x0: Any = None,
        settings: GLISSettings | None = None,
    ):
        super().__init__(lower, upper, seed, x0)
        self.settings = settings or GLISSettings()
        s = self.settings
        self._d0 = (self.upper + self.lower) / 2.0
        self._dd = (self.upper - self.lower) / 2.0
        n_init = s.n_initial if s.n_initial is not None else 2 * self.dim
        n_lhs = max(0, n_init - len(self.x0))
        design = [self.x0]
        if n_lhs:
            U = maximin_lhs(n_lhs, self.dim, self.rng, s.lhs_iterations)
            design.append(self.from_scaled(2.0 * U - 1.0))
        self.initial_design = np.vstack(design)
        self._next_initial = 0
        self._Xs = np.zeros((0, self.dim))
        self._D2 = np.zeros((0, 0))
        self.model_: RBFModel | None = None
        self._F_model = np.zeros(0)  # the (transformed) values model_ interpolates
        self.eps_ = s.eps
        self.ridge_ = s.ridge
        self._loo_at = 0

    # --- scaling --------------------------------------------------------------------------
    def to_scaled(self, X: np.ndarray) -> np.ndarray:
        return (np.asarray(X, dtype=float) - self._d0) / self._dd

    def from_scaled(self, Xs: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(Xs, dtype=float) * self._dd + self._d0, self.lower, self.upper)

    # --- ask/tell -------------------------------------------------------------------------
    def ask(self) -> np.ndarray:
        if self._next_initial < len(self.initial_design):
            x = self.initial_design[self._next_initial]
            self._next_initial += 1
            return x.copy()
        if len(self._Xs) == 0:
            raise ConfigError("GLIS has no evaluated samples to fit; tell the initial points first")
        with single_thread_blas():
            return self.from_scaled(self._propose())

    def tell(self, x: Any, value: Any) -> None:
        self.history.add(x, value)
        xs = self.to_scaled(np.asarray(x, dtype=float).reshape(1, -1))
        d_new = sq_distances(xs, self._Xs)[0] if len(self._Xs) else np.zeros(0)
        N = len(self._Xs)
        D2 = np.empty((N + 1, N + 1))
        D2[:N, :N] = self._D2
        D2[N, :N] = d_new
        D2[:N, N] = d_new
        D2[N, N] = 0.0
        self._D2 = D2
        self._Xs = np.vstack([self._Xs, xs])

    # --- internals ------------------------------------------------------------------------
    def surrogate_values(self) -> np.ndarray:
        """The told values as the surrogate sees them (see ``GLISSettings.transform``)."""
        F = self.history.F
        if self.settings.transform == "none" or len(F) == 0:
            return F
        lo = float(F.min())
        spread = float(np.median(F)) - lo
        tau = self.settings.log_offset * spread if spread > 0 else 1.0
        return np.log(F - lo + tau)

    def fit(self) -> RBFModel:
        """Fit the surrogate to every sample told so far (scaled units)."""
        s = self.settings
        F = self.surrogate_values()
        if s.eps_selection == "loo" and len(F) >= s.loo_min_samples and self._loo_due(len(F)):
            eps_values = np.array(s.eps_factors) * s.eps
            ridge_values = np.array((s.ridge,) + s.ridge_values)
            self.eps_, self.ridge_, _, coef = select_eps(self._D2, F, eps_values, ridge_values, s.rbf, s.svd_tol)
        else:
            coef = rbf_coefficients(rbf_kernel(self._D2, self.eps_, s.rbf), F, self.ridge_, s.svd_tol)
        self.model_ = RBFModel(X=self._Xs.copy(), coef=coef, eps=self.eps_, kind=s.rbf, ridge=self.ridge_)
        self._F_model = F
        return self.model_

    def _loo_due(self, n_samples: int) -> bool:
        if self._loo_at == 0 or n_samples >= (1.0 + self.settings.loo_growth) * self._loo_at:
            self._loo_at = n_samples
            return True
        return False

    def acquisition_values(self, Xs: np.ndarray) -> np.ndarray:
        """Acquisition of the current fit at scaled points (m, n)."""
        s = self.settings
        model = self.model_ if self.model_ is not None else self.fit()
        F = self._F_model
        return acquisition(
            Xs, model, F, s.delta, s.alpha, float(F.max() - F.min()),
            s.exploration_weights, s.uncertainty_weights,
        )

    def _propose(self) -> np.ndarray:
        s = self.settings
        model = self.fit()
        F = self._F_model
        dF = float(F.max() - F.min())

        def fun(P: np.ndarray) -> np.ndarray:
            return acquisition(
                P, model, F, s.delta, s.alpha, dF, s.exploration_weights, s.uncertainty_weights, in_box=True
            )

        centres = None
        if s.seed_best:
            centres = self._Xs[np.argsort(F)[: s.seed_best]]
        ones = np.ones(self.dim)
        if s.acq_method == "search":
            x, _, _ = local_search_minimize(
                fun, -ones, ones, self.rng,
                n_global=s.acq_global, centres=centres, n_elite=s.acq_elite,
                n_children=s.acq_children, rounds=s.acq_rounds, scale=s.acq_step, shrink=s.acq_shrink,
            )
            return x
        init = None
        if centres is not None:
            init = np.clip(centres + 0.05 * self.rng.standard_normal(centres.shape), -1.0, 1.0)
        x, _, _ = pso_minimize(
            fun, -ones, ones, self.rng,
            swarm=s.swarm, iterations=s.pso_iterations, init=init,
            patience=s.pso_patience, tol=s.pso_tol * max(dF, 1e-300),
        )
        return x
