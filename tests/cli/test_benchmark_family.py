"""`calib benchmark family`: the benchmark on a family calib's protocols do not name (the README's
TOML DC-motor family), and one-line errors before any experiment."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from calib_cli.main import app

TOML = Path(__file__).resolve().parents[1] / "data" / "dcmotor_speed.toml"
runner = CliRunner()


@pytest.mark.slow
def test_the_benchmark_runs_on_a_toml_family_and_resumes(tmp_path):
    out = tmp_path / "bench"
    args = ["benchmark", "family", "--problem", str(TOML), "-o", str(out), "--train-plants", "4", "--train-budget", "12",
            "--test-plants", "3", "--budget", "6", "--start-plants", "2", "--refine", "3", "--workers", "2"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    # The refine pass ran on the training plants and the compared model learned from it.
    assert len(list((out / "dataset" / "parts").glob("refine-*.parquet"))) == 4
    inputs = json.loads((out / "model-autoencoder" / "manifest.json").read_text())["inputs"]
    assert inputs["dataset_refine"]["budget"] == 3 and inputs["dataset_refine"]["model"].endswith("model-first")
    assert "reference glis: mean best" in first.output
    table = json.loads((out / "results.json").read_text())
    assert set(table["methods"]) == {"meta-glis", "meta-glis-lhs", "stored"}
    assert {c["budget"] for c in table["comparisons"]} == {5, 6}
    assert all(c["verdict"] in ("better", "worse", "undecided") for c in table["comparisons"])
    history = pd.read_parquet(out / "test" / "history.parquet")
    assert set(history["method"]) == {"glis", "meta-glis", "meta-glis-lhs", "stored"}
    assert history.groupby(["plant", "method"]).size().eq(6).all() and history["plant"].nunique() == 3
    # The DC motor's own signals, not the cart-pole's, in the stored trajectories.
    assert "omega" in pd.read_parquet(out / "test" / "trajectories.parquet").columns
    # Run again: everything is resumed, nothing recomputed.
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert json.loads((out / "results.json").read_text()) == table
    pd.testing.assert_frame_equal(pd.read_parquet(out / "test" / "history.parquet"), history)


@pytest.mark.parametrize("extra, message", [
    (["--problem", "nosuch"], "unknown problem 'nosuch'"),
    (["--problem", str(TOML), "-p", "bogus=1"], "unknown option(s) ['bogus']"),
    (["--problem", str(TOML), "--size", "huge"], "size must be one of ['medium', 'small']"),
])
def test_a_mistake_is_one_line_before_any_experiment(tmp_path, extra, message):
    result = runner.invoke(app, ["benchmark", "family", "-o", str(tmp_path / "bench"), *extra])
    assert result.exit_code != 0
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "bench").exists()
