"""The numbers behind each report figure, checked against calib.bounds and closed forms."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from calib import bounds as B
from calib.report import figdata as D
from calib.report import figures as F


def _bounds(validation_dir):
    return json.loads((validation_dir / "bounds.json").read_text())


def test_ecdf_steps_band_and_lines_are_what_calib_bounds_returns(validation_dir, runs):
    ALPHA, DELTA = runs.ALPHA, runs.DELTA
    entry = _bounds(validation_dir)["meta-glis vs de"]
    psi = np.asarray(entry["psi"])
    e = D.ecdf_data(psi, ALPHA, DELTA)
    x, Fv = B.ecdf(psi)
    _, lo, hi = B.dkw_band(psi, DELTA)
    gb = B.gap_bound(psi, ALPHA, DELTA)
    np.testing.assert_array_equal(e.x, x)
    np.testing.assert_array_equal(e.F, Fv)
    np.testing.assert_array_equal(e.band_lower, lo)
    np.testing.assert_array_equal(e.band_upper, hi)
    assert e.bound == gb.bound == entry["bound"]["bound"]
    assert e.quantile == gb.empirical_quantile

    fig = F.ecdf_figure("meta-glis vs de", e)
    by_name = {t.get("name", ""): t for t in fig.data}
    cdf = by_name["empirical CDF of Psi"]
    assert cdf["line"]["shape"] == "hv"
    assert cdf["y"] == [0.0] + Fv.tolist() and cdf["x"] == [x[0]] + x.tolist()
    bound_trace = next(t for n, t in by_name.items() if n.startswith("bound Psi_(k*)"))
    assert bound_trace["x"] == [gb.bound, gb.bound]
    quantile_trace = next(t for n, t in by_name.items() if n.startswith("empirical 80% quantile"))
    assert quantile_trace["x"] == [gb.empirical_quantile] * 2
    upper = next(t for t in fig.data if t.get("fill") == "tonexty")
    assert upper["y"][1:] == hi.tolist()


def test_guarantee_recomputes_theorem_1_and_puts_it_in_words(validation_dir, runs):
    ALPHA, DELTA = runs.ALPHA, runs.DELTA
    entry = _bounds(validation_dir)["meta-glis vs glis"]
    psi = np.asarray(entry["psi"])
    g = D.guarantee("meta-glis vs glis", psi, ALPHA, DELTA, entry)
    gb = B.gap_bound(psi, ALPHA, DELTA)
    assert (g.m, g.k_star, g.eps_m, g.bound) == (gb.m, gb.k_star, gb.eps_m, gb.bound)
    assert g.consistent and (g.latent, g.other) == ("meta-glis", "glis")
    sentence = D.guarantee_sentence(g)
    assert f"m = {gb.m} plants" in sentence and f"k* = {gb.k_star}" in sentence
    assert f"eps_m = {gb.eps_m:.4f}" in sentence and D.percent(gb.bound) in sentence
    assert "1 - delta = 90 %" in sentence and "1 - alpha = 80 %" in sentence
    assert ("loses at most" in sentence) == (gb.bound >= 0)


def test_negative_bound_reads_as_an_improvement_and_a_tampered_file_is_flagged():
    psi = -np.linspace(0.9, 0.5, 50)
    stored = {"bound": {"bound": 123.0}}
    g = D.guarantee("meta-glis vs glis", psi, 0.2, 0.1, stored)
    assert g.bound < 0
    assert f"does at least {D.percent(-g.bound)} better than glis" in D.guarantee_sentence(g)
    assert not g.consistent


def test_too_few_plants_gives_no_bound_and_names_the_size_needed():
    psi = np.linspace(-0.1, 0.1, 10)
    g = D.guarantee("meta-glis vs de", psi, 0.1, 0.05)
    assert g.bound is None and g.k_star > g.m
    need = B.minimum_validation_size(0.1, 0.05)
    assert f"at least m = {need}" in D.guarantee_sentence(g)
    smallest = [r for r in g.growth if r.smallest]
    assert len(smallest) == 1 and smallest[0].m == need and smallest[0].exists
    assert all(not r.exists for r in g.growth if r.m < need)


def test_growth_table_shrinks_eps_and_projects_from_the_observed_gaps():
    psi = np.random.default_rng(0).normal(size=100)
    rows = D.growth_table(100, 0.1, 0.05, psi)
    eps = [r.eps_m for r in rows]
    assert eps == sorted(eps, reverse=True)
    for r in rows:
        assert r.eps_m == B.dkw_epsilon(r.m, 0.05) and r.k_star == B.order_statistic_index(r.m, 0.1, 0.05)
        if r.exists:
            assert r.projected == B.empirical_quantile(psi, r.k_star / r.m)
    assert rows[-1].level < rows[1].level  # k*/m falls towards 1 - alpha


def _history():
    # Two plants, three evaluations; plant 1 fails first (best_so_far inf until its first ok).
    return pd.DataFrame({
        "plant": [0, 0, 0, 1, 1, 1], "eval": [0, 1, 2, 0, 1, 2], "method": ["a"] * 6,
        "f": [4.0, 2.0, 3.0, 20.73, 8.0, 1.0], "ok": [True, True, True, False, True, True],
        "reason": ["", "", "", "crash", "", ""], "best_so_far": [4.0, 2.0, 2.0, np.inf, 8.0, 1.0],
    })


def test_convergence_statistics_over_plants():
    c = D.convergence(_history(), "a")
    np.testing.assert_array_equal(c.evals, [1, 2, 3])
    np.testing.assert_array_equal(c.n, [1, 2, 2])
    np.testing.assert_allclose(c.mean, [4.0, 5.0, 1.5])
    np.testing.assert_allclose(c.median, [4.0, 5.0, 1.5])
    np.testing.assert_allclose(c.q25, [4.0, 3.5, 1.25])
    half = 1.96 * np.std([2.0, 8.0], ddof=1) / math.sqrt(2)
    assert c.mean_hi[1] == pytest.approx(5.0 + half) and c.mean_lo[1] == pytest.approx(5.0 - half)


def test_log_axis_only_for_positive_values_spanning_decades():
    assert D.use_log_axis([np.array([1.0, 500.0])])
    assert not D.use_log_axis([np.array([1.0, 5.0])])
    assert not D.use_log_axis([np.array([-0.5, 1e4])])  # MPC costs can be negative
    assert not D.use_log_axis([np.array([np.nan])])


def test_results_table_at_budgets_counts_failures_and_time():
    final = pd.DataFrame({"plant": [0, 1], "method": ["a", "a"], "seconds": [2.0, 4.0]})
    short = pd.DataFrame({"plant": [0, 0], "eval": [0, 1], "method": "b", "f": [5.0, 4.0], "ok": True, "reason": "",
                          "best_so_far": [5.0, 4.0]})
    budgets, rows = D.results_table(pd.concat([_history(), short], ignore_index=True), final, [1, 3, 99])
    assert budgets == [1, 3]
    row, row_b = rows
    assert row_b["at"][1] == (5.0, 5.0) and all(math.isnan(v) for v in row_b["at"][3])
    assert row_b["final"] == (4.0, 4.0)
    assert row["at"][1] == (4.0, 4.0) and row["at"][3] == (1.5, 1.5)
    assert row["failures"] == 1 and row["reasons"] == "crash (1)"
    assert row["seconds_mean"] == 3.0 and row["evals"] == 6
    assert row["final"] == (1.5, 1.5) and row["evals_per_plant"] == 3


def test_histogram_uses_log_bins_for_log_variables_and_counts_outsiders():
    var = {"name": "Q", "lower": 1e-6, "upper": 1.0, "log": True}
    values = np.array([1e-6, 1e-5, 1e-3, 0.5, 1.0, 2.0])
    h = D.histogram(values, var, bins=6)
    np.testing.assert_allclose(h.edges, np.logspace(-6, 0, 7))
    assert h.outside == 1 and h.fraction.sum() == pytest.approx(5 / 6)
    integer = D.bin_edges({"name": "N", "lower": 5, "upper": 9, "integer": True})
    np.testing.assert_array_equal(integer, [4.5, 5.5, 6.5, 7.5, 8.5, 9.5])


def test_trajectory_bands_count_failed_runs_and_average_the_rest():
    t = np.linspace(0, 1, 11)
    rows = []
    for plant, (scale, ok) in enumerate([(1.0, True), (3.0, True), (50.0, False)]):
        for tk in t:
            rows.append({"plant": plant, "t": tk, "p": scale * tk, "p_ref": tk, "psi": 0.0, "u": -scale, "ok": ok})
    bands = D.trajectory_bands(pd.DataFrame(rows), points=11)
    p = bands["p"]
    assert (p.n_ok, p.n_failed, p.failed_plants) == (2, 1, [2])
    np.testing.assert_allclose(p.mean, 2.0 * t)
    np.testing.assert_allclose(p.failed[0], 50.0 * t)
    np.testing.assert_allclose(bands["p_ref"].mean, t)


def test_coordinate_pairs_take_the_most_varied_first():
    assert D.coordinate_pairs(["a", "b", "c", "d"], np.array([0.1, 0.4, 0.3, 0.2])) == [(1, 2), (3, 0)]


def test_histogram_panel_outline_steps_exactly_over_each_bin():
    var = {"name": "Q", "lower": 1e-4, "upper": 1.0, "log": True}
    X = np.array([[1e-4], [2e-4], [0.5], [0.9]])
    fig = F.histogram_grid("h", [var], {"m": X}, F.Colours(), "")
    (trace,) = fig.data
    h = D.histogram(X[:, 0], var)
    assert trace["line"]["shape"] == "hv"
    assert trace["x"] == [h.edges[0]] + h.edges.tolist()
    assert trace["y"] == [0.0] + h.fraction.tolist() + [0.0]
    assert fig.layout["xaxis"]["type"] == "log"


def test_convergence_panels_use_log_only_when_all_values_are_positive():
    def curve(values):
        h = pd.DataFrame({"plant": np.repeat([0, 1], 3), "eval": np.tile([0, 1, 2], 2), "method": "a",
                          "f": values, "best_so_far": values})
        return D.convergence(h, "a")

    positive = curve([1000.0, 100.0, 2.0, 900.0, 90.0, 1.5])
    figs = F.convergence_figures([positive], F.Colours())
    assert [f.layout["yaxis"]["type"] for f in figs] == ["log", "log"]
    lower = next(t for t in figs[0].data if t.get("fill") is None and t["line"]["width"] == 0)
    assert min(v for v in lower["y"] if v is not None) >= 1.5  # the interval is held above the data
    negative = curve([1000.0, 100.0, 2.0, 900.0, 90.0, -0.5])
    assert {f.layout["yaxis"]["type"] for f in F.convergence_figures([negative], F.Colours())} == {"linear"}
