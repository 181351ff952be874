import json

import numpy as np
import pytest

from calib.control.timing import DEFAULT_C0, DEFAULT_C_IT, TimingModel, fit_timing, load_timing
from calib.errors import ConfigError, DataError


def test_model_and_iteration_cap():
    t = TimingModel(c0=1e-4, c_it=1e-8, kappa=2.0)
    assert t.time(100, 50) == pytest.approx(2 * (1e-4 + 1e-8 * 100 * 50))
    cap = t.max_iterations(100, limit=0.01)
    assert t.time(100, cap) > 0.01 >= t.time(100, cap - 1)


def test_first_exceeding_is_exact_at_the_boundary():
    """The loop stops on iteration counts in model mode: the count must agree with time() > limit
    bit for bit, including limits that fall exactly on a modelled time (where a closed form
    can round the wrong way)."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        t = TimingModel(c0=float(rng.uniform(0, 1e-4)), c_it=float(rng.uniform(1e-9, 1e-7)), kappa=float(rng.uniform(0.5, 10)))
        n_var = int(rng.integers(10, 3000))
        on_grid = t.time(n_var, int(rng.integers(0, 500)))
        for limit in (on_grid, float(rng.uniform(0, 0.1))):
            first = t.first_exceeding(n_var, limit)
            counts = np.arange(0, (first or 0) + 3)
            assert [t.time(n_var, int(i)) > limit for i in counts] == [bool(i >= first) for i in counts]
            assert np.array_equal(t.times(n_var, counts), [t.time(n_var, int(i)) for i in counts])
    assert TimingModel(c0=1.0).first_exceeding(100, 0.5) == 0
    assert TimingModel(c0=1e-5, c_it=0.0).first_exceeding(100, 0.5) is None


def test_fit_recovers_constants():
    rng = np.random.default_rng(0)
    n = rng.integers(50, 2000, 200)
    it = rng.integers(5, 100, 200)
    sec = 3e-5 + 2e-8 * n * it
    c0, c_it, r = fit_timing(n, it, sec)
    assert c0 == pytest.approx(3e-5, rel=1e-6) and c_it == pytest.approx(2e-8, rel=1e-6) and r > 0.999


def test_load_from_env_file_and_defaults(tmp_path, monkeypatch):
    monkeypatch.setenv("CALIB_TIMING_FILE", str(tmp_path / "none.json"))
    t = load_timing()
    assert (t.c0, t.c_it, t.source) == (DEFAULT_C0, DEFAULT_C_IT, "default")
    f = tmp_path / "timing.json"
    f.write_text(json.dumps({"c0": 1e-5, "c_it": 3e-9}))
    monkeypatch.setenv("CALIB_TIMING_FILE", str(f))
    t = load_timing(kappa=10)
    assert (t.c0, t.c_it, t.kappa) == (1e-5, 3e-9, 10)
    f.write_text("{")
    with pytest.raises(DataError, match="not valid"):
        load_timing()


def test_bad_constants_rejected():
    with pytest.raises(ConfigError, match="kappa"):
        TimingModel(kappa=0)
