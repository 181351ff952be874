"""An interrupted calibration loses at most the experiment it was running, and resumes."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.calibrate import model_settings, save_model_settings
from calib.dataset.store import JOURNAL
from calib.errors import DataError
from calib.pipeline import calibrate_plant
from calib.problems.rosenbrock import RosenbrockFamily
from calib_cli.main import app

SETTINGS = {"budget": 16, "stages": "stored+latent+local", "n_stored": 3, "n_initial": 3, "seed": 4}
"""All three stages, so that the replay crosses every switch of the staged Meta-GLIS."""
SAME = ["eval", "f", "ok", "reason", "best_so_far", "stage", "z.0", "z.1"]


class Counting(RosenbrockFamily):
    """Rosenbrock n = 3 that counts its experiments and, like a Ctrl-C, interrupts the one after ``stop_after``."""

    def __init__(self, stop_after: int | None = None, crashes: bool = True):
        super().__init__(3)
        self.calls, self.stop_after, self.crashes = 0, stop_after, crashes

    def evaluate(self, x, theta, seed=0):
        if self.stop_after is not None and self.calls == self.stop_after:
            raise KeyboardInterrupt
        self.calls += 1
        if self.crashes and x[0] < 0:  # a crashed simulation, in part of the box: replayed as a failure
            raise RuntimeError("solver diverged")
        return super().evaluate(x, theta, seed)


def _theta():
    return RosenbrockFamily(3).sample_theta(1, seed=99)[0]


def _x(history: pd.DataFrame) -> np.ndarray:
    return history[[c for c in history.columns if c.startswith("x.")]].to_numpy()


def _interrupted(model, out, stop_after=6, crashes=True):
    with pytest.raises(KeyboardInterrupt):
        calibrate_plant(model, _theta(), out, settings=SETTINGS, problem=Counting(stop_after, crashes))
    lines = [json.loads(line) for line in (out / JOURNAL).read_text().splitlines()]
    assert [e["event"] for e in lines] == ["calibration"] + ["experiment"] * stop_after
    assert not (out / "manifest.json").exists()


def test_a_resumed_calibration_runs_only_the_rest_and_equals_an_uninterrupted_one(rosen_run, tmp_path):
    model = rosen_run["pca"]
    whole = calibrate_plant(model, _theta(), tmp_path / "whole", settings=SETTINGS, problem=Counting())
    assert not (tmp_path / "whole" / JOURNAL).exists()  # a finished run keeps its history, not the journal

    out = tmp_path / "cut"
    _interrupted(model, out)
    rest = Counting()
    resumed = calibrate_plant(model, _theta(), out, settings=SETTINGS, problem=rest)
    assert rest.calls == SETTINGS["budget"] - 6  # the 6 recorded experiments are not run again
    a, b = whole.result.history, resumed.result.history
    assert set(a["stage"]) == {1, 2, 3} and 0 < (~a["ok"]).sum() < len(a)
    assert (~a["ok"][:6]).any() and set(a.loc[~a["ok"], "reason"]) == {"RuntimeError: solver diverged"}
    pd.testing.assert_frame_equal(a[SAME], b[SAME])
    np.testing.assert_array_equal(_x(a), _x(b))
    assert (out / "manifest.json").is_file() and not (out / JOURNAL).exists()
    np.testing.assert_array_equal(pd.read_parquet(out / "history.parquet")["f"], a["f"])


def test_the_cli_resumes_an_interrupted_calibration_and_says_so(rosen_run, tmp_path):
    model = rosen_run["pca"]
    # The CLI rebuilds the model's own family, plain Rosenbrock: no crashes on either side.
    whole = calibrate_plant(model, _theta(), None, settings=SETTINGS, problem=Counting(crashes=False))
    out = tmp_path / "cut"
    _interrupted(model, out, stop_after=9, crashes=False)
    options = [f"--{k.replace('_', '-')}={v}" for k, v in SETTINGS.items() if k != "n_stored"]
    theta = [f"--theta-vector={','.join(map(repr, _theta().tolist()))}"]
    # n_stored is not a CLI option, and the journal's key holds it: the model's own value (20)
    # is another search, refused in one line; a copy of the model whose value is the test's resumes.
    own = tmp_path / "model"
    shutil.copytree(model, own)
    save_model_settings(own, replace(model_settings(own), n_stored=SETTINGS["n_stored"]))
    result = CliRunner().invoke(app, ["calibrate", str(model), "-o", str(out), *theta, *options])
    assert result.exit_code == 2 and "other inputs" in result.output and "n_stored" in result.output
    result = CliRunner().invoke(app, ["calibrate", str(own), "-o", str(out), *theta, *options])
    assert result.exit_code == 0, result.output
    assert f"resuming the interrupted calibration in {out}" in result.output
    assert f"best f = {whole.best_f:.6g} after 16 experiments (0 failed)" in result.output


def test_a_journal_of_another_plant_or_search_is_refused(rosen_run, tmp_path):
    model, out = rosen_run["pca"], tmp_path / "cut"
    _interrupted(model, out)
    other = _theta() + 0.01
    with pytest.raises(DataError, match=r"interrupted calibration with other inputs \(theta"):
        calibrate_plant(model, other, out, settings=SETTINGS, problem=Counting())
    # A recorded point the seeded search does not ask again: the record is another search's.
    lines = (out / JOURNAL).read_text().splitlines()
    second = json.loads(lines[2])
    second["x"] = [v + 0.5 for v in second["x"]]
    (out / JOURNAL).write_text("\n".join([lines[0], lines[1], json.dumps(second), *lines[3:]]) + "\n")
    with pytest.raises(DataError, match="experiment 1 of the record was run at another point"):
        calibrate_plant(model, _theta(), out, settings=SETTINGS, problem=Counting())


def test_a_calibration_stopped_before_its_first_experiment_starts_afresh_with_other_inputs(rosen_run, tmp_path):
    model, out = rosen_run["pca"], tmp_path / "cut"
    _interrupted(model, out, stop_after=0)  # nothing recorded: the user fixes the input and runs again
    other = _theta() + 0.01
    run = calibrate_plant(model, other, out, settings=SETTINGS, problem=Counting())
    stored = json.loads((out / "result.json").read_text())["theta"]
    np.testing.assert_array_equal(list(stored.values()), other)
    assert len(run.result.history) == SETTINGS["budget"] and not (out / JOURNAL).exists()
