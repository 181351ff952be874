"""The README's notebook runs as written (its sizes are small on purpose)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"

pytestmark = pytest.mark.slow  # the whole Rosenbrock pipeline: about 20 s


def test_readme_notebook_runs_the_pipeline(tmp_path, monkeypatch, capsys):
    code = re.search(r"<!-- notebook -->\n```python\n(.*?)```", README.read_text(), re.S).group(1)
    assert len(code.strip().splitlines()) <= 10
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(README), "exec"), {"__name__": "readme"})
    for stage in ("dataset", "model", "calibration", "validation"):
        assert (tmp_path / "runs" / "nb" / stage / "manifest.json").is_file()
    assert (tmp_path / "runs" / "nb" / "report.html").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "validated on 8 plants" in printed  # the validation covers the model's settings
