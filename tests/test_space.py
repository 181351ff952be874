"""Boxes of named variables: construction, maps, bounds checks and sampling."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from calib.errors import ConfigError
from calib.space import Space, Variable, fingerprint


@pytest.fixture
def box() -> Space:
    return Space.box(["a", "b"], [0.0, -1.0], [1.0, 1.0])


def test_unit_maps_are_inverse_and_clip_stays_in_the_box(box):
    x = np.array([[0.25, 0.5], [1.0, -1.0]])
    np.testing.assert_allclose(box.to_unit(x), [[0.25, 0.75], [1.0, 0.0]])
    np.testing.assert_allclose(box.from_unit(box.to_unit(x)), x)
    np.testing.assert_array_equal(box.clip([2.0, -3.0]), [1.0, -1.0])


def test_check_rejects_shape_nan_and_points_outside_the_box(box):
    assert box.check([0.5, 0.0]).shape == (2,)
    with pytest.raises(ConfigError, match=r"x has shape \(3,\), expected \(\.\.\., 2\)"):
        box.check([0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="NaN"):
        box.check([np.nan, 0.0])
    with pytest.raises(ConfigError, match=r"theta lies outside the box: b=2 not in \[-1, 1\]"):
        box.check([[0.5, 0.0], [0.5, 2.0]], "theta")
    with pytest.warns(UserWarning, match="a=1.5 not in"):
        box.check([1.5, 0.0], outside="warn")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        box.check([1.5, 0.0], outside="allow")
        box.check([1.0 + 1e-12, 0.0])  # rounding at the bound is inside


def test_variables_and_spaces_refuse_bad_definitions():
    with pytest.raises(ConfigError, match="lower < upper"):
        Variable("a", 1.0, 1.0)
    with pytest.raises(ConfigError, match="log-scaled"):
        Variable("a", 0.0, 1.0, log=True)
    with pytest.raises(ConfigError, match="duplicate"):
        Space((Variable("a", 0, 1), Variable("a", 0, 2)))
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['lowr'\]"):
        Space.from_dicts([{"name": "a", "lowr": 0, "upper": 1}])
    with pytest.raises(ConfigError, match="did you mean a"):
        Space.box(["a"], [0], [1]).index("aa")
    # Nothing close: the names the user can choose from (the first eight of many).
    with pytest.raises(ConfigError, match=r"unknown variable 'q'; the variables are M, m, L$"):
        Space.box(["M", "m", "L"], [0] * 3, [1] * 3).index("q")
    many = [f"p{i}" for i in range(10)]
    with pytest.raises(ConfigError, match=r"the variables are p0, p1, p2, p3, p4, p5, p6, p7 and 2 more$"):
        Space.box(many, [0] * 10, [1] * 10).index("zzz")


def test_round_trip_sampling_and_widening(box):
    assert Space.from_dicts(box.to_dicts()) == box
    draws = box.sample(200, 3)
    assert draws.shape == (200, 2) and box.contains(draws).all()
    np.testing.assert_array_equal(draws, box.sample(200, 3))
    lhs = box.sample(10, 0, method="lhs")
    assert sorted(np.floor(box.to_unit(lhs)[:, 0] * 10).astype(int)) == list(range(10))
    wide = box.widened(0.1)
    np.testing.assert_allclose(wide.lower, [-0.1, -1.2])
    assert fingerprint({"a": 1}) == fingerprint({"a": 1}) != fingerprint({"a": 2})
