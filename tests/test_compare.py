"""Paired comparisons: differences per plant, bootstrap intervals, and verdicts that need them."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from calib.compare import against_best_baseline, best_at, format_comparisons, mean_interval, paired


def test_a_clear_improvement_is_better_and_noise_is_undecided():
    rng = np.random.default_rng(0)
    base = rng.normal(size=40)
    clear = paired(base - 1.0 + 0.1 * rng.normal(size=40), base, names=("new", "old"), budget=10)
    assert clear.verdict == "better" and clear.high < 0 and clear.wins == 40
    noise = paired(base + rng.normal(scale=1.0, size=40), base, names=("new", "old"), budget=10)
    assert noise.low < 0 < noise.high and noise.verdict == "undecided"
    worse = paired(base + 2.0, base, names=("new", "old"), budget=10)
    assert worse.verdict == "worse" and worse.losses == 40


def test_interval_is_seeded_and_covers_the_mean():
    d = np.random.default_rng(1).normal(0.3, 1.0, size=30)
    lo, hi = mean_interval(d, seed=4)
    assert (lo, hi) == mean_interval(d, seed=4)
    assert lo < d.mean() < hi
    assert mean_interval(np.full(5, 2.0)) == (2.0, 2.0)


def test_one_plant_gives_no_interval_and_no_verdict():
    one = paired(np.array([0.5]), np.array([1.0]), names=("new", "old"), budget=10)
    assert one.wins == 1 and one.mean_difference == -0.5
    assert np.isnan(one.low) and np.isnan(one.high) and one.verdict == "undecided"
    assert "n/a (1 plant)" in format_comparisons([one]) and format_comparisons([one]).endswith("undecided")


def test_misaligned_plants_are_refused():
    with pytest.raises(ValueError, match="aligned"):
        paired(np.zeros(3), np.zeros(4), names=("a", "b"), budget=1)


def _history():
    rows = []
    for plant in range(12):
        for method, level in (("meta-glis", 0.0), ("stored", 1.0), ("glis", 3.0)):
            for k in range(6):
                f = level + plant * 0.01 + (5 - k)
                rows.append({"plant": plant, "method": method, "eval": k, "f": f, "ok": True})
    # A failed experiment with a low penalised value never counts as a best value.
    rows.append({"plant": 0, "method": "glis", "eval": 0, "f": -100.0, "ok": False})
    return pd.DataFrame(rows)


def test_against_best_baseline_picks_the_best_other_method_per_budget():
    h = _history()
    table = best_at(h, 3)
    assert table.loc[0, "glis"] == pytest.approx(3.0 + 3)  # the failed -100 is excluded
    rows = against_best_baseline(h, "meta-glis", budgets=(1, 6))
    assert [r.baseline for r in rows] == ["stored", "stored"]
    assert all(r.verdict == "better" and r.wins == 12 and r.mean_difference == pytest.approx(-1.0) for r in rows)
    text = format_comparisons(rows)
    assert "stored" in text.splitlines()[1] and text.splitlines()[1].endswith("better")


def test_every_method_against_the_best_of_the_others_with_median_and_round_trip():
    from calib.compare import all_against_best_baseline, comparisons_dict, from_dict

    h = _history()
    rows = all_against_best_baseline(h, budgets=(6,), methods=["meta-glis", "stored", "glis"])
    # Each method meets the best of the others: meta-glis and glis meet their best rival, and the
    # best method (meta-glis) is stored's baseline.
    assert [(r.method, r.baseline) for r in rows] == [("meta-glis", "stored"), ("stored", "meta-glis"),
                                                       ("glis", "meta-glis")]
    assert [r.median_difference for r in rows] == pytest.approx([-1.0, 1.0, 3.0])
    assert [r.verdict for r in rows] == ["better", "worse", "worse"]
    assert [from_dict(d) for d in comparisons_dict(rows)] == rows
    text = format_comparisons(rows, with_method=True).splitlines()
    assert text[0].startswith("method") and "median diff" in text[0]
    assert text[2].startswith("stored") and text[2].endswith("worse")
