"""Every command a user with their own FMU runs, on the hand-written FMUs, through the CLI."""

from __future__ import annotations

import json
import zipfile

import pytest
from typer.testing import CliRunner

from calib_cli.main import app

runner = CliRunner()


def _opts(families, *extra: str) -> list[str]:
    return [arg for item in (*families.TIMING_OPTIONS, *extra) for arg in ("-p", item)]


def test_simulate_runs_an_fmi3_fmu_and_o_is_the_run_directory(families, foreign_fmus, tmp_path):
    toml = families.write(tmp_path, foreign_fmus["Oscillator3"])
    out = tmp_path / "sim"
    res = runner.invoke(app, ["simulate", "--problem", str(toml), *_opts(families), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("J = ") and (out / "trajectories.csv").is_file()
    assert json.loads((out / "cost.json").read_text())["Ts"] == 0.02


def test_simulate_says_how_ts_meets_a_fixed_internal_step(families, foreign_fmus, tmp_path):
    toml = families.write(tmp_path, foreign_fmus["FixedStep3"], edits=[("N_p = {", "Ts = { default = 0.025 }\nN_p = {")])
    res = runner.invoke(app, ["simulate", "--problem", str(toml), *_opts(families), "-o", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    assert "Ts = 20 ms: rounded down to a whole number of the FMU's fixed internal step (10 ms)" in res.output


def test_simulate_reports_a_hang_in_one_line_with_exit_1(families, foreign_fmus, tmp_path):
    toml = families.write(tmp_path, foreign_fmus["Hang2"])
    res = runner.invoke(app, ["simulate", "--problem", str(toml), *_opts(families), "--timeout", "1.5",
                              "-o", str(tmp_path / "s")])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == ["experiment failed: timeout: Hang2.fmu gave no result within 1.5 s; "
                                               "the experiment was stopped"]


@pytest.mark.slow
def test_simulate_reports_an_abort_in_one_line_with_exit_1(families, foreign_fmus, tmp_path):
    toml = families.write(tmp_path, foreign_fmus["Abort2"])
    res = runner.invoke(app, ["simulate", "--problem", str(toml), *_opts(families), "-o", str(tmp_path / "s")])
    assert res.exit_code == 1 and len(res.output.strip().splitlines()) == 1
    assert "experiment failed: fmu crashed (signal 6, SIGABRT) in Abort2.fmu" in res.output


@pytest.mark.parametrize("args, message", [
    (["--seed", "-1"], "--seed"),
    (["-p", "T_exp=abc"], "problem option T_exp must be a number, got 'abc'"),
    (["-p", "horizon=3"], "unknown option(s) ['horizon']"),
])
def test_simulate_bad_options_are_one_line(families, foreign_fmus, tmp_path, args, message):
    toml = families.write(tmp_path, foreign_fmus["Oscillator2"])
    res = runner.invoke(app, ["simulate", "--problem", str(toml), *args, "-o", str(tmp_path / "s")])
    assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output


def _dataset(toml, out, families, *extra):
    options = [arg for item in families.TIMING_OPTIONS for arg in ("--problem-option", item)]
    return runner.invoke(app, ["dataset", "--problem", str(toml), *options, "-n", "2", "--budget", "2", "-k", "2",
                               "--optimizer", "random", "--workers", "1", "-o", str(out), *extra])


@pytest.mark.parametrize("edit, message", [
    (('states = ["x", "v"]', 'states = ["x", "vv"]'), "[model] states: 'vv' is not a variable of Oscillator2.fmu"),
    (('outputs = ["y", "s"]', 'outputs = ["y", "ss"]'), "output 'ss' is not a variable of the FMU (close matches: s"),
])
def test_dataset_refuses_a_bad_family_before_any_experiment(families, foreign_fmus, tmp_path, edit, message):
    toml = families.write(tmp_path, foreign_fmus["Oscillator2"], edits=[edit])
    res = _dataset(toml, tmp_path / "ds", families)
    assert res.exit_code == 2, res.output
    assert message in res.output and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "ds").exists()  # nothing was spent, nothing was written


def test_dataset_refuses_an_fmu_whose_binary_does_not_load(families, foreign_fmus, tmp_path):
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(foreign_fmus["Oscillator2"]) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, b"" if item.filename.startswith("binaries/") else zin.read(item))
    res = _dataset(families.write(tmp_path, broken), tmp_path / "ds", families)
    assert res.exit_code == 2 and "cannot load the FMU's binary" in res.output and "file too short" in res.output
    assert not (tmp_path / "ds").exists()


@pytest.mark.slow
def test_a_sweep_over_an_aborting_fmu_goes_on_and_exits_non_zero(families, foreign_fmus, tmp_path):
    toml = families.write(tmp_path, foreign_fmus["Abort2"])
    out = tmp_path / "ds"
    res = _dataset(toml, out, families)
    assert res.exit_code == 1, res.output
    assert "2/2 plants" in res.output and "every experiment of the sweep failed" in res.output
    info = runner.invoke(app, ["dataset", "info", str(out)])
    assert "experiments: 4 run, 4 failed" in info.output and "fmu crashed (signal 6, SIGABRT)" in info.output


@pytest.mark.parametrize("entry, message", [
    ("/etc/evil.txt", "has an absolute path"),
    ("binaries\\evil.txt", "contains a backslash"),
])
def test_archive_entries_that_could_escape_are_one_line_and_leave_no_folder(families, foreign_fmus, tmp_path,
                                                                           monkeypatch, entry, message):
    bad = tmp_path / "Bad.fmu"
    with zipfile.ZipFile(foreign_fmus["Oscillator2"]) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, zin.read(item))
        zout.writestr(entry, b"x")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    res = runner.invoke(app, ["simulate", "--problem", str(families.write(tmp_path, bad)), "-o", str(tmp_path / "s")])
    assert res.exit_code == 2 and message in res.output and len(res.output.strip().splitlines()) == 1
    assert list(scratch.iterdir()) == []


def test_inspect_shows_types_dimensions_and_this_versions_capabilities(foreign_fmus):
    res = runner.invoke(app, ["fmu", "inspect", str(foreign_fmus["Arrays3"])])
    assert res.exit_code == 0, res.output
    rows = {line.split("│")[1].strip(): line for line in res.output.splitlines() if line.count("│") > 3}
    assert "Float64[3]" in rows["y"] and "Float64[2]" in rows["u"] and "1 2" in rows["g"]
    assert "Default experiment: start 0, stop 2, step 0.001" in res.output
    fixed = runner.invoke(app, ["fmu", "inspect", str(foreign_fmus["FixedStep3"])])
    assert "fixedInternalStepSize=0.01" in fixed.output
    fmi2 = runner.invoke(app, ["fmu", "inspect", str(foreign_fmus["Oscillator2"])])
    assert fmi2.exit_code == 0
    for fmi3_only in ("fixedInternalStepSize", "hasEventMode", "providesIntermediateUpdate", "mightReturnEarly"):
        assert fmi3_only not in fmi2.output


def test_dataset_exits_non_zero_when_every_plant_failed(tmp_path, monkeypatch):
    import os
    from pathlib import Path

    faulty = Path(__file__).resolve().parents[1] / "dataset"  # faulty_family: mode 1 kills its worker
    monkeypatch.syspath_prepend(str(faulty))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(faulty), os.environ.get("PYTHONPATH", "")]))
    plan = tmp_path / "plan.csv"
    plan.write_text("mode,a\n1,0.1\n1,0.2\n")
    res = runner.invoke(app, ["dataset", "--problem", "faulty_family:make", "-p", "isolate=false", "--plan", "table", "--plan-file", str(plan),
                              "--optimizer", "random", "--budget", "3", "-k", "2", "--workers", "2",
                              "--retries", "0", "-o", str(tmp_path / "ds")])
    assert res.exit_code == 1, res.output
    assert "2/2 plants" in res.output and ", 2 failed;" in res.output and "every plant of the sweep failed" in res.output
