"""``calib simulate`` and ``calib timing`` through typer's CliRunner, on the real cart-pole FMU."""

from __future__ import annotations

import json

import pandas as pd
from typer.testing import CliRunner

from calib_cli.main import app

runner = CliRunner()
FAST = ["-p", "T_exp=1.0", "-p", "c0=5e-5", "-p", "c_it=3e-8"]


def test_simulate_writes_run_directory(tmp_path):
    out = tmp_path / "sim"
    res = runner.invoke(app, ["simulate", *FAST, "--x", "N_p=30", "--theta", "M=2.0", "--seed", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("J = ")
    table = pd.read_csv(out / "trajectories.csv")
    assert len(table) == 50 and {"t", "p", "p_ref", "psi", "u", "x_hat_0", "osqp_iterations"} <= set(table)
    cost = json.loads((out / "cost.json").read_text())
    assert {"J", "J_perf", "J_calc", "J_stop", "stop_reason", "solver_failures", "worst_compute_time"} <= set(cost)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "simulation"
    assert manifest["settings"]["x"]["N_p"] == 30 and manifest["settings"]["theta"]["M"] == 2.0
    html = (out / "plot.html").read_text()
    assert "p_ref" in html and "plotly" in html and '<script src="http' not in html


def test_simulate_bad_input_is_one_line(tmp_path):
    res = runner.invoke(app, ["simulate", *FAST, "--x", "N_q=3", "--out", str(tmp_path / "s")])
    assert res.exit_code == 2 and "N_q" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["simulate", "--x", "N_p", "--out", str(tmp_path / "s")])
    assert res.exit_code == 2 and "name=number" in res.output


def test_timing_calibrate_and_show(tmp_path, monkeypatch):
    target = tmp_path / "timing.json"
    monkeypatch.setenv("CALIB_TIMING_FILE", str(target))
    res = runner.invoke(app, ["timing", "calibrate", "--configs", "4", "--t-exp", "0.5"])
    assert res.exit_code == 0, res.output
    data = json.loads(target.read_text())
    assert data["c_it"] > 0 and data["experiments"] >= 3
    res = runner.invoke(app, ["timing", "show"])
    assert res.exit_code == 0 and str(target) in res.output


def test_simulate_stops_a_cartpole_experiment_past_its_timeout_in_one_line(tmp_path):
    # The built-in family runs in a child process too: a deadline shorter than its start-up
    # experiment stops it, and the user reads one line, exit status 1, nothing written.
    out = tmp_path / "sim"
    res = runner.invoke(app, ["simulate", *FAST, "--timeout", "0.001", "--out", str(out)])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == ["experiment failed: timeout: cartpole gave no result within 0.001 s; the experiment was stopped"]
    assert not (out / "cost.json").exists()
