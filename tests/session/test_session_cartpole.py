"""A cart-pole as a stand-in for a real machine: the external session makes the internal run's decisions."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.problems.cartpole import CartPoleFamily
from calib_cli.main import app

runner = CliRunner()
ROUNDS = 20


def calib(args) -> str:
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, f"calib {' '.join(map(str, args))}: {result.output}"
    return result.stdout


@pytest.mark.slow
def test_twenty_cli_rounds_ask_what_calibrate_asks_internally(cart_model, stand_in, tmp_path):
    family = CartPoleFamily(T_exp=cart_model["T_exp"])
    theta = family.sample_theta(1, seed=77)[0]
    run, work = tmp_path / "session", tmp_path / "machine"
    # The session does not know theta: its design is the encoded optima of every training plant.
    calib(["calibrate", cart_model["model"], "-o", run, "--external", "--budget", ROUNDS])
    # A trajectory simulated with other settings than the asked ones is refused, and nothing is told.
    calib(["ask", run])
    calib(["simulate", "--problem", "cartpole", "--problem-option", f"T_exp={cart_model['T_exp']!r}", "--out", work / "default"])
    wrong = runner.invoke(app, ["tell", str(run), "--trajectory", str(work / "default" / "trajectories.csv")])
    assert wrong.exit_code == 2 and "simulated with other hyperparameters than trial 0" in wrong.output
    asked = []
    for k in range(ROUNDS):
        point = json.loads(calib(["ask", run, "--format", "json"]))
        assert point["trial"] == k
        again = json.loads(calib(["ask", run, "--format", "json"]))  # asked, not yet told: the same point
        assert again == point
        settings = point["settings"]  # in the controller's units
        assert isinstance(settings["N_p"], int) and isinstance(settings["N_u"], int) and point["units"]["Ts"] == "s"
        assert settings["Ts"] == family.sample_time(np.array([point["x"][n] for n in family.x_space.names]))
        assert settings["eps_abs"] == 10 ** point["x"]["log10_eps_abs"]
        asked.append([point["x"][n] for n in family.x_space.names])
        stand_in.one_round(run, work, [f"{n}={float(v)!r}" for n, v in zip(family.theta_space.names, theta)],
                           [f"T_exp={cart_model['T_exp']!r}"], seed=0, calib=calib)
    status = calib(["status", run])

    # The same plant calibrated by calib itself, same model and seed.
    internal = tmp_path / "internal"
    calib(["calibrate", cart_model["model"], "-o", internal, "--budget", ROUNDS, "--stages", "latent",
           "--theta-vector", ",".join(repr(float(v)) for v in theta)])
    h = pd.read_parquet(internal / "history.parquet")
    x_cols = [f"x.{n}" for n in family.x_space.names]
    np.testing.assert_array_equal(np.array(asked), h[x_cols].to_numpy())
    s = pd.read_parquet(run / "history.parquet")
    np.testing.assert_array_equal(s["f"], h["f"])  # each J from the measured CSV is the internal J
    result = json.loads((run / "result.json").read_text())
    assert result["best_f"] == json.loads((internal / "result.json").read_text())["best_f"]
    assert f"best so far: trial {result['best_trial']}, J = {result['best_f']:.6g}" in status
    assert (s["source"] == "trajectory").all() and len(list((run / "trajectories").iterdir())) == ROUNDS
    # Early stops (a one-sample CSV of a stop at t = 0 included): tests/session/test_measured.py.
    for part in ("J_perf", "J_calc", "J_stop"):
        np.testing.assert_array_equal(s[f"info.{part}"], h[f"info.{part}"])

    # The report draws the session: convergence, the chosen point against the training optima, trajectories.
    report = tmp_path / "report.html"
    calib(["report", run, "-o", report])
    page = report.read_text()
    assert "Calibration session" in page and "against the training optima" in page and "Measured trajectories" in page
