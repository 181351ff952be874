"""calib's GLIS against the reference glis package 2.0.2 (the oracle).

The package's acquisition is numba-compiled; its ``py_func`` (the same code, uncompiled)
keeps these tests free of a compile step.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
from scipy.optimize import minimize

solvers = pytest.importorskip("glis.solvers")
rbf = pytest.importorskip("glis.rbf")

from calib.optim.base import run
from calib.optim.glis import GLIS, GLISSettings
from calib.optim.surrogate import acquisition, rbf_fit, rbf_predict


def _package_problem(n: int, eps: float, delta: float, alpha: float):
    return solvers.GLIS(
        bounds=(-np.ones(n), np.ones(n)), n_initial_random=2 * n, rbf_epsil=eps,
        delta=delta, alpha=alpha, display=0,
    )


def _package_acquisition(prob, Xs, F, W, xs, kernel, eps, delta, alpha):
    N = len(F)
    dF = np.float64(F.max() - F.min())
    feasible = np.ones(N, dtype=bool)
    return solvers.facquisition.py_func(
        xs, Xs, F, Xs, F, 1, kernel(Xs, xs, eps), W, delta, dF, 0.0, 0.0, False,
        float(N), 100.0, alpha, 0.0, False, False, feasible, feasible, feasible,
        np.array(1000.0), np.zeros(N), 0.0, F.copy(),
    )


@pytest.mark.parametrize("kind,kernel", [("inverse_quadratic", rbf.inverse_quadratic), ("gaussian", rbf.gaussian)])
def test_surrogate_and_acquisition_equal_the_package(kind, kernel):
    rng = np.random.default_rng(0)
    n, N, eps, delta, alpha = 3, 9, 0.7, 0.4, 1.0
    Xs = rng.uniform(-1, 1, (N, n))
    F = np.sum(Xs**2, axis=1) * 10.0 + rng.normal(size=N)
    prob = _package_problem(n, eps, delta, alpha)
    M = np.array([[kernel(Xs[i], Xs[j], eps) for j in range(N)] for i in range(N)])
    W = prob.get_rbf_weights(F, M)

    model = rbf_fit(Xs, F, eps=eps, kind=kind, svd_tol=prob.svdtol)
    np.testing.assert_allclose(model.coef, W, rtol=1e-8, atol=1e-10)

    Q = np.vstack([rng.uniform(-1, 1, (20, n)), Xs[:2]])  # includes two samples
    ours = acquisition(Q, model, F, delta, alpha, exploration_weights="inverse", uncertainty_weights="exp")
    theirs = np.array([_package_acquisition(prob, Xs, F, W, q, kernel, eps, delta, alpha) for q in Q])
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rbf_predict(model, Q[:5]), [float(kernel(Xs, q, eps) @ W) for q in Q[:5]], rtol=1e-9)


def test_scaling_matches_the_package():
    lower, upper = np.array([-2.0, 0.0, 10.0]), np.array([3.0, 1.0, 30.0])
    prob = solvers.GLIS(bounds=(lower, upper), display=0)
    ours = GLIS(lower, upper, seed=0)
    x = np.array([0.5, 0.25, 12.0])
    np.testing.assert_allclose(ours.to_scaled(x), (x - prob.d0) / prob.dd)


def _sphere_values(X: np.ndarray) -> np.ndarray:
    X = np.atleast_2d(X)
    return np.sum((X - np.array([0.7, -1.2])) ** 2, axis=1) + 0.5 * np.sin(3 * X[:, 0])


def _shifted_sphere(x: np.ndarray) -> float:
    return float(_sphere_values(x)[0])


def test_optimisation_quality_comparable_to_the_package(monkeypatch):
    # Uncompiled acquisition: numba's compile would cost more than these short runs.
    monkeypatch.setattr(solvers, "facquisition", solvers.facquisition.py_func)
    lower, upper = -2.0 * np.ones(2), 2.0 * np.ones(2)
    budget, seeds = 25, range(3)
    ours, theirs = [], []
    for seed in seeds:
        r = run(GLIS(lower, upper, seed, settings=GLISSettings(delta=0.5, exploration_weights="inverse")),
                _shifted_sphere, budget)
        ours.append(r.best_f)
        np.random.seed(seed)  # the package draws from numpy's global RNG (pyswarm, pyDOE)
        prob = solvers.GLIS(bounds=(lower, upper), delta=0.5, display=0, PSOiters=200)
        with contextlib.redirect_stdout(io.StringIO()):
            prob.solve(lambda x: np.float64(_shifted_sphere(x)), budget)
        theirs.append(float(prob.fbest))
    g = np.linspace(-2, 2, 401)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    start = grid[np.argmin(_sphere_values(grid))]
    f_star = minimize(_shifted_sphere, start, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12}).fun
    gap_ours = np.median(ours) - f_star
    gap_theirs = np.median(theirs) - f_star
    # Both get within a few thousandths of the minimum in 25 evaluations; calib at most 2x further.
    assert gap_theirs < 0.02
    assert gap_ours <= 2.0 * gap_theirs + 1e-3, (f_star, ours, theirs)


def _rosenbrock(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))


@pytest.mark.slow
def test_default_glis_reaches_the_package_on_rosenbrock(monkeypatch):
    # calib's defaults (LOO width, log surrogate) against the package's on the problem the papers
    # use, with the papers' delta for it; seed k of each is paired. The package's PSO is capped
    # at 200 iterations (it stops earlier on most proposals) to keep the test short.
    monkeypatch.setattr(solvers, "facquisition", solvers.facquisition.py_func)
    lower, upper = -2.5 * np.ones(2), 2.5 * np.ones(2)
    budget = 25
    ours, theirs = [], []
    for seed in range(3):
        ours.append(run(GLIS(lower, upper, seed, settings=GLISSettings(delta=0.1)), _rosenbrock, budget).best_f)
        np.random.seed(seed)  # the package draws from numpy's global RNG (pyswarm, pyDOE)
        prob = solvers.GLIS(bounds=(lower, upper), delta=0.1, display=0, PSOiters=200)
        with contextlib.redirect_stdout(io.StringIO()):
            prob.solve(lambda x: np.float64(_rosenbrock(x)), budget)
        theirs.append(float(prob.fbest))
    ours, theirs = np.array(ours), np.array(theirs)
    assert np.median(ours) <= np.median(theirs), (ours, theirs)
    assert np.sum(ours <= theirs) >= 2, (ours, theirs)
