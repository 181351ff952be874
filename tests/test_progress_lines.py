"""Progress when output goes to a file or a pipe: plain lines on stderr instead of a silent bar."""

from __future__ import annotations

from typer.testing import CliRunner

from calib_cli.main import app


def test_a_sweep_writes_progress_lines_off_a_terminal(tmp_path):
    res = CliRunner().invoke(app, ["dataset", "--problem", "rosenbrock", "--problem-option", "n=2", "-n", "2",
                                   "--budget", "40", "-k", "3", "--workers", "1", "-o", str(tmp_path / "ds")])
    assert res.exit_code == 0, res.output
    # The count is in experiments (2 plants x 40), the plants are in the status.
    lines = [line for line in res.output.splitlines() if line.startswith("experiments: ")]
    assert lines and lines[-1].startswith("experiments: 80/80  plants 2/2")
