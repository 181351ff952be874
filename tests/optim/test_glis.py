"""calib's GLIS: ask/tell contract, initial design, warm start, failures, settings."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from calib.errors import ConfigError
from calib.optim.base import run
from calib.optim.glis import GLIS, GLISSettings, maximin_lhs
from calib.optim.surrogate import sq_distances

LOWER = np.array([-2.0, 0.0, 5.0])
UPPER = np.array([2.0, 1.0, 25.0])


def bowl(x: np.ndarray) -> float:
    u = (np.asarray(x) - LOWER) / (UPPER - LOWER)
    return float(np.sum((u - np.array([0.3, 0.8, 0.6])) ** 2))


def test_run_equals_manual_ask_tell_loop():
    budget = 14
    auto = run(GLIS(LOWER, UPPER, seed=7), bowl, budget)
    manual = GLIS(LOWER, UPPER, seed=7)
    for _ in range(budget):
        x = manual.ask()
        manual.tell(x, bowl(x))
    np.testing.assert_array_equal(auto.X, manual.history.X)
    np.testing.assert_array_equal(auto.F, manual.history.F)


def test_seeded_and_independent_of_the_global_rng():
    state = np.random.get_state()
    a = run(GLIS(LOWER, UPPER, seed=3), bowl, 10)
    np.random.seed(123)  # must not matter
    b = run(GLIS(LOWER, UPPER, seed=3), bowl, 10)
    c = run(GLIS(LOWER, UPPER, seed=4), bowl, 10)
    np.testing.assert_array_equal(a.X, b.X)
    assert not np.allclose(a.X[:6], c.X[:6])
    np.random.set_state(state)


def test_initial_design_is_a_latin_hypercube_of_2n_points():
    g = GLIS(LOWER, UPPER, seed=0)
    design = g.initial_design
    assert design.shape == (6, 3)
    U = (design - LOWER) / (UPPER - LOWER)
    for j in range(3):
        # One point per stratum [k/6, (k+1)/6) in every coordinate.
        assert sorted(np.floor(U[:, j] * 6).astype(int)) == list(range(6))


def test_maximin_lhs_beats_a_single_draw():
    rng = np.random.default_rng(0)
    from scipy.spatial.distance import pdist
    from scipy.stats import qmc

    best = maximin_lhs(10, 2, np.random.default_rng(1), iterations=30)
    singles = [pdist(qmc.LatinHypercube(d=2, rng=rng).random(10)).min() for _ in range(30)]
    assert pdist(best).min() >= np.median(singles)


def test_x0_points_come_first_and_fill_the_design():
    x0 = np.array([[0.0, 0.5, 10.0], [1.0, 0.2, 20.0]])
    g = GLIS(LOWER, UPPER, seed=0, x0=x0, settings=GLISSettings(n_initial=4))
    asked = []
    for _ in range(4):
        x = g.ask()
        asked.append(x)
        g.tell(x, bowl(x))
    np.testing.assert_array_equal(np.array(asked[:2]), x0)
    assert len(g.initial_design) == 4


def test_warm_start_from_one_point_then_proposes():
    x0 = np.array([0.0, 0.5, 15.0])
    g = GLIS(LOWER, UPPER, seed=0, x0=x0, settings=GLISSettings(n_initial=1))
    r = run(g, bowl, 12)
    np.testing.assert_array_equal(r.X[0], x0)
    assert r.best_f < bowl(x0)


def test_finds_the_minimum_of_a_bowl():
    r = run(GLIS(LOWER, UPPER, seed=1, settings=GLISSettings(delta=0.5)), bowl, 30)
    assert r.best_f < 5e-3
    assert np.all(r.X >= LOWER) and np.all(r.X <= UPPER)
    # Proposals are new points, not repeats of samples.
    Xs = (r.X - LOWER) / (UPPER - LOWER)
    d2 = sq_distances(Xs, Xs) + np.eye(len(Xs))
    assert d2.min() > 1e-12


def test_incremental_distance_matrix_equals_a_fresh_one():
    g = GLIS(LOWER, UPPER, seed=2)
    run(g, bowl, 11)
    Xs = g.to_scaled(g.history.X)
    np.testing.assert_allclose(g._D2, sq_distances(Xs, Xs), atol=1e-12)


def test_failures_are_penalised_and_kept():
    def sometimes_nan(x: np.ndarray) -> float:
        return float("nan") if x[0] > 1.0 else bowl(x)

    r = run(GLIS(LOWER, UPPER, seed=5), sometimes_nan, 20)
    assert r.n_failed > 0
    assert all(r.reasons[i] == "objective returned nan" for i in np.flatnonzero(~r.ok))
    finite = r.raw[r.ok]
    assert np.all(r.F[~r.ok] > finite.max())
    assert np.all(np.isfinite(r.F))
    assert r.best_x[0] <= 1.0 and r.best_f == pytest.approx(finite.min())


def test_loo_selects_eps_from_the_grid():
    s = GLISSettings(eps_selection="loo", eps=1.0, eps_factors=(0.5, 1.0, 2.0), ridge_values=(1e-3,))
    g = GLIS(LOWER, UPPER, seed=0, settings=s)
    run(g, bowl, 12)
    assert g.eps_ in (0.5, 1.0, 2.0)
    assert g.ridge_ in (0.0, 1e-3)


def test_loo_reselects_on_a_geometric_schedule(monkeypatch):
    import calib.optim.glis as glis_module

    sizes = []
    real = glis_module.select_eps

    def spy(d2, F, *args, **kw):
        sizes.append(len(F))
        return real(d2, F, *args, **kw)

    monkeypatch.setattr(glis_module, "select_eps", spy)
    run(GLIS(LOWER, UPPER, seed=0, settings=GLISSettings(eps_selection="loo", loo_growth=0.5)), bowl, 30)
    assert sizes[0] == 6
    assert all(b >= 1.5 * a for a, b in itertools.pairwise(sizes))
    assert sizes == [6, 9, 14, 21]


@pytest.mark.parametrize("method", ["search", "pso"])
def test_both_acquisition_minimisers_work(method):
    s = GLISSettings(acq_method=method, pso_iterations=40, delta=0.5)
    r = run(GLIS(LOWER, UPPER, seed=0, settings=s), bowl, 20)
    assert r.best_f < 0.05


def test_proposal_minimises_the_acquisition_better_than_random_points():
    g = GLIS(LOWER, UPPER, seed=0)
    run(g, bowl, 8)
    x = g.ask()
    a_x = g.acquisition_values(g.to_scaled(x[None, :]))[0]
    rand = np.random.default_rng(9).uniform(-1, 1, (2000, 3))
    assert a_x <= g.acquisition_values(rand).min() + 1e-9


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("rbf", "cubic", "rbf must be one of"),
        ("eps", 0.0, "eps must be > 0"),
        ("delta", -1.0, "delta must be >= 0"),
        ("n_initial", 0, "n_initial must be"),
        ("eps_selection", "cv", "eps_selection"),
        ("exploration_weights", "gauss", "exploration_weights"),
        ("acq_method", "lbfgs", "acq_method"),
        ("eps_factors", (), "eps_factors"),
        ("transform", "sqrt", "transform must be"),
        ("log_offset", 0.0, "log_offset must be"),
        ("ridge_values", "1e-6,1e-3", "ridge_values must be a sequence of numbers"),
    ],
)
def test_bad_settings_are_rejected(field, value, match):
    with pytest.raises(ConfigError, match=match):
        GLISSettings(**{field: value})


def test_settings_are_frozen_and_documented():
    s = GLISSettings()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.eps = 2.0  # type: ignore[misc]
    import inspect

    source = inspect.getsource(GLISSettings)
    for f in dataclasses.fields(GLISSettings):
        assert f'{f.name}:' in source and '"""' in source.split(f"{f.name}:")[1].split("\n")[1], f.name


