"""The optimiser protocol: penalty rule, history, result, run()."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import ConfigError
from calib.optim.base import History, as_outcome, penalise, penalty_value, run
from calib.optim.baselines import RandomSearch
from calib.problems.base import Evaluation


def test_penalty_rule_closed_form():
    # worst 10, best 2: margin 10 % of the range 8.
    np.testing.assert_allclose(penalise(np.array([2.0, np.nan, 10.0, np.inf])), [2.0, 10.8, 10.0, 10.8])
    # All finite values equal: margin max(0.1 |worst|, 1).
    np.testing.assert_allclose(penalise(np.array([-50.0, np.nan])), [-50.0, -45.0])
    np.testing.assert_allclose(penalise(np.array([3.0, -np.inf])), [3.0, 4.0])
    # Nothing finite yet: every failure is 0.
    np.testing.assert_array_equal(penalise(np.array([np.nan, np.nan])), [0.0, 0.0])
    assert penalty_value(math.inf, -math.inf) == 0.0


def test_history_penalties_follow_later_values():
    h = History(1)
    h.add([0.0], float("nan"))
    h.add([1.0], 5.0)
    assert h.F[0] == pytest.approx(6.0)  # max(0.1 * 5, 1) above 5
    h.add([2.0], 105.0)
    assert h.F[0] == pytest.approx(115.0)  # re-penalised above the new worst
    assert h.penalised(float("nan")) == pytest.approx(115.0)
    assert h.ok.tolist() == [False, True, True]
    with pytest.raises(ConfigError, match="shape"):
        h.add([1.0, 2.0], 1.0)


def test_outcomes_from_floats_and_evaluations():
    assert as_outcome(1.5) == (1.5, True, "")
    raw, ok, reason = as_outcome(float("nan"))
    assert math.isnan(raw) and not ok and reason == "objective returned nan"
    assert as_outcome(Evaluation(20.73, ok=False, reason="crash")) == (20.73, False, "crash")
    assert as_outcome(Evaluation(float("inf"), ok=True))[1:] == (False, "objective returned inf")


def test_a_success_that_stopped_early_keeps_its_reason_as_the_stop_reason():
    from calib.optim.base import experiment

    # A factory's Evaluation says why it stopped early in `reason`; the record keeps it in info.
    stopped = experiment(lambda: Evaluation(4.0, True, "pole fell at 2.1 s", {"J_perf": 3.0}))
    assert stopped.ok and stopped.reason == "" and stopped.info == {"J_perf": 3.0, "stop_reason": "pole fell at 2.1 s"}
    # A closed loop's own stop_reason stands; a failure's reason stays the failure's.
    own = experiment(lambda: Evaluation(4.0, True, "output_limit: |y| > 1", {"stop_reason": "output_limit"}))
    assert own.info == {"stop_reason": "output_limit"}
    crashed = experiment(lambda: Evaluation(20.73, False, "crashed", {}))
    assert not crashed.ok and crashed.reason == "crashed" and crashed.info == {}
    assert experiment(lambda: Evaluation(1.0, True, "", {})).info == {}


def test_best_excludes_failures_even_when_their_value_is_lower():
    values = iter([3.0, Evaluation(-100.0, ok=False, reason="stopped"), 2.0, 4.0])
    r = run(RandomSearch([0.0], [1.0], seed=0), lambda x: next(values), 4)
    assert r.best_f == 2.0 and r.best_so_far.tolist() == [3.0, 3.0, 2.0, 2.0]
    assert r.best_at(1) == 3.0 and r.n_failed == 1
    with pytest.raises(ConfigError, match="k must be"):
        r.best_at(5)
    d = r.to_dict()
    assert d["ok"] == [True, False, True, True] and d["reasons"][1] == "stopped"


def test_all_failed_run_has_no_best():
    r = run(RandomSearch([0.0], [1.0], seed=0), lambda x: float("nan"), 3)
    assert r.best_f == math.inf and np.all(np.isnan(r.best_x))
    assert np.all(r.F == 0.0) and r.n_failed == 3


def test_run_rejects_a_bad_budget_and_classifies_failures():
    from calib.errors import ExperimentTimeout, FMUError

    with pytest.raises(ConfigError, match="budget"):
        run(RandomSearch([0.0], [1.0]), lambda x: 0.0, 0)

    def buggy(x):
        raise KeyError("bug")

    # Any exception of the objective is one failed experiment: recorded with its reason, search goes on.
    r = run(RandomSearch([0.0], [1.0]), buggy, 2)
    assert r.n_failed == 2 and r.reasons == ["KeyError: 'bug'"] * 2 and r.best_f == math.inf

    # A configuration error stops the run before anything is recorded.
    def broken(x):
        raise FMUError("no binary for this platform")

    opt = RandomSearch([0.0], [1.0])
    with pytest.raises(FMUError):
        run(opt, broken, 3)
    assert len(opt.history) == 0

    # A transient error is retried (bounded), every attempt counted; it fails only when it persists.
    calls = {"n": 0}

    def flaky(x):
        calls["n"] += 1
        if calls["n"] % 2:
            raise ExperimentTimeout("took 61 s > 60 s")
        return 1.0

    r = run(RandomSearch([0.0], [1.0]), flaky, 2, failure_value=50.0)
    assert r.ok.all() and [r.extra[i]["attempts"] for i in (0, 1)] == [2, 2]
    r = run(RandomSearch([0.0], [1.0]), lambda x: (_ for _ in ()).throw(ExperimentTimeout("slow")), 1,
            failure_value=50.0, retries=1)
    assert r.reasons == ["timeout: slow"] and r.F.tolist() == [50.0] and r.extra[0]["attempts"] == 2


def test_run_continues_an_optimiser_to_the_total_budget():
    opt = RandomSearch([0.0], [1.0], seed=0)
    run(opt, lambda x: float(x[0]), 3)
    r = run(opt, lambda x: float(x[0]), 5)
    assert len(r.X) == 5
    fresh = run(RandomSearch([0.0], [1.0], seed=0), lambda x: float(x[0]), 5)
    np.testing.assert_array_equal(r.X, fresh.X)


@pytest.mark.parametrize("failure_value", [math.inf, 1e9])
def test_a_bulk_record_is_the_row_by_row_record(failure_value):
    """History.add_values (a vectorised formula's population) keeps what add + penalised keep,
    failures included, whatever came before."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 3))
    raw = rng.normal(size=40) * 10
    raw[[0, 7, 8, 30]] = [np.nan, np.inf, np.nan, -np.inf]
    one, bulk = History(3, failure_value), History(3, failure_value)
    for h in (one, bulk):
        h.add(np.zeros(3), 2.5)
    by_row = []
    for x, v in zip(X, raw):
        r, _, _ = one.add(x, float(v))
        by_row.append(one.penalised(r))
    np.testing.assert_array_equal(bulk.add_values(X, raw, seconds=0.0), by_row)
    np.testing.assert_array_equal(bulk.X, one.X)
    np.testing.assert_array_equal(bulk.raw, one.raw)
    np.testing.assert_array_equal(bulk.ok, one.ok)
    np.testing.assert_array_equal(bulk.F, one.F)
    assert bulk.reasons == one.reasons and bulk.reasons[1] == "objective returned nan"
    # Later values are penalised from the same best and worst.
    assert bulk.penalised(math.nan) == one.penalised(math.nan)
    with pytest.raises(ConfigError, match="columns"):
        bulk.add_values(np.zeros((2, 4)), np.zeros(2))
