"""calib ask / tell / status: one line for every mistake, and two processes never corrupt a session."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from calib_cli.main import app

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def session(rosen_run, tmp_path):
    run = tmp_path / "s"
    r = invoke("calibrate", rosen_run["pca"], "-o", run, "--external", "--budget", 6, "--n-initial", 3)
    assert r.exit_code == 0 and "started a session" in r.stdout, r.output
    return run


def test_ask_prints_the_point_by_name_and_writes_it(session):
    table = invoke("ask", session)
    assert table.exit_code == 0 and table.stdout.startswith(f"trial 0 of {session}")
    record = json.loads((session / "ask.json").read_text())
    assert list(record["x"]) == ["x1", "x2", "x3"] and record["trial"] == 0
    assert json.loads(invoke("ask", session, "--format", "json").stdout) == record
    toml = invoke("ask", session, "--format", "toml").stdout
    assert "trial = 0" in toml and "[settings]" in toml
    bad = invoke("ask", session, "--format", "yaml")
    assert bad.exit_code != 0 and "json, toml or table" in bad.output


def test_mistakes_are_one_line_before_anything_is_recorded(session, tmp_path):
    cases = [
        (("tell", session, "--cost", 1.0), "no point of"),
        (("ask", tmp_path / "nowhere"), "holds no calibration session"),
        (("tell", session), "exactly one of --cost, --trajectory or --failed"),
        (("tell", session, "--cost", 1.0, "--failed", "x"), "exactly one of"),
    ]
    for args, message in cases:
        r = invoke(*args)
        assert r.exit_code == 2 and message in r.output and len(r.output.strip().splitlines()) == 1, r.output
    invoke("ask", session)
    r = invoke("tell", session, "--trajectory", __file__)
    assert r.exit_code == 2 and "no closed-loop cost" in r.output  # Rosenbrock has no trajectories
    r = invoke("tell", session, "--cost", 1.0, "--trial", 5)
    assert r.exit_code == 2 and "trial 5 is not the one waiting" in r.output
    r = invoke("calibrate", tmp_path / "nowhere", "-o", tmp_path / "x", "--external")
    assert r.exit_code == 2 and "not a calib run directory" in r.output
    assert not (session / "history.parquet").exists()


def test_tell_and_status_show_the_experiments(session):
    invoke("ask", session)
    r = invoke("tell", session, "--cost", 4.25)
    assert r.exit_code == 0 and "trial 0: J = 4.25; best so far J = 4.25 at trial 0; 1 of 6" in r.stdout
    invoke("ask", session)
    r = invoke("tell", session, "--failed", "emergency stop: the cart hit the end stop")
    assert r.exit_code == 0 and "failed: emergency stop" in r.stdout
    status = invoke("status", session).stdout
    assert "2 of 6 experiments told" in status and "theta unknown" in status
    assert "failed: emergency stop: the cart hit the end stop" in status
    assert "best so far: trial 0, J = 4.25" in status and "guarantee:" in status
    # The same start again continues the session; other settings are refused.
    again = invoke("calibrate", json.loads((session / "manifest.json").read_text())["inputs"]["model_dir"],
                   "-o", session, "--external", "--budget", 6, "--n-initial", 3)
    assert again.exit_code == 0 and "continuing the session" in again.stdout and "2 experiments told" in again.stdout
    other = invoke("calibrate", json.loads((session / "manifest.json").read_text())["inputs"]["model_dir"],
                   "-o", session, "--external", "--budget", 9)
    assert other.exit_code == 2 and "another settings" in other.output


@pytest.mark.slow
def test_two_processes_telling_at_once_record_one_result(session):
    """Two shells tell the waiting point at the same moment: one is recorded, the other refused.
    (Each is a fresh process: the session they continue is the one on disk.)"""
    assert invoke("ask", session).exit_code == 0
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    procs = [subprocess.Popen([sys.executable, "-m", "calib_cli.main", "tell", str(session), "--cost", str(v)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for v in (1.0, 2.0)]
    outs = [(p.wait(timeout=300), *p.communicate()) for p in procs]
    codes = sorted(code for code, _, _ in outs)
    assert codes == [0, 2], outs
    refused = next(err for code, _, err in outs if code == 2)
    assert "no point of" in refused and len(refused.strip().splitlines()) == 1
    lines = [json.loads(line) for line in (session / "journal.jsonl").read_text().splitlines()]
    assert [e["event"] for e in lines] == ["ask", "tell"]
    # Both were new processes that found the session on disk; this one continues after them.
    assert json.loads(invoke("ask", session, "--format", "json").stdout)["trial"] == 1

def test_report_renders_the_session_from_its_files(session, tmp_path):
    for cost in (3.0, 2.0):
        invoke("ask", session)
        invoke("tell", session, "--cost", cost)
    invoke("ask", session)
    invoke("tell", session, "--failed", "aborted before the start")
    r = invoke("report", session, "-o", tmp_path / "r.html")
    assert r.exit_code == 0, r.output
    page = (tmp_path / "r.html").read_text()
    for heading in ("Calibration session", "Convergence of the session", "Experiments",
                    "Best hyperparameters so far (trial 1, J = 2)", "Hyperparameters tried against the training optima"):
        assert heading in page, heading
    assert "could not be drawn" not in page and "failed: aborted before the start" in page
    from markupsafe import escape  # the page's own escaping (Jinja autoescape)

    # Whatever the model's validations say (other tests validate this shared model), as status says it.
    guarantee = json.loads((session / "result.json").read_text())["guarantee"]
    assert guarantee.startswith(("no guarantee", "guarantee")) and f"Guarantee: {escape(guarantee)}" in page


def test_the_cli_and_the_python_api_continue_each_others_session(session, rosen_run, tmp_path):
    from calib import Calibration

    notebook = Calibration.open(session)
    x = notebook.ask()
    assert json.loads(invoke("ask", session, "--format", "json").stdout)["x"] == dict(zip(notebook.names, x.tolist()))
    assert invoke("tell", session, "--cost", 7.0).exit_code == 0
    assert notebook.history()["f"].tolist() == [7.0]
    y = notebook.ask()
    notebook.tell(y, 6.0)
    assert "best so far: trial 1, J = 6" in invoke("status", session).stdout


def test_an_out_of_distribution_theta_warns_at_the_start(rosen_run, tmp_path):
    r = invoke("calibrate", rosen_run["pca"], "-o", tmp_path / "ood", "--external", "--theta", "A=5000")
    assert r.exit_code == 0 and "warning: theta lies outside the training distribution: A=5000" in r.output
    assert "initial design from all training optima" in r.stdout
    assert "A = 5000" in invoke("status", tmp_path / "ood").stdout
