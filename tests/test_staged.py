"""The staged Meta-GLIS: the switching rule, the exact stored points of stage 1, the local stage 3.

The problem: a quadratic on [0, 1]^3 whose minimiser c lies off the decoder's line (a real PCA
embedding with hand-set arrays), so the latent search has a floor above min f = 0; the stored
optima are points near c, as training plants' optima near the new plant's would be.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.calibrate import MetaGLIS, MetaGLISSettings, latent_design
from calib.embed.pca import PCAEmbedding, PCASettings
from calib.errors import ConfigError
from calib.optim.base import run
from calib.space import Space
from calib.staged import StagedMetaGLIS, StageRule, local_step, parse_stages, stored_points
from calib.stored import StoredOptima

C = np.array([0.62, 0.71, 0.33])


def objective(x: np.ndarray) -> float:
    return float(np.sum((np.asarray(x) - C) ** 2))


@pytest.fixture(scope="module")
def embedding() -> PCAEmbedding:
    """z in [0, 1] -> (z, 0.5, 0.5): its best point (0.62, 0.5, 0.5) has f = 0.0765."""
    emb = PCAEmbedding(PCASettings(latent_dim=1))
    emb.x_space_ = Space.box(["a", "b", "c"], np.zeros(3), np.ones(3))
    emb.mean_ = np.array([0.5, 0.5, 0.5])
    emb.components_ = np.array([[1.0], [0.0], [0.0]])
    emb.score_min_, emb.score_max_ = np.array([-0.5]), np.array([0.5])
    return emb


LATENT_FLOOR = (0.71 - 0.5) ** 2 + (0.5 - 0.33) ** 2


@pytest.fixture(scope="module")
def stored() -> StoredOptima:
    """Eight training plants (theta in [0, 1]); plant i's optimum is c plus an offset growing with
    its distance to theta = 0.5, so the nearest plants have the best points."""
    thetas = np.linspace(0.0, 1.0, 8)[:, None]
    offsets = np.array([[0.3, -0.3, 0.3], [0.15, 0.3, -0.15]])
    best = np.array([np.clip(C + (0.5 + abs(t - 0.5)) * offsets[i % 2], 0, 1) for i, t in enumerate(thetas[:, 0])])
    return StoredOptima(thetas, best[None], Space.box(["t"], [0.0], [1.0]))


def settings(**changes) -> MetaGLISSettings:
    base = dict(stages="stored+latent+local", budget=40, n_initial=3, n_stored=3, initial="data", delta=0.5,
                rbf_epsilon=1.0, seed=2, stored_points="nearest",
                patience=3, min_gain=0.01, latent_share=0.5, local_step=0.1, local_scale=1.0)
    return MetaGLISSettings(**{**base, **changes})


def staged_run(embedding, stored, s=None, theta=0.5):
    opt = StagedMetaGLIS(embedding, s or settings(), stored, np.array([theta]))
    return opt, run(opt, objective, (s or settings()).budget)


def test_stages_are_parsed_in_their_order():
    assert parse_stages("stored+latent+local") == ("stored", "latent", "local")
    assert parse_stages("latent") == ("latent",)
    with pytest.raises(ConfigError, match="order"):
        parse_stages("latent+stored")
    with pytest.raises(ConfigError, match="subset"):
        parse_stages("stored+global")
    with pytest.raises(ConfigError, match="stages"):
        MetaGLISSettings(stages="local+local")


def test_rule_ends_the_latent_stage_on_patience_or_its_share():
    rule = StageRule(n_stored=6, patience=3, min_gain=0.1, latent_share=0.5)
    assert rule.latent_cap(100) == 47 and rule.latent_cap(7) == 1 and rule.latent_cap(6) == 0
    assert not rule.latent_done(stalled=2, used=10, budget=100)
    assert rule.latent_done(stalled=3, used=10, budget=100)
    assert rule.latent_done(stalled=0, used=47, budget=100)
    # A gain is a fall of more than min_gain of (median - best): 10 -> 9.5 with median 15 is not.
    values = np.array([10.0, 15.0, 20.0])
    assert not StageRule.gained(10.0, 9.5, values, 0.1)
    assert StageRule.gained(10.0, 9.4, values, 0.1)
    assert not StageRule.gained(10.0, np.nan, values, 0.1)


def stages_of(res) -> np.ndarray:
    return np.array([res.extra[i]["stage"] for i in range(len(res.F))])


def test_stage_one_evaluates_the_exact_stored_optima_nearest_first(embedding, stored):
    opt, res = staged_run(embedding, stored)
    expected = stored.ordered_for(np.array([0.5]))[:3]
    # The start alternates the exact stored optima (stage 1) with the latent design (stage 2).
    assert list(stages_of(res)[:6]) == [1, 2, 1, 2, 1, 2]
    one = stages_of(res) == 1
    np.testing.assert_array_equal(res.X[one], expected)
    # Not their decodings: the decoder moves each of them off the line's points.
    assert not np.allclose(embedding.decode(embedding.encode(expected)), expected)
    # The latent GLIS was told the encodings with the values the exact points got.
    np.testing.assert_allclose(opt._glis.history.X[:6][one[:6], 0], embedding.encode(expected)[:, 0])
    np.testing.assert_array_equal(opt._glis.history.F[:6][one[:6]], res.F[:6][one[:6]])
    # Without interleaving the stored points come first.
    _, res = staged_run(embedding, stored, settings(interleave=False))
    assert list(stages_of(res)[:6]) == [1, 1, 1, 2, 2, 2]
    np.testing.assert_array_equal(res.X[:3], expected)


def test_stage_switches_follow_the_rule(embedding, stored):
    s = settings(local_patience=4)
    opt, res = staged_run(embedding, stored, s)
    stages = stages_of(res)
    start = len(opt._start)  # 3 stored points and the latent design points that differ from them
    assert {1, 2, 3} <= set(stages) and opt.switches[3] > start
    # Replay the rule after the start: the latent stage hands over to the local one after
    # `patience` experiments without a gain, and the local one back after `local_patience`.
    stalled, local_stalled, used = 0, 0, 0
    for i in range(start, len(stages) - 1):
        gained = StageRule.gained(float(np.min(res.raw[:i])), res.raw[i], res.raw[:i], s.min_gain)
        if stages[i] == 2:
            used += 1
            stalled = 0 if gained else stalled + 1
            expected = 3 if opt.rule.latent_done(stalled, used, s.budget) else 2
        else:
            local_stalled = 0 if gained else local_stalled + 1
            expected = 2 if local_stalled >= s.local_patience and used < opt.rule.latent_cap(s.budget) else 3
        if stages[i] == 2 and expected == 3:
            local_stalled = 0
        if stages[i] == 3 and expected == 2:
            stalled = 0
        assert stages[i + 1] == expected, i


def test_stage_three_stays_in_the_box_and_goes_below_the_latent_floor(embedding, stored):
    opt, res = staged_run(embedding, stored)
    local = stages_of(res) == 3
    assert np.all((res.X >= 0) & (res.X <= 1))
    before = res.raw[~local].min()
    assert before > 0.03  # the stored optima and the latent line stop short of c
    assert res.raw[local].min() < 0.5 * min(before, LATENT_FLOOR)


def test_stages_without_the_latent_search(embedding, stored):
    # Stage 1 alone is the stored-optima list, to its end; stage 1 then 3 skips the latent space.
    opt = StagedMetaGLIS(embedding, settings(stages="stored", budget=8), stored, np.array([0.5]))
    assert opt.capacity == 8
    res = run(opt, objective, 8)
    np.testing.assert_array_equal(res.X, stored.ordered_for(np.array([0.5])))
    opt, res = staged_run(embedding, stored, settings(stages="stored+local", budget=15))
    assert [res.extra[i]["stage"] for i in range(15)] == [1] * 3 + [3] * 12


def test_latent_stage_alone_is_the_unstaged_meta_glis(embedding, stored):
    s = settings(stages="latent", budget=12)
    theta = np.array([0.5])
    z0 = latent_design(embedding, stored, s.n_initial, s.initial, s.seed, theta)
    old = run(MetaGLIS(embedding, s, z0=z0), objective, 12)
    _, new = staged_run(embedding, stored, s)
    np.testing.assert_array_equal(old.X, new.X)


def test_staged_runs_are_seeded(embedding, stored):
    a = staged_run(embedding, stored)[1]
    b = staged_run(embedding, stored)[1]
    c = staged_run(embedding, stored, settings(seed=3))[1]
    np.testing.assert_array_equal(a.X, b.X)
    assert not np.array_equal(a.X, c.X)


def test_representative_stored_points_need_no_theta(embedding, stored):
    X = stored_points(embedding, stored, 3, "data", 0, None)
    assert len(X) == 3 and all(any(np.array_equal(x, b) for b in stored.best_x[0]) for x in X)
    with pytest.raises(ConfigError, match="needs the plant's theta"):
        stored_points(embedding, stored, 3, "nearest", 0, None)
    with pytest.raises(ConfigError, match="meta-dataset"):
        stored_points(embedding, StoredOptima.empty(1, 3), 3, "nearest", 0, np.array([0.5]))


def test_local_step_is_the_distance_to_the_nearest_good_point():
    lower, upper = np.zeros(2), np.array([1.0, 10.0])
    X = np.array([[0.5, 5.0], [0.6, 5.0], [0.5, 7.0], [0.5, 5.0]])
    # Nearest other point: 0.1 along the first variable, RMS per variable 0.1 / sqrt(2).
    assert local_step(X, X[0], lower, upper, 0.5, 1.0) == pytest.approx(0.5 * 0.1 / np.sqrt(2))
    assert local_step(X, X[0], lower, upper, 0.5, 0.01) == 0.01
    assert local_step(X[[0, 3]], X[0], lower, upper, 0.5, 0.02) == 0.02  # no other point: the largest step
    assert local_step(np.array([[0.5, 5.0], [0.5, 5.0 + 1e-9]]), X[0], lower, upper, 0.5, 0.02) == 1e-4


def test_stored_then_local_backs_off_from_the_stored_list_once_it_stops_paying(embedding, stored):
    """stages 'stored+local': stage 1 until `stored_patience` stored points in a row brought no
    gain; then local steps, with the next stored point after 1, 2, 4, ... of them (the wait
    doubling after each stored point without a gain, back to 1 after one with a gain), the stored
    points staying the list in order."""
    theta = np.array([0.5])
    s = settings(stages="stored+local", budget=30, n_stored=8, stored_patience=2)
    opt, res = staged_run(embedding, stored, s)
    stages = [res.extra[i]["stage"] for i in range(s.budget)]
    f = res.raw
    stalled, end = 0, None
    for i in range(1, 8):
        stalled = 0 if StageRule.gained(f[:i].min(), f[i], f[:i], s.min_gain) else stalled + 1
        if stalled == 2:
            end = i + 1
            break
    assert end is not None and end < 8  # the nearest plants are best here: the list stops paying
    assert stages[:end] == [1] * end
    # Replay the back-off on the values the run got.
    wait, since, left, expected = 1, 0, 8 - end, []
    for i in range(end, s.budget):
        if left and since >= wait:
            expected.append(1)
            left, since = left - 1, 0
            gained = StageRule.gained(f[:i].min(), f[i], f[:i], s.min_gain)
            wait = 1 if gained else 2 * wait
        else:
            expected.append(3)
            since += 1
    assert stages[end:] == expected and stages.count(1) < 8 + 1
    ordered = stored.ordered_for(theta)
    np.testing.assert_array_equal(res.X[np.array(stages) == 1], ordered[: stages.count(1)])
    # Without a patience the whole list comes first; with a latent stage the patience is unused.
    _, whole = staged_run(embedding, stored, settings(stages="stored+local", budget=12, n_stored=8, stored_patience=None))
    assert [whole.extra[i]["stage"] for i in range(12)] == [1] * 8 + [3] * 4
    _, latent = staged_run(embedding, stored, settings(n_stored=3, stored_patience=1))
    assert [latent.extra[i]["stage"] for i in range(6)] == [1, 2, 1, 2, 1, 2]


def test_recombination_weights_the_best_points_most():
    from calib.staged import recombination

    X = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    w = np.log(3.5) - np.log([1.0, 2.0, 3.0])
    np.testing.assert_allclose(recombination(X), (w / w.sum()) @ X)
    assert recombination(X)[0] < 1 / 3  # the first (best) row weighs more than the others
    np.testing.assert_array_equal(recombination(X[:1]), X[0])


def test_stage_three_first_tries_the_weighted_mean_of_the_best_points(embedding, stored):
    from calib.staged import recombination

    s = settings(stages="stored+local", budget=12, n_stored=6, stored_patience=None, recombine=3)
    opt, res = staged_run(embedding, stored, s)
    stages = stages_of(res)
    assert list(stages[:7]) == [1] * 6 + [3]
    best3 = res.X[:6][np.argsort(res.raw[:6], kind="stable")[:3]]
    np.testing.assert_allclose(res.X[6], recombination(best3))
    # The stored optima lie on both sides of c: their mean is closer to it than any of them.
    assert res.raw[6] < res.raw[:6].min()
    # CMA-ES then starts from the best point: the recombined one.
    np.testing.assert_allclose(opt._local.x0[0], res.X[6])
    _, plain = staged_run(embedding, stored, replace(s, recombine=0))
    np.testing.assert_array_equal(plain.X[:6], res.X[:6])
    assert not np.allclose(plain.X[6], res.X[6])



def stopping(radius: float, evaluation: bool = False):
    """The objective, with every experiment farther than ``radius`` from c stopping early (as a
    closed loop that loses its cart reports it: a value, and a stop reason; with ``evaluation``,
    as a factory's Evaluation says it: a success with a reason)."""
    from calib.optim.base import Outcome
    from calib.problems.base import Evaluation

    def f(x):
        far = np.linalg.norm(np.asarray(x) - C) > radius
        value = objective(x) + (10.0 if far else 0.0)
        if evaluation:
            return Evaluation(value, True, "left the safe set" if far else "")
        return Outcome(value, True, "", {"stop_reason": "output_limit" if far else ""})
    return f


def test_a_stored_list_that_does_not_transfer_hands_over_to_the_latent_search(embedding, stored):
    """stored+local with the transfer check: when no experiment of stage 1 completed (each stopped
    early), the latent search runs next, told the tried points' encodings, then the local search;
    when one did, the run is the one without the check."""
    s = settings(stages="stored+local", budget=30, n_stored=8, stored_patience=2, transfer_check=True)
    theta = np.array([0.5])
    # Every stored point lies more than 0.15 from c: each of them stops early.
    assert (np.linalg.norm(stored.ordered_for(theta) - C, axis=1) > 0.15).all()
    opt = StagedMetaGLIS(embedding, s, stored, theta)
    res = run(opt, stopping(0.15), s.budget)
    stages = list(stages_of(res))
    n1 = opt.fell_back
    assert n1 is not None and 2 < n1 < 8 and stages[:n1] == [1] * n1
    assert stages[n1] == 2 and set(stages[n1:]) == {2, 3} and stages.index(3) > n1
    # GLIS was told the tried stored points' encodings with the values the exact points got.
    told = opt._glis.history
    np.testing.assert_allclose(told.X[:n1], np.clip(embedding.encode(res.X[:n1]), 0, 1))
    np.testing.assert_array_equal(told.raw[:n1], res.raw[:n1])
    # A factory that says so in its Evaluation's reason (no stop_reason of its own) hands over alike.
    said = StagedMetaGLIS(embedding, s, stored, theta)
    told = run(said, stopping(0.15, evaluation=True), s.budget)
    assert said.fell_back == n1 and np.array_equal(told.X, res.X)
    # One completed stored experiment (the nearest point is within 0.5 of c): no hand-over, and
    # the same run as without the check.
    kept = StagedMetaGLIS(embedding, s, stored, theta)
    same = run(kept, stopping(0.5), s.budget)
    unchecked = run(StagedMetaGLIS(embedding, replace(s, transfer_check=False), stored, theta), stopping(0.5), s.budget)
    assert kept.fell_back is None and 2 not in stages_of(same)
    np.testing.assert_array_equal(same.X, unchecked.X)
    # Without the check, a stored list that never completes is refined locally all the same.
    blind = run(StagedMetaGLIS(embedding, replace(s, transfer_check=False), stored, theta), stopping(0.15), s.budget)
    assert 2 not in stages_of(blind)


def test_settings_written_before_the_transfer_check_run_without_it(tmp_path):
    import json

    from calib.calibrate import covered, model_settings
    from calib.validate import ValidationSettings

    (tmp_path / "metaglis.json").write_text(json.dumps({"n_stored": 5}))
    assert model_settings(tmp_path).transfer_check is False and MetaGLISSettings().transfer_check is True
    old = ValidationSettings(plants=3, budget=10, n_initial=3, initial="data", transform="log", delta_glis=0.5,
                             rbf_epsilon=0.5, stages="stored+local", meta_glis={"n_stored": 5})
    assert old.calibration().transfer_check is False
    assert "transfer_check" not in covered(old.calibration()) and covered(MetaGLISSettings())["transfer_check"] is True


def test_settings_written_before_local_method_refine_by_cmaes(tmp_path):
    import json

    from calib.calibrate import covered, model_settings
    from calib.validate import ValidationSettings

    (tmp_path / "metaglis.json").write_text(json.dumps({"n_stored": 5}))
    assert model_settings(tmp_path).local_method == "cmaes" and MetaGLISSettings().local_method == "auto"
    old = ValidationSettings(plants=3, budget=10, n_initial=3, initial="data", transform="log", delta_glis=0.5,
                             rbf_epsilon=0.5, stages="stored+local", meta_glis={"n_stored": 5})
    assert old.calibration().local_method == "cmaes"
    assert "local_method" not in covered(old.calibration()) and covered(MetaGLISSettings())["local_method"] == "auto"
    with pytest.raises(ConfigError, match="local_method must be one of"):
        MetaGLISSettings(local_method="bfgs")


C2 = np.array([0.62, 0.33])


def objective2(x: np.ndarray) -> float:
    return float(np.sum((np.asarray(x) - C2) ** 2))


@pytest.fixture(scope="module")
def embedding2() -> PCAEmbedding:
    """z in [0, 1] -> (z, 0.5) on [0, 1]^2: a latent line off c2 (floor 0.0289)."""
    emb = PCAEmbedding(PCASettings(latent_dim=1))
    emb.x_space_ = Space.box(["kp", "ki"], np.zeros(2), np.ones(2))
    emb.mean_ = np.array([0.5, 0.5])
    emb.components_ = np.array([[1.0], [0.0]])
    emb.score_min_, emb.score_max_ = np.array([-0.5]), np.array([0.5])
    return emb


@pytest.fixture(scope="module")
def stored2() -> StoredOptima:
    thetas = np.linspace(0.0, 1.0, 8)[:, None]
    offsets = np.array([[0.2, -0.2], [-0.15, 0.25]])
    best = np.array([np.clip(C2 + (0.5 + abs(t - 0.5)) * offsets[i % 2], 0, 1) for i, t in enumerate(thetas[:, 0])])
    return StoredOptima(thetas, best[None], Space.box(["t"], [0.0], [1.0]))


def test_two_hyperparameters_refine_with_glis_told_every_experiment(embedding2, stored2):
    """local_method 'auto' with two hyperparameters: stage 3 is GLIS in x, told every experiment,
    the stored points that come in between local steps included; it goes far below where CMA-ES
    with its small step gets."""
    from calib.optim.glis import GLIS

    s = settings(stages="stored+local", budget=20, n_stored=8, stored_patience=3, recombine=0)
    theta = np.array([0.5])
    opt = StagedMetaGLIS(embedding2, s, stored2, theta)
    res = run(opt, objective2, s.budget)
    stages = list(stages_of(res))
    first3 = stages.index(3)
    assert isinstance(opt._local, GLIS) and 1 in stages[first3:]
    np.testing.assert_array_equal(opt._local.history.X, res.X)
    np.testing.assert_array_equal(opt._local.history.raw, res.raw)
    cma = StagedMetaGLIS(embedding2, replace(s, local_method="cmaes"), stored2, theta)
    by_cma = run(cma, objective2, s.budget)
    assert not isinstance(cma._local, GLIS)
    np.testing.assert_array_equal(by_cma.X[:first3], res.X[:first3])  # the same stage 1
    assert res.raw.min() < 1e-3 < by_cma.raw.min()


def test_more_than_two_hyperparameters_keep_cmaes(embedding, stored):
    """'auto' with three hyperparameters is the CMA-ES run, point for point."""
    s = settings(stages="stored+local", budget=25, n_stored=6, stored_patience=2)
    auto = run(StagedMetaGLIS(embedding, s, stored, np.array([0.5])), objective, s.budget)
    cma = run(StagedMetaGLIS(embedding, replace(s, local_method="cmaes"), stored, np.array([0.5])), objective, s.budget)
    np.testing.assert_array_equal(auto.X, cma.X)
    assert 3 in stages_of(auto)
