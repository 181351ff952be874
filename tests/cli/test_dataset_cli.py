import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib_cli.main import app

runner = CliRunner()


def test_dataset_command_runs_resumes_and_summarises(tmp_path):
    out = tmp_path / "run"
    args = ["dataset", "--problem", "rosenbrock", "--problem-option", "n=3", "-n", "3", "-k", "10",
            "--budget", "300", "--seed", "5", "--workers", "1", "-o", str(out)]
    result = runner.invoke(app, args, env={"CALIB_PROGRESS": "1"})  # the progress bar draws too
    assert result.exit_code == 0, result.output
    assert "3/3 plants" in result.output and "0 failed" in result.output
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and "(3 from earlier runs)" in again.output
    info = runner.invoke(app, ["dataset", "info", str(out), "--per-plant"])
    assert info.exit_code == 0, info.output
    assert "plants: 3/3 done, 0 pending, 0 failed" in info.output
    assert "experiments: 900 run, 0 failed; 30 rows stored" in info.output
    assert "plant 2:" in info.output
    as_json = runner.invoke(app, ["dataset", "info", str(out), "--json"])
    import json

    parsed = json.loads(as_json.output)
    assert parsed["done"] == 3 and parsed["experiments"] == 900 and len(parsed["best"]) == 3

    moved = runner.invoke(app, ["dataset", "transfer", str(out), "--workers", "1"])
    assert moved.exit_code == 0, moved.output
    assert "3 plants (0 from earlier runs), 6 experiments (0 failed)" in moved.output
    import re

    found = re.search(r"; (\d+) (plants?) found a better point", moved.output)
    assert found and (found.group(2) == "plant") == (found.group(1) == "1"), moved.output
    info = runner.invoke(app, ["dataset", "info", str(out)])
    assert "transfer pass (every other plant): 3/3 plants, 6 experiments (0 failed)" in info.output
    other = runner.invoke(app, ["dataset", "transfer", str(out), "--nearest", "1"])
    assert other.exit_code == 2 and "refusing to mix it with nearest = 1" in other.output


def test_dataset_command_errors_are_one_line(tmp_path):
    result = runner.invoke(app, ["dataset", "--problem", "nosuch", "-n", "2", "-o", str(tmp_path / "r")])
    assert result.exit_code == 2
    assert "unknown problem 'nosuch'" in result.output
    result = runner.invoke(app, ["dataset", "info", str(tmp_path)])
    assert result.exit_code == 2 and "manifest.json is missing" in result.output


def test_dataset_plan_from_toml_sweep_section(tmp_path):
    from calib.dataset import sweep_section

    toml = tmp_path / "family.toml"
    toml.write_text('[sweep]\nplants = 4\nplan = "lhs"\nplan_file = "plan.csv"\nkeep = 7\n')
    section = sweep_section(toml)
    assert section["plants"] == 4 and section["plan"] == "lhs" and section["keep"] == 7
    assert section["plan_file"] == str(tmp_path / "plan.csv")
    toml.write_text('[sweep]\nplantz = 4\n')
    import pytest

    from calib.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown key\\(s\\) \\['plantz'\\]"):
        sweep_section(toml)


FAULTY = Path(__file__).resolve().parents[1] / "dataset"


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_family_that_cannot_run_stops_the_sweep_before_spending_its_budget(tmp_path, monkeypatch, workers):
    from calib.dataset.store import RunStore

    monkeypatch.syspath_prepend(str(FAULTY))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(FAULTY), os.environ.get("PYTHONPATH", "")]))
    plan = tmp_path / "plan.csv"
    plan.write_text("mode,a\n9,0.1\n9,0.2\n9,0.3\n")
    out = tmp_path / "run"
    result = runner.invoke(app, ["dataset", "--problem", "faulty_family:make", "--plan", "table", "--plan-file", str(plan),
                                 "--optimizer", "random", "--budget", "50", "-k", "5", "--workers", workers, "-o", str(out)])
    assert result.exit_code == 2
    assert result.output.strip() == "error: faulty.fmu has no binary for this platform"
    assert not [e for e in RunStore(out).entries() if e.get("event") == "plant"]  # nothing stored as data
