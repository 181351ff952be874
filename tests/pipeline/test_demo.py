"""`calib demo --smoke`: the whole cart-pole pipeline on the shipped FMU, at tiny sizes."""

import json
import re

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
    assert lines[-2] == f"report: {out / 'report.html'}"
    assert any(l.startswith("Meta-GLIS   mean best J") and "lower is better" in l for l in lines)
    # Off a terminal each stage ends with a plain progress line, its count complete.
    counts = {m[1]: (m[2], m[3]) for m in (re.match(r"([a-z -]+ experiments): (\d+)/(\d+)", l) for l in lines) if m}
    assert set(counts) == {"meta-dataset experiments", "transfer experiments", "start selection experiments",
                           "validation experiments"}
    assert all(done == total for done, total in counts.values()), counts
    # It ends with the guarantee of its own validation, at the loose level its 5 plants allow.
    bound = json.loads((out / "validation" / "bounds.json").read_text())["meta-glis vs glis"]["bound"]
    assert bound["m"] == 5 and (bound["alpha"], bound["delta"]) == (0.5, 0.2)
    assert lines[-1].startswith("Guarantee at the demo's level alpha = 0.5, delta = 0.2 (m = 5 plants")
    assert "with probability 80%, on at least 50% of new plants" in lines[-1]
    assert f"Psi_(k*) = {bound['bound']:+.4g}, k* = {bound['k_star']})" in lines[-1]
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


def test_the_guarantee_line_reads_the_bound_in_both_directions_and_says_when_there_is_none():
    from calib.bounds import minimum_validation_size
    from calib.demo import guarantee_line

    g = {"alpha": 0.3, "delta": 0.05, "m": 21, "needs_m": minimum_validation_size(0.3, 0.05), "budget": 30}
    above = guarantee_line({**g, "bound": {"bound": 0.125, "k_star": 21, "m": 21}})
    assert "on at least 70% of new plants" in above and "with probability 95%" in above
    assert "is at most 12.5% of |J| above that of GLIS in x after 30" in above
    below = guarantee_line({**g, "bound": {"bound": -0.04, "k_star": 21, "m": 21}})
    assert "at least 4.0% of |J| below" in below and "Psi_(k*) = -0.04" in below
    none = guarantee_line({**g, "m": 5, "bound": None})
    assert none == ("No guarantee: 5 validation plants are too few for the bound at alpha = 0.3, delta = 0.05 "
                    "(it needs m >= 21).")
