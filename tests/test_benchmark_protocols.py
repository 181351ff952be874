"""The benchmark protocols build valid validation settings (no run: these are the configurations)."""

import pytest

from calib.benchmark import PROTOCOLS, bound_settings, comparison_settings
from calib.bounds import order_statistic_index


@pytest.mark.parametrize("name", sorted(PROTOCOLS))
def test_every_protocol_builds_its_validation_settings(name):
    p = PROTOCOLS[name]
    s = comparison_settings(p)
    assert s.methods[0] == "meta-glis" and p.reference not in s.methods
    assert s.seed != p.seed  # test plants never come from the training sweep's seed
    if p.bound_plants:
        b = bound_settings(p)
        assert b.reference not in b.methods and {"meta-glis", "meta-glis-lhs"} <= set(b.methods)
        assert b.seed not in (p.seed, s.seed) and b.require_bound
        assert order_statistic_index(b.plants, b.alpha, b.delta) < b.plants


def test_cartpole_paper_bounds_meta_glis_against_glis_in_x():
    b = bound_settings(PROTOCOLS["cartpole-paper"])
    # GLIS in x is the reference there, so every bound compares Meta-GLIS with it.
    assert b.reference == "glis" and b.plants == 300
    assert order_statistic_index(b.plants, b.alpha, b.delta) == 294
