"""J of a measured trajectory: the family's own cost, as the closed loop scores its own runs."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from calib.errors import ConfigError
from calib_cli.main import app
from calib.problems import resolve_family
from calib.problems.base import CRASH_VALUE
from calib.measured import read_trajectory, trajectory_evaluation
from typer.testing import CliRunner

PROBLEM = {"name": "cartpole", "options": {"T_exp": 1.0}}
THETA = [1.77, 0.42, 0.12, 0.11, 1.28]  # a heavy, long pole: some of the sampled tunings stop early


@pytest.fixture(scope="module")
def family():
    return resolve_family(PROBLEM)


@pytest.fixture(scope="module")
def runs(family, tmp_path_factory):
    """Runs that end at T_exp, or stop early at the output limit or on compute time, as `calib simulate` writes them."""
    root = tmp_path_factory.mktemp("sims")
    X = family.x_space.sample(10, 1)
    out = {}
    for kind, k in (("compute_time", 0), ("full", 1), ("output_limit", 4)):
        sim = root / f"sim{k}"
        (root / f"x{k}.json").write_text(json.dumps(dict(zip(family.x_space.names, X[k].tolist()))))
        args = ["simulate", "--problem", "cartpole", "--problem-option", "T_exp=1.0", "--x-file", root / f"x{k}.json",
                "--seed", 0, "--out", sim] + [a for n, v in zip(family.theta_space.names, THETA) for a in ("--theta", f"{n}={v}")]
        r = CliRunner().invoke(app, [str(a) for a in args])
        assert r.exit_code == 0, r.output
        cost = json.loads((sim / "cost.json").read_text())
        assert (cost["stop_reason"] or "full") == kind
        out[kind] = ({"J": cost["J"], "cost": cost, "x": X[k]}, read_trajectory(sim / "trajectories.csv"))
    return out


@pytest.mark.parametrize("kind", ["full", "output_limit", "compute_time"])
def test_the_measured_csv_gives_the_loops_own_cost(family, runs, kind):
    res, table = runs[kind]
    for x in (None, res["x"]):  # the sample time from the file, or the one the asked settings declare
        ev = trajectory_evaluation(family, table, x=x)
        assert ev.value == res["J"] and ev.ok
    for key in ("J_perf", "J_calc", "J_stop", "stop_time", "stop_reason"):
        assert ev.info[key] == res["cost"][key], key


def test_without_compute_times_the_cost_has_no_compute_term(family, runs):
    res, table = runs["full"]
    ev = trajectory_evaluation(family, table.drop(columns=["compute_time"]))
    c = res["cost"]
    assert ev.info["J_calc"] == 0.0 and ev.info["compute_times"] is False
    assert ev.value == pytest.approx(math.log(c["J_perf"]) + math.log1p(c["J_stop"]), rel=1e-12)


def test_an_aborted_run_is_scored_by_its_stop_time(family, runs):
    _, table = runs["full"]
    cut = table.iloc[: len(table) // 2]  # the emergency stop ended it half way
    ev = trajectory_evaluation(family, cut)
    t_stop = float(cut["t"].iloc[-1])
    assert ev.ok and ev.info["stop_reason"] == "stopped" and "emergency stop" in ev.reason
    assert ev.info["J_stop"] == pytest.approx(1e3 * (1.0 - t_stop) / 1.0)
    assert ev.value > trajectory_evaluation(family, table).value


def test_a_run_stopped_at_its_first_sample_needs_the_asked_sample_time(family, runs):
    res, table = runs["compute_time"]
    first = table.iloc[:1]  # stopped at t = 0: one sample, no time step to read
    with pytest.raises(ConfigError, match="one sample, too few to tell the sample time"):
        trajectory_evaluation(family, first)
    ev = trajectory_evaluation(family, first, x=res["x"])
    Ts = family.sample_time(res["x"])
    assert ev.info["stop_time"] == 0.0 and ev.info["J_stop"] == 1e3
    budget = 0.8 * Ts
    assert ev.info["J_calc"] == pytest.approx(1e3 * max(0.0, float(first["compute_time"].iloc[0]) - budget) / budget)
    other = runs["full"][0]["x"]
    if family.sample_time(other) != Ts:
        with pytest.raises(ConfigError, match="time step of .* but the asked settings have Ts"):
            trajectory_evaluation(family, table, x=other)


def test_a_crashed_run_is_a_failure_at_the_crash_cost(family, runs):
    _, table = runs["full"]
    crashed = table.assign(ok=[True] * (len(table) - 1) + [False])
    ev = trajectory_evaluation(family, crashed)
    assert (ev.value, ev.ok) == (CRASH_VALUE, False) and ev.reason.startswith("crashed")


def test_a_trajectory_without_the_signals_is_refused(family, runs):
    _, table = runs["full"]
    with pytest.raises(ConfigError, match="has no column.* psi_ref"):
        trajectory_evaluation(family, table.drop(columns=["psi_ref"]), "m.csv")
    bad = table.copy()
    bad.loc[3, "p"] = np.nan
    with pytest.raises(ConfigError, match="non-finite"):
        trajectory_evaluation(family, bad)


def test_a_family_without_a_closed_loop_asks_for_the_cost():
    with pytest.raises(ConfigError, match="tell the cost with --cost"):
        trajectory_evaluation(resolve_family("rosenbrock"), pd.DataFrame({"t": [0.0]}))


def test_the_asked_settings_follow_the_familys_decoding():
    """profile=authors floors Ts twice and swaps the tolerances: ask prints what the controller runs."""
    x = resolve_family("cartpole").x_space.sample(1, 2)[0]
    x[5], x[6], x[7] = 0.0235, -3.0, -5.0
    for profile, Ts, eps_abs in ((None, 0.023, 1e-3), ("authors", 0.022, 1e-5)):
        family = resolve_family({"name": "cartpole", "options": {} if profile is None else {"profile": profile}})
        settings = {s.name: s.value for s in family.controller_settings(x)}
        assert family.sample_time(x) == settings["Ts"] == Ts and settings["eps_abs"] == eps_abs
        assert family.design(x, family.default_theta).mpc.Ts == Ts
