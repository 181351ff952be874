"""Every command on families calib did not write: a factory written the way the README describes
(``user_plants:make``, a plain object without a calib base class or a ``spec``), and a TOML family
over a hand-written FMI 3 FMU (tests/fmus). Values are checked against the user's own formula, so
a theta or x that went astray between the CLI, the workers and the experiment child would fail."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.dataset.read import load_dataset
from calib.validate import load_history
from calib_cli.main import app

pytestmark = pytest.mark.slow  # real sweeps, fits and validations through worker processes
runner = CliRunner()


def _ok(args: list[str]) -> str:
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result.output


def _f(x: np.ndarray, theta: np.ndarray) -> float:
    from user_plants import optimum

    return float(np.sum((np.asarray(x, dtype=float) - optimum(theta)) ** 2) + 0.1)


def test_every_command_runs_on_a_factory_without_a_spec(user_plants_on_path, tmp_path):
    problem = "user_plants:make"
    # Two workers: each rebuilds the family from the spec calib derived (the object has none).
    _ok(["dataset", "--problem", problem, "-n", 4, "--optimizer", "glis", "--budget", 20, "-k", 10,
         "--workers", 2, "-o", tmp_path / "dataset"])
    data = load_dataset(tmp_path / "dataset")
    assert data["instance"].nunique() == 4 and data["ok"].all()
    xs, thetas = data.filter(like="x.").to_numpy(), data[["theta.a", "theta.b"]].to_numpy()
    np.testing.assert_allclose(data["f"], [_f(x, t) for x, t in zip(xs, thetas)], rtol=1e-12)
    # The sweep searched: f < 0.5 is 0.3 % of the box (a ball of radius 0.63 around x*), and f
    # averages 5.4 over it.
    assert (data[data["rank"] == 0]["f"] < 0.5).all()

    out = _ok(["train", tmp_path / "dataset", "-o", tmp_path / "model", "--kind", "autoencoder", "--latent-dim", 2,
               "--epochs", 200, "--restarts", 1, "--calibration", "budget=8", "--start-plants", 2])
    assert "Meta-GLIS starts with" in out and "selection plant" in out

    out = _ok(["calibrate", tmp_path / "model", "-o", tmp_path / "cal", "--theta", "a=0.3", "--theta", "b=-0.2"])
    result = json.loads((tmp_path / "cal" / "result.json").read_text())
    assert result["evaluations"] == 8 and result["theta"] == {"a": 0.3, "b": -0.2}
    assert result["best_f"] == pytest.approx(_f(result["best_x"], [0.3, -0.2]), rel=1e-12)
    history = pd.read_parquet(tmp_path / "cal" / "history.parquet")
    assert result["best_f"] == history["f"].min() and len(history) == 8

    _ok(["validate", tmp_path / "model", "-o", tmp_path / "val", "-m", 3, "--no-bound", "--reference", "de",
         "--reference-budget", 300, "--method", "stored", "--workers", 2])
    runs = load_history(tmp_path / "val")
    plants = pd.read_parquet(tmp_path / "val" / "plants.parquet").set_index("plant")
    assert set(runs["method"]) == {"de", "meta-glis", "stored"} and runs["plant"].nunique() == 3
    theta = plants.loc[runs["plant"], ["theta.a", "theta.b"]].to_numpy()
    np.testing.assert_allclose(runs["f"], [_f(x, t) for x, t in zip(runs.filter(like="x.").to_numpy(), theta)],
                               rtol=1e-12)

    _ok(["report", tmp_path, "-o", tmp_path / "report.html"])
    html = (tmp_path / "report.html").read_text()
    assert "could not be drawn" not in html and "x4" in html

    bench = tmp_path / "bench"
    _ok(["benchmark", "family", "--problem", problem, "-o", bench, "--train-plants", 4, "--train-budget", 12,
         "--test-plants", 2, "--budget", 6, "--start-plants", 1, "--workers", 2])
    table = json.loads((bench / "results.json").read_text())
    assert set(table["methods"]) == {"meta-glis", "meta-glis-lhs", "stored"}
    runs = load_history(bench / "test")
    plants = pd.read_parquet(bench / "test" / "plants.parquet").set_index("plant")
    theta = plants.loc[runs["plant"], ["theta.a", "theta.b"]].to_numpy()
    np.testing.assert_allclose(runs["f"], [_f(x, t) for x, t in zip(runs.filter(like="x.").to_numpy(), theta)],
                               rtol=1e-12)
    for method, row in table["methods"].items():
        at6 = runs[runs["method"] == method].groupby("plant")["f"].min().mean()
        assert row["mean_best@6"] == pytest.approx(at6, rel=1e-12)


def test_every_command_runs_on_an_fmu_calib_did_not_build(families, foreign_fmus, tmp_path):
    toml = families.write(tmp_path, foreign_fmus["Oscillator3"])
    options = [a for o in families.TIMING_OPTIONS for a in ("-p", o)]
    bench = tmp_path / "bench"
    _ok(["benchmark", "family", "--problem", toml, *options, "-o", bench, "--train-plants", 3, "--train-budget", 10,
         "--test-plants", 2, "--budget", 5, "--start-plants", 1, "--refine", 2, "--workers", 2])
    table = json.loads((bench / "results.json").read_text())
    assert set(table["methods"]) == {"meta-glis", "meta-glis-lhs", "stored"}
    # The refine pass ran a first model's Meta-GLIS on each training plant of the foreign FMU,
    # and the compared model was fitted after it.
    refined = pd.concat(pd.read_parquet(p) for p in sorted((bench / "dataset" / "parts").glob("refine-*.parquet")))
    assert refined["instance"].nunique() == 3 and len(refined) == 3 * 2 and refined["ok"].all()
    inputs = json.loads((bench / "model-autoencoder" / "manifest.json").read_text())["inputs"]
    assert inputs["dataset_refine"]["budget"] == 2 and inputs["dataset_refine"]["model"].endswith("model-first")
    traj = pd.read_parquet(bench / "test" / "trajectories.parquet")
    # The oscillator's own signals, not the cart-pole's.
    assert {"y", "s", "u"} <= set(traj.columns) and not {"p", "psi"} & set(traj.columns)
    model = bench / "model-autoencoder"
    # A budget below the model's n_initial (5) takes n_initial down to it, instead of a refusal.
    _ok(["calibrate", model, "-o", tmp_path / "cal", "--theta", "k=4.0", "--budget", 4])
    result = json.loads((tmp_path / "cal" / "result.json").read_text())
    assert result["evaluations"] == 4 and result["theta"] == {"k": 4.0} and math.isfinite(result["best_f"])
    assert result["best_f"] == pd.read_parquet(tmp_path / "cal" / "history.parquet")["f"].min()
    # The same experiment by hand, in another process: the J the calibration stored.
    (tmp_path / "best.json").write_text(json.dumps(result["best_x"]))
    _ok(["simulate", "--problem", toml, *options, "--x-file", tmp_path / "best.json", "--theta", "k=4.0",
         "-o", tmp_path / "sim"])
    assert json.loads((tmp_path / "sim" / "cost.json").read_text())["J"] == pytest.approx(result["best_f"], abs=1e-9)
    _ok(["report", bench, "-o", tmp_path / "report.html"])
    assert "could not be drawn" not in (tmp_path / "report.html").read_text()


def test_a_factory_module_in_the_working_directory_is_found_by_every_worker(tmp_path):
    # The user's own `calib` in a shell, their module beside them, nothing on PYTHONPATH.
    import os
    import shutil
    import subprocess
    import sys

    shutil.copy(Path(__file__).with_name("user_plants.py"), tmp_path / "my_plant.py")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # The console script, not `python -c`, which would put the working directory on sys.path itself.
    calib = [str(Path(sys.executable).with_name("calib"))]
    done = subprocess.run([*calib, "dataset", "--problem", "my_plant:make", "-n", "2", "--optimizer", "glis",
                           "--budget", "8", "-k", "4", "--workers", "2", "-o", "ds"],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr + done.stdout
    data = load_dataset(tmp_path / "ds")
    assert data["instance"].nunique() == 2 and data["ok"].all() and len(data) == 8
    # A module that is not there is one line naming it.
    done = subprocess.run([*calib, "simulate", "--problem", "nosuch_plant:make", "-o", "sim"],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert done.returncode != 0 and len(lines) == 1 and "cannot import module 'nosuch_plant'" in lines[0]
