"""Contract tests over every optimiser, and what each baseline promises."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import ConfigError, SimulationError
from calib.optim import make_optimizer, optimizer_names, run
from calib.problems.base import Evaluation

LOWER = np.array([-1.0, 0.0, 2.0])
UPPER = np.array([1.0, 4.0, 3.0])
TARGET = np.array([0.4, 1.0, 2.2])
STORED = np.array([[0.0, 1.0, 2.5], [0.5, 2.0, 2.1], [-0.5, 3.0, 2.9], [0.4, 1.0, 2.2]] * 5)


def quad(x: np.ndarray) -> float:
    u = (x - LOWER) / (UPPER - LOWER) - (TARGET - LOWER) / (UPPER - LOWER)
    return float(np.sum(u**2))


def build(name: str, seed: int = 0, **kw):
    if name == "stored":
        kw.setdefault("points", STORED)
    return make_optimizer(name, LOWER, UPPER, seed=seed, **kw)


@pytest.mark.parametrize("name", optimizer_names())
def test_budget_box_history_and_best(name):
    budget = 17
    r = run(build(name), quad, budget)
    assert r.X.shape == (budget, 3) and r.F.shape == (budget,)
    assert np.all(r.X >= LOWER) and np.all(r.X <= UPPER)
    np.testing.assert_allclose(r.F, [quad(x) for x in r.X])
    assert r.best_f == pytest.approx(r.F.min())
    np.testing.assert_array_equal(r.best_x, r.X[np.argmin(r.F)])
    assert np.all(np.diff(r.best_so_far) <= 0) and r.best_so_far[-1] == r.best_f
    assert r.settings["name"] == name


@pytest.mark.parametrize("name", optimizer_names())
def test_seeded_and_global_rng_untouched(name):
    state = np.random.get_state()
    a = run(build(name, seed=11), quad, 15)
    after = np.random.get_state()
    assert after[0] == state[0] and np.array_equal(after[1], state[1]) and after[2] == state[2]
    b = run(build(name, seed=11), quad, 15)
    np.testing.assert_array_equal(a.X, b.X)


@pytest.mark.parametrize("name", optimizer_names())
def test_manual_ask_tell_equals_run(name):
    budget = 15
    auto = run(build(name, seed=2), quad, budget)
    opt = build(name, seed=2)
    for _ in range(budget):
        x = opt.ask()
        opt.tell(x, quad(x))
    np.testing.assert_array_equal(opt.history.X, auto.X)
    if hasattr(opt, "close"):
        opt.close()


@pytest.mark.parametrize("name", ["glis", "de", "cmaes", "random", "nelder-mead"])
def test_failed_evaluations_are_data(name):
    calls = {"n": 0}

    def flaky(x: np.ndarray):
        calls["n"] += 1
        if calls["n"] % 4 == 0:
            return float("inf")
        if calls["n"] % 7 == 0:
            raise SimulationError("solver diverged", fmu="plant", time=1.5)
        if calls["n"] % 9 == 0:
            return Evaluation(20.73, ok=False, reason="early stop")
        return quad(x)

    r = run(build(name, seed=1), flaky, 30)
    assert len(r.X) == 30
    failed = np.flatnonzero(~r.ok)
    assert len(failed) >= 8
    reasons = {r.reasons[i] for i in failed}
    assert "objective returned inf" in reasons
    assert "early stop" in reasons
    assert any(s.startswith("SimulationError: solver diverged") for s in reasons)
    # Non-finite failures sit above every finite value; a finite penalty is kept as given.
    nonfinite = ~np.isfinite(r.raw)
    assert np.all(r.F[nonfinite] > r.raw[~nonfinite].max())
    assert np.all(r.F[r.raw == 20.73] == 20.73)
    assert r.ok[np.argmin(np.where(r.ok, r.F, np.inf))]
    assert r.best_f == pytest.approx(r.raw[r.ok].min())


def test_de_records_every_point_and_takes_x0_into_its_population():
    x0 = np.array([0.1, 3.0, 2.9])
    r = run(build("de", seed=0, x0=x0, popsize=5), quad, 40)
    np.testing.assert_allclose(r.X[0], x0, atol=1e-12)  # scipy rescales to [0, 1] and back
    assert len(np.unique(r.X, axis=0)) == 40
    # Population 5 * 3 = 15: the budget stops DE inside its third generation.
    assert len(r.X) == 40


def test_de_converges_with_enough_budget():
    r = run(build("de", seed=0), quad, 1500)
    assert r.best_f < 1e-4


def test_de_batch_path_evaluates_whole_generations_and_converges():
    from calib.optim.base import BudgetExhausted

    sizes, seen = [], []

    def batch(X):
        if sum(sizes) >= 1200:
            raise BudgetExhausted
        sizes.append(len(X))
        seen.append(X)
        return np.array([quad(x) for x in X])

    opt = build("de", seed=0, popsize=4)
    with pytest.raises(BudgetExhausted):
        opt.drive_batch(batch, 1200)
    assert set(sizes) == {12}  # population 4 * 3, one batch per generation
    X = np.vstack(seen)
    assert np.all(X >= LOWER) and np.all(X <= UPPER)
    assert min(quad(x) for x in X) < 1e-4
    # A small budget shrinks the population (10 * 3 -> 5 * 3) so that it still sees generations,
    # and DE asks for at least the budget (the caller's log stops it there).
    sizes.clear()
    build("de", seed=0).drive_batch(batch, 30)
    assert set(sizes) == {15} and sum(sizes) >= 30


@pytest.mark.parametrize("dim", [1, 2, 3, 4])
def test_de_too_small_budget_names_the_budget_that_works(dim):
    import re

    from calib.errors import ConfigError

    lower, upper = np.zeros(dim), np.ones(dim)

    def batch(X):
        return np.sum(X ** 2, axis=1)

    with pytest.raises(ConfigError, match="too small for DE") as err:
        make_optimizer("de", lower, upper, seed=0).drive_batch(batch, 2)
    needed = int(re.search(r"needs >= (\d+)", str(err.value)).group(1))
    # The budget the message names is accepted, and one less is refused: the message tells the truth.
    make_optimizer("de", lower, upper, seed=0).drive_batch(batch, needed)
    with pytest.raises(ConfigError, match=f"budget {needed - 1} is too small"):
        make_optimizer("de", lower, upper, seed=0).drive_batch(batch, needed - 1)


def test_cmaes_starts_at_the_mean_of_x0():
    pts = np.array([[0.0, 1.0, 2.5], [0.4, 3.0, 2.7]])
    opt = build("cmaes", seed=0, x0=pts, sigma0=1e-4)
    X = np.array([opt.ask() for _ in range(opt._es.popsize)])
    np.testing.assert_allclose(X, np.tile(pts.mean(axis=0), (len(X), 1)), atol=1e-2)


def test_cmaes_converges():
    r = run(build("cmaes", seed=0), quad, 400)
    assert r.best_f < 1e-6


def test_cmaes_asks_past_its_population_only_after_tell():
    opt = build("cmaes", seed=0, popsize=4)
    for _ in range(4):
        opt.ask()
    with pytest.raises(ConfigError, match="tell the values"):
        opt.ask()


def test_nelder_mead_converges_and_restarts_within_budget():
    r = run(build("nelder-mead", seed=0, x0=np.array([0.0, 2.0, 2.5])), quad, 400)
    np.testing.assert_array_equal(r.X[0], [0.0, 2.0, 2.5])
    assert r.best_f < 1e-8
    assert len(r.X) == 400


def test_nelder_mead_without_restart_stops_early_in_ask_tell():
    opt = build("nelder-mead", seed=0, restart=False, xatol=1e-3, fatol=1e-3)
    with pytest.raises(ConfigError, match="ended its own search"):
        for _ in range(10_000):
            x = opt.ask()
            opt.tell(x, quad(x))
    assert 10 < len(opt.history) < 10_000


def test_random_lhs_blocks_are_stratified():
    r = run(build("random", seed=0, method="lhs", block=8), quad, 8)
    U = (r.X - LOWER) / (UPPER - LOWER)
    for j in range(3):
        assert sorted(np.floor(U[:, j] * 8).astype(int)) == list(range(8))


def test_stored_evaluates_in_order_and_refuses_a_larger_budget():
    r = run(build("stored"), quad, 6)
    np.testing.assert_array_equal(r.X, STORED[:6])
    assert r.best_f == pytest.approx(0.0)
    with pytest.raises(ConfigError, match="can propose 20 points, budget is 21"):
        run(build("stored"), quad, 21)
    with pytest.raises(ConfigError, match="candidate points"):
        make_optimizer("stored", LOWER, UPPER)
    with pytest.raises(ConfigError, match="not both"):
        make_optimizer("stored", LOWER, UPPER, x0=STORED, points=STORED)


def test_glis_beats_random_search_on_a_quadratic():
    glis = [run(build("glis", seed=s, delta=0.5), quad, 25).best_f for s in range(3)]
    rand = [run(build("random", seed=s), quad, 25).best_f for s in range(3)]
    assert np.median(glis) < 0.1 * np.median(rand)


@pytest.mark.parametrize("name", ["de", "nelder-mead"])
def test_driven_optimiser_in_ask_tell_mode_stops_its_thread_on_close(name):
    with build(name, seed=0) as opt:
        for _ in range(5):
            x = opt.ask()
            opt.tell(x, quad(x))
        with pytest.raises(ConfigError, match="tell the value"):
            opt.ask()
            opt.ask()
        thread = opt._thread
        assert thread.is_alive()
    assert not thread.is_alive()
    assert len(opt.history) == 5