def test_bad_box_and_x0_are_rejected():
    with pytest.raises(ConfigError, match="lower"):
        GLIS([0.0, 1.0], [1.0, 1.0])
    with pytest.raises(ConfigError, match="outside the box"):
        GLIS(LOWER, UPPER, x0=[5.0, 0.5, 10.0])
    with pytest.raises(ConfigError, match="shape"):
        GLIS(LOWER, UPPER, x0=[0.0, 0.5])


def test_log_transform_keeps_the_order_and_ignores_shift_and_scale_of_f():
    rng = np.random.default_rng(0)
    F = np.exp(rng.uniform(0, 12, 25))  # values spanning five decades

    def surrogate(values):
        g = GLIS(LOWER, UPPER, seed=0, settings=GLISSettings(transform="log"))
        for v in values:
            g.tell(rng.uniform(LOWER, UPPER), v)
        return g.surrogate_values()

    base = surrogate(F)
    np.testing.assert_array_equal(np.argsort(base), np.argsort(F))
    # log(f - min + tau) with tau tied to the spread: adding c cancels, scaling by a adds log a.
    np.testing.assert_allclose(surrogate(F - 5e3), base, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(surrogate(3.0 * F), base + np.log(3.0), rtol=1e-9, atol=1e-9)
    # The bottom is resolved: the two best samples differ by more than the raw range would suggest.
    lo = np.sort(base)[:2]
    assert (lo[1] - lo[0]) / (base.max() - base.min()) > (np.sort(F)[1] - F.min()) / (F.max() - F.min())


def test_defaults_choose_the_width_by_loo_on_log_values():
    s = GLISSettings()
    assert (s.eps_selection, s.transform) == ("loo", "log")


def test_no_transform_interpolates_f_itself():
    g = run(GLIS(LOWER, UPPER, seed=1), bowl, 8)
    opt = GLIS(LOWER, UPPER, seed=1, settings=GLISSettings(transform="none"))
    for x, f in zip(g.X, g.F):
        opt.tell(x, f)
    np.testing.assert_array_equal(opt.surrogate_values(), g.F)
