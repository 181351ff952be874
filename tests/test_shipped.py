"""What calib ships (calib.shipped) and the wheel that carries it: every package, the FMUs, the templates.

An installed calib finds its FMUs and templates through the import system (calib.shipped), so a
file left out of the wheel is a cart-pole that cannot run after ``pip install .``.
"""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("wheel")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "--no-cache-dir", "-w", str(out), str(ROOT)],
        capture_output=True, text=True, cwd=out,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    (path,) = out.glob("calib-*.whl")
    return path, build.stdout + build.stderr


@pytest.mark.slow
def test_wheel_holds_every_package_and_the_shipped_files(wheel):
    path, _ = wheel
    names = set(zipfile.ZipFile(path).namelist())
    packages = sorted(p.parent.relative_to(ROOT).as_posix() for p in (ROOT / "calib").rglob("__init__.py"))
    for package in packages:
        assert f"{package}/__init__.py" in names, f"{package} is not in the wheel"
    for cli_module in (ROOT / "cli").glob("*.py"):
        assert f"calib_cli/{cli_module.name}" in names
    shipped = {p.name for p in (ROOT / "fmus").iterdir() if p.suffix in (".fmu", ".casadi", ".json")}
    assert {"CartPole.fmu", "CartPole_fmi3.fmu", "CartPole.casadi", "CartPole.casadi.json"} <= shipped
    for name in shipped:
        assert f"calib/fmus/{name}" in names, f"fmus/{name} is not in the wheel"
    for name in ("report.html.j2", "report.css"):
        assert f"calib/report_templates/{name}" in names
    assert not any(n.startswith(("tests/", "bench/", "models/")) for n in names)


@pytest.mark.slow
def test_wheel_build_gives_no_packaging_warning(wheel):
    _, log = wheel
    # setuptools warns when a folder is importable but not a declared package; byte-compiling
    # notices are pip's own and harmless.
    warnings = [line.strip() for line in log.splitlines()
                if re.search(r"warn", line, re.I) and "byte-compiling is disabled" not in line]
    assert warnings == []


def test_shipped_files_are_found_through_the_import_system():
    from calib.errors import FMUError
    from calib.shipped import shipped_fmu, shipped_fmus, templates_dir

    assert {"CartPole", "CartPole_fmi3", "DCMotor"} <= set(shipped_fmus())
    assert shipped_fmu("CartPole.fmu") == shipped_fmu("CartPole")
    assert shipped_fmu("CartPole").with_suffix(".casadi").is_file()
    assert (templates_dir() / "report.html.j2").is_file()
    with pytest.raises(FMUError, match="did you mean 'CartPole'"):
        shipped_fmu("Cartpole")


def test_fmu_inspect_takes_a_shipped_name(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from calib_cli.main import app

    monkeypatch.chdir(tmp_path)  # outside the checkout: no fmus/ folder here
    result = CliRunner().invoke(app, ["fmu", "inspect", "CartPole_fmi3"])
    assert result.exit_code == 0 and "FMI version: 3.0" in result.output
    result = CliRunner().invoke(app, ["fmu", "inspect", "CartPoel"])
    assert result.exit_code == 2
    assert "no file CartPoel, and no shipped FMU called 'CartPoel' (did you mean 'CartPole'?)" in result.output
