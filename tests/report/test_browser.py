"""End to end: render a report and open it in headless Chromium (Debian's binary, via Playwright)."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from calib.bounds import gap_bound
from calib.manifest import read_manifest, write_json
from calib.report import render_report
from calib.report.figdata import percent

pytestmark = pytest.mark.browser


def test_validation_report_in_chromium(fixture_root, validation_dir, tmp_path, runs, chromium):
    html = tmp_path / "validation.html"
    summary = render_report(fixture_root, html)
    page = chromium.open_report(html, "report-validation.png")
    chromium.check_page(page, html)
    assert len(page.figures) == summary.figures
    bounds = json.loads((validation_dir / "bounds.json").read_text())
    gb = gap_bound(bounds["meta-glis vs de"]["psi"], runs.ALPHA, runs.DELTA)
    primary = page.sentences[0]  # the comparison against the reference comes first
    assert "the reference optimiser de" in primary
    for piece in (f"m = {gb.m} plants", f"k* = {gb.k_star}", f"eps_m = {gb.eps_m:.4f}", percent(gb.bound)):
        assert piece in primary, (piece, primary)
    assert "2 of 12 runs failed" in page.text
    # The paired comparison is on the page as a table and as a drawn figure of its intervals.
    from calib.compare import all_against_best_baseline

    history = pd.read_parquet(validation_dir / "history.parquet")
    first = all_against_best_baseline(history[history["method"] != "de"], [10], methods=["meta-glis"])[0]
    assert "Paired comparison: each method against the best other method" in page.text
    assert f"{first.wins} / {first.ties} / {first.losses}\t{first.verdict}" in page.text
    assert "Paired differences against the best other method" in page.text


def test_hostile_variable_names_show_as_text(tmp_path, runs, chromium):
    run = tmp_path / "validation"
    runs.write_validation(run, m=38)
    evil = '<img src=x onerror="console.error(1)"><script>console.error(2)</script>'
    manifest = read_manifest(run)
    manifest["problem"]["x_space"][0]["name"] = evil
    write_json(run / "manifest.json", manifest)
    history = pd.read_parquet(run / "history.parquet").rename(columns={"x.x1": f"x.{evil}"})
    history.to_parquet(run / "history.parquet")
    html = tmp_path / "evil.html"
    render_report(run, html)
    page = chromium.open_report(html, "report-escaping.png")
    chromium.check_page(page, html)  # an executed onerror or script would log a console error
    assert evil in page.svg_text


def test_a_calibration_session_in_chromium(rosen_run, tmp_path, chromium):
    from typer.testing import CliRunner

    from calib_cli.main import app

    run, html = tmp_path / "session", tmp_path / "session.html"
    invoke = lambda *a: CliRunner().invoke(app, [str(v) for v in a])  # noqa: E731
    assert invoke("calibrate", rosen_run["pca"], "-o", run, "--external", "--budget", 5, "--n-initial", 2).exit_code == 0
    for cost in (3.0, 2.0, 2.5):
        assert invoke("ask", run).exit_code == 0
        assert invoke("tell", run, "--cost", cost).exit_code == 0
    assert invoke("report", run, "-o", html).exit_code == 0
    page = chromium.open_report(html, "report-session.png")
    chromium.check_page(page, html)
    assert "Calibration session" in page.text and "Best hyperparameters so far (trial 1, J = 2)" in page.text
