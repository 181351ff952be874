import json

import numpy as np
import pandas as pd
from typer.testing import CliRunner

from calib.embed import load_embedding
from calib.problems.rosenbrock import RosenbrockFamily
from calib.stored import load_stored
from calib_cli.main import app

runner = CliRunner()


def test_calibrate_starts_from_the_models_training_optima(rosen_run, tmp_path):
    out = tmp_path / "cal"
    result = runner.invoke(app, ["calibrate", str(rosen_run["pca"]), "-o", str(out), "--budget", "7",
                                 "--n-initial", "3", "--theta", "A=100", "--stages", "stored+latent+local"])
    assert result.exit_code == 0, result.output
    history = pd.read_parquet(out / "history.parquet")
    saved = json.loads((out / "result.json").read_text())
    assert len(history) == 7 and saved["best_f"] == history["f"].min()
    # The dataset comes from the model's manifest: the first points are its exact optima, those of
    # the training plants nearest to theta first (stage 1 of the staged Meta-GLIS).
    fam = RosenbrockFamily(3)
    stored = load_stored(rosen_run["dataset"], fam.spec)
    theta = np.array(list(saved["theta"].values()))
    one = history[history["stage"] == 1]
    expected = stored.ordered_for(theta)[: len(one)]
    assert len(one) >= 3 and history["stage"].iloc[0] == 1
    np.testing.assert_array_equal(one[[f"x.{n}" for n in fam.x_space.names]].to_numpy(), expected)
    np.testing.assert_allclose(one[["z.0", "z.1"]].to_numpy(), load_embedding(rosen_run["pca"]).encode(expected),
                               atol=1e-12)


def test_calibrate_without_a_dataset_is_one_line(rosen_run, tmp_path):
    result = runner.invoke(app, ["calibrate", str(rosen_run["pca"]), "-o", str(tmp_path / "c"), "--initial", "nearest",
                                 "--dataset", str(tmp_path / "missing")])
    assert result.exit_code != 0
    assert "needs the training dataset" in result.output and "Traceback" not in result.output
