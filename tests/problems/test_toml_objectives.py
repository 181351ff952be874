"""TOML families whose x are FMU parameters: tracking (gains of a controller inside the model)
and fit (model parameters against a recorded CSV), on the shipped Modelica examples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.errors import ConfigError, FMUError
from calib.problems.toml_family import family_from_toml
from calib.problems.toml_objectives import ParameterFamily
from calib_cli.main import app

MODELS = Path(__file__).resolve().parents[2] / "models"
FIT = MODELS / "MassSpringDamper" / "msd_fit.toml"
TRACKING = MODELS / "PIMotor" / "pi_motor.toml"


def test_fit_scores_the_true_parameters_near_the_noise_floor():
    fam = family_from_toml(FIT)
    assert isinstance(fam, ParameterFamily) and fam.x_space.names == ["c", "k"] and fam.input_names == ("F",)
    truth = fam.evaluate(np.array([0.5, 4.0]), np.array([1.0]))
    default = fam.evaluate(fam.default_x, np.array([1.0]))
    # 2 mm of noise on a signal of ~0.5 m spread: NRMSE of the truth is the noise over the spread.
    assert truth.ok and truth.value < 0.01 < 0.5 < default.value
    assert set(truth.info) == {"nrmse_x"}


def test_tracking_tunes_gains_of_a_plant_without_inputs_and_stops_unstable_runs(tmp_path):
    fam = family_from_toml(TRACKING)
    assert fam.input_names == () and fam.x_space.names == ["Kp", "Ki"] and fam.effort_names == ("V",)
    good, slow = fam.evaluate(np.array([5.0, 10.0]), fam.default_theta), fam.evaluate(np.array([0.05, 0.0]), fam.default_theta)
    assert good.ok and slow.ok and good.value < slow.value and good.info["J_stop"] == 0.0
    assert good.info["stop_reason"] == ""
    tight = tmp_path / "tight.toml"
    tight.write_text(TRACKING.read_text().replace("y_limits = [30.0]", "y_limits = [5.0]")
                     .replace('"../../fmus/PIMotor.fmu"', f'"{MODELS.parent / "fmus" / "PIMotor.fmu"}"'))
    stopped = family_from_toml(tight).evaluate(np.array([0.05, 0.0]), fam.default_theta)
    assert stopped.reason.startswith("unstable: |r - omega|") and stopped.info["stop_time"] < 3.0
    assert stopped.info["J_stop"] > 100.0 and stopped.info["stop_reason"] == "output_limit"


@pytest.mark.parametrize("old, new, error, message", [
    ('kind = "fit"', 'kind = "fitt"', ConfigError, r"kind must be one of \['mpc', 'tracking', 'fit'\], got 'fitt' \(close matches: fit"),
    ('k = { lower = 1.0', 'kk = { lower = 1.0', FMUError, r"\[x\]: 'kk' is not a variable of MassSpringDamper.fmu \(close matches: k"),
    ('data = "measured.csv"', 'data = "nosuch.csv"', ConfigError, r"\[objective\] data: .*nosuch.csv' does not exist"),
    ('outputs = ["x"]', 'outputs = ["v"]', ConfigError, r"measured.csv has no column 'v'"),
    ('c = { lower = 0.05, upper = 2.0, default = 1.0 }', 'c = { lower = 0.05, upper = 2.0, default = 3.0 }', ConfigError,
     r"\[x\] c: default 3 is outside its box"),
])
def test_fit_mistakes_are_refused_when_built(tmp_path, old, new, error, message):
    text = FIT.read_text()
    assert old in text
    path = tmp_path / "msd.toml"
    path.write_text(text.replace(old, new).replace('"../../fmus/', f'"{MODELS.parent / "fmus"}/')
                    .replace('"measured.csv"', f'"{FIT.parent / "measured.csv"}"').replace('"nosuch.csv"', '"nosuch.csv"'))
    with pytest.raises(error, match=message):
        family_from_toml(path)


@pytest.mark.slow
@pytest.mark.parametrize("toml, theta", [(FIT, "m=1.0"), (TRACKING, "J=0.01")])
def test_each_example_runs_the_whole_pipeline(tmp_path, toml, theta):
    runner = CliRunner()

    def ok(*args):
        res = runner.invoke(app, [str(a) for a in args])
        assert res.exit_code == 0, res.output
        return res.output

    ok("dataset", "--problem", toml, "-n", "4", "--budget", "16", "-k", "4", "--workers", "1", "-o", tmp_path / "ds")
    ok("train", tmp_path / "ds", "-o", tmp_path / "model", "--latent-dim", "1", "--kind", "pca")
    assert "best f = " in ok("calibrate", tmp_path / "model", "--theta", theta, "--budget", "6", "-o", tmp_path / "cal")
    ok("validate", tmp_path / "model", "-m", "4", "--alpha", "0.9", "--delta", "0.5", "--budget", "5",
       "--glis-budget", "5", "--reference-budget", "20", "--workers", "1", "-o", tmp_path / "val")
    ok("report", tmp_path / "val", "-o", tmp_path / "report.html")
    assert (tmp_path / "report.html").stat().st_size > 10_000


def test_simulate_runs_a_tracking_family_without_inputs(tmp_path):
    res = CliRunner().invoke(app, ["simulate", "--problem", str(TRACKING), "--x", "Kp=5", "--x", "Ki=10", "-o", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    import pandas as pd

    table = pd.read_csv(tmp_path / "s" / "trajectories.csv")
    assert len(table) == 601 and abs(table["omega"].iloc[-1] - 10.0) < 0.5 and (table["omega_ref"] == 10.0).all()
