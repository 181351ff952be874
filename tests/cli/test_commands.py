"""The command line: every command and option explains itself; user errors are one line."""

import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from calib_cli.main import app

runner = CliRunner()


def _commands(group, prefix=()):
    for name, cmd in group.commands.items():
        yield prefix + (name,), cmd
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, prefix + (name,))


ROOT = typer.main.get_command(app)
ALL = list(_commands(ROOT))


def test_core_commands_are_registered():
    names = {" ".join(path) for path, _ in ALL}
    for expected in ("dataset", "dataset info", "train", "calibrate", "validate", "report", "benchmark rosenbrock", "demo"):
        assert expected in names


@pytest.mark.parametrize("path,cmd", ALL, ids=[" ".join(p) for p, _ in ALL])
def test_every_command_and_option_has_help(path, cmd):
    assert (cmd.help or "").strip(), f"calib {' '.join(path)} has no help text"
    for param in cmd.params:
        if getattr(param, "param_type_name", "") == "option" and param.name != "help":
            assert (param.help or "").strip(), f"option {param.opts} of calib {' '.join(path)} has no help"
    result = runner.invoke(app, list(path) + ["--help"])
    assert result.exit_code == 0, result.output


def test_python_dash_m_calib_runs_the_cli():
    out = subprocess.run([sys.executable, "-m", "calib", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("calib ")


def test_user_error_is_one_line_without_traceback(tmp_path):
    result = runner.invoke(app, ["validate", str(tmp_path), "-o", str(tmp_path / "v")])
    assert result.exit_code == 2
    lines = [l for l in result.output.splitlines() if l.strip()]
    assert len(lines) == 1 and "manifest.json is missing" in lines[0] and "Traceback" not in result.output


def test_command_defaults_are_the_librarys():
    from calib.validate import ValidationSettings

    import calib_cli.validate as cli

    lib = ValidationSettings()
    assert (cli.PLANTS, cli.SEED, cli.ALPHA, cli.DELTA, cli.REFERENCE, cli.REFERENCE_BUDGET, cli.METHODS) == (
        lib.plants, lib.seed, lib.alpha, lib.delta, lib.reference, lib.reference_budget, lib.methods)
    params = {p.name: p.default for p in typer.main.get_command(app).commands["validate"].params}
    assert params["plants"] == lib.plants and params["budget"] is None  # None: the model's Meta-GLIS settings
    params = {p.name: p.default for p in typer.main.get_command(app).commands["calibrate"].params}
    assert all(params[k] is None for k in ("budget", "delta", "rbf_epsilon", "initial", "n_initial", "transform"))


def test_progress_lines_off_a_terminal_write_counts_in_full(capsys, monkeypatch):
    from calib_cli import common

    monkeypatch.setattr(common, "LINE_EVERY", 0.0)
    with common.LineProgress() as bar:
        task = bar.add_task("validation experiments", total=None, status="1000 plants")
        bar.update(task, completed=0, total=100_100_000)
        bar.update(task, completed=2.5)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "validation experiments: 0/100100000  1000 plants"
    assert lines[-1] == "validation experiments: 2.5/100100000  1000 plants"


@pytest.mark.parametrize("path,cmd", ALL, ids=[" ".join(p) for p, _ in ALL])
def test_help_paragraphs_fill_the_terminal_width(path, cmd):
    # A docstring's own line breaks kept by the help would end lines early at a width other than
    # the source's (e.g. "... better points on a" / "plant in a" at 80 columns).
    result = runner.invoke(app, list(path) + ["--help"], terminal_width=80, env={"COLUMNS": "80"})
    text = result.output.split("╭")[0]  # the usage and description, before the option boxes
    lines = [line.rstrip() for line in text.splitlines()][2:]  # after the usage line
    for line, after in zip(lines, lines[1:]):
        if line.strip() and after.strip():  # the line is continued in its paragraph
            next_word = after.split()[0]
            assert len(line) + 1 + len(next_word) > 78, f"calib {' '.join(path)}: line ends early: {line!r}"
