"""`calib demo --smoke`: the whole cart-pole pipeline on the shipped FMU, at tiny sizes."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib_cli.main import app


@pytest.mark.slow
def test_demo_smoke_runs_the_whole_pipeline(tmp_path):
    out = tmp_path / "demo"
    result = CliRunner().invoke(app, ["demo", "--smoke", "--out", str(out), "--workers", "2"])
    assert result.exit_code == 0, result.output
    lines = [l for l in result.output.splitlines() if l.strip()]
    assert lines[-1] == f"report: {out / 'report.html'}"
    assert any(l.startswith("Meta-GLIS   mean best J") and "lower is better" in l for l in lines)
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["mean_best_J"]) == {"meta-glis", "glis", "glis-warm"}
    assert (out / "report.html").stat().st_size > 100_000
    for sub, kind in (("dataset", "dataset"), ("model", "model"), ("validation", "validation")):
        assert json.loads((out / sub / "manifest.json").read_text())["kind"] == kind
    # The transfer pass ran before the fit, and the model knows it was fitted after it.
    assert len(list((out / "dataset" / "parts").glob("transfer-*.parquet"))) == 3
    assert json.loads((out / "model" / "manifest.json").read_text())["inputs"]["dataset_transfer"] is not None
    # Each method's best controller, simulated again with the same seed, costs exactly what the
    # validation recorded: the deterministic timing model makes J reproducible.
    final = pd.read_parquet(out / "validation" / "final.parquet").set_index(["plant", "method"])["best_f"]
    traj = pd.read_parquet(out / "validation" / "trajectories.parquet")
    J = traj.groupby(["plant", "method"])["J"].first()
    assert set(J.index) == set(final.index)
    np.testing.assert_array_equal(J.loc[final.index].to_numpy(), final.to_numpy())
    # Running again resumes: nothing is recomputed and the summary is the same.
    again = CliRunner().invoke(app, ["demo", "--smoke", "--out", str(out), "--workers", "2"])
    assert again.exit_code == 0, again.output
    assert json.loads((out / "summary.json").read_text())["mean_best_J"] == summary["mean_best_J"]
