"""Rendering pages from run directories: partial runs, escaping, size, the CLI."""

from __future__ import annotations

import json
import re
from html import escape as html_escape

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib import bounds as B
from calib.errors import DataError
from calib.manifest import read_manifest, write_json, write_manifest
from calib.report import render_report, templates_dir
from calib.report.provenance import fmu_checksums
from calib.report.render import script_json
from calib.report.sections import fmt

EVIL = '</script><script>alert("x")</script><b>'


def _figures(html: str) -> list[dict]:
    block = re.search(r'<script type="application/json" id="calib-figures">(.*?)</script>', html, re.DOTALL)
    return json.loads(block.group(1))


def test_templates_are_found_and_plotly_is_inlined_once(validation_dir, tmp_path):
    assert (templates_dir() / "report.html.j2").is_file()
    summary = render_report(validation_dir, tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert html.count("plotly.js v") >= 1 and html.count("<script") == 3
    assert "cdn" not in re.sub(r"<script>.*?</script>", "", html, flags=re.DOTALL).lower()
    figures = _figures(html)
    assert len(figures) == summary.figures >= 7
    assert all(f'id="{f["id"]}"' in html for f in figures)
    assert summary.guarantees[0].startswith("With probability at least 1 - delta = 90 %")


def test_user_strings_are_escaped_in_html_and_in_script_json(tmp_path, runs):
    run = tmp_path / "validation"
    runs.write_validation(run, m=38)
    manifest = read_manifest(run)
    manifest["problem"]["x_space"][0]["name"] = EVIL
    manifest["settings"]["note"] = EVIL
    write_json(run / "manifest.json", manifest)
    history = pd.read_parquet(run / "history.parquet").rename(columns={"x.x1": f"x.{EVIL}"})
    history.to_parquet(run / "history.parquet")
    render_report(run, tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert EVIL not in html
    assert "&lt;/script&gt;&lt;script&gt;alert" in html  # the settings shown in provenance
    axis_titles = [axis["title"]["text"] for f in _figures(html) for key, axis in f["layout"].items()
                   if key.startswith("xaxis") and isinstance(axis, dict) and axis.get("title")]
    # As entities: plotly reads a subset of HTML in labels, so the literal string is shown as text.
    assert html_escape(EVIL, quote=False) in axis_titles
    assert "<" not in script_json({"a": "</script>"}) and json.loads(script_json({"a": "</script>"})) == {"a": "</script>"}


def test_a_dataset_only_run_says_what_is_missing(tmp_path):
    run = tmp_path / "demo"
    write_manifest(run, "demo", settings={})
    summary = render_report(run, tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert any("no meta-dataset" in m for m in summary.missing)
    assert any("no validation" in m for m in summary.missing)
    assert "No guarantee yet" in html


def test_a_validation_still_running_renders_with_a_note(tmp_path, runs):
    run = tmp_path / "validation"
    runs.write_validation(run, m=38)
    (run / "bounds.json").unlink()
    (run / "final.parquet").unlink()
    summary = render_report(run, tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert "bounds.json is missing" in html and summary.guarantees == []
    assert summary.figures >= 4  # convergence and hyperparameters still drawn from history


def test_not_a_run_directory_is_one_clear_error(tmp_path):
    with pytest.raises(DataError, match="holds no calib run"):
        render_report(tmp_path, tmp_path / "r.html")
    with pytest.raises(DataError, match="does not exist"):
        render_report(tmp_path / "nope", tmp_path / "r.html")


def test_a_100_plant_validation_stays_under_10_mb(tmp_path, runs):
    run = tmp_path / "validation"
    runs.write_validation(run, m=100, n=20, budget=100, reference_budget=400)
    summary = render_report(run, tmp_path / "r.html")
    assert summary.bytes < 10e6, summary.bytes


def test_cli_writes_the_page_and_reports_errors_in_one_line(validation_dir, tmp_path):
    from calib_cli.main import app

    out = tmp_path / "page.html"
    result = CliRunner().invoke(app, ["report", str(validation_dir), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file() and "wrote" in result.output and "With probability" in result.output
    bad = CliRunner().invoke(app, ["report", str(tmp_path / "missing"), "-o", str(out)])
    assert bad.exit_code == 2
    assert "does not exist" in bad.output and "Traceback" not in bad.output


def test_calibration_section_draws_the_run_and_tables_the_result(tmp_path, runs):
    from calib.report.render import build_sections

    frame = runs.write_calibration(tmp_path / "calibration")
    (section,), _, _ = build_sections(tmp_path / "calibration")
    conv = section.figures[0]
    best = next(t for t in conv.data if t["name"] == "best so far")
    expected = np.minimum.accumulate(np.where(frame["ok"], frame["f"], np.inf))
    assert best["y"] == [None if not np.isfinite(v) else v for v in expected]
    failed = next(t for t in conv.data if t["name"].startswith("failed"))
    assert failed["name"] == "failed (1)" and failed["x"] == [4.0]
    (table,) = [b for b in section.blocks if not hasattr(b, "data")]
    i = int(np.argmin(np.where(frame["ok"], frame["f"], np.inf)))
    assert table.rows[0][1] == fmt(frame["x.x1"].iloc[i])
    assert f"best f = {fmt(frame['f'].iloc[i])}" in table.title
    assert any(f.title == "Latent points tried" for f in section.figures)


def test_a_real_closed_loop_simulation_is_drawn_from_its_files(tmp_path):
    try:
        from calib.simulate import run_simulation
        from calib.problems.cartpole import default_fmu
    except ImportError as exc:
        pytest.skip(f"the closed loop is not in this checkout: {exc}")
    if not default_fmu().is_file():
        pytest.skip(f"{default_fmu()} is not built")
    from calib.report.render import build_sections

    run_simulation("cartpole", {"T_exp": 2.0}, out=tmp_path / "sim", fmt="parquet")
    traj = pd.read_parquet(tmp_path / "sim" / "trajectories.parquet")
    (section,), _, _ = build_sections(tmp_path / "sim")
    (fig,) = section.figures
    p = next(t for t in fig.data if t["name"] == "measured" and t.get("yaxis", "y") == "y")
    grid = np.asarray(p["x"], float)
    np.testing.assert_allclose(p["y"], np.interp(grid, traj["t"], traj["p"]))
    cost = json.loads((tmp_path / "sim" / "cost.json").read_text())
    assert f"J = {fmt(cost['J'])}" in section.intro[0]
    (where, digest), = fmu_checksums(section.run.manifest)
    assert where.startswith("inputs.fmu") and len(digest) == 64


def test_comparisons_without_a_bound_are_summarised_once_per_validation(tmp_path, runs):
    runs.write_validation(tmp_path / "small", m=10)
    summary = render_report(tmp_path / "small", tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    (sentence,) = summary.guarantees
    need = B.minimum_validation_size(runs.ALPHA, runs.DELTA)
    assert sentence.startswith("No guarantee from small yet") and f"at least m = {need}" in sentence
    # The way out, as the CLI's refusal gives it: the command for m = need (this run's levels are
    # not the defaults, so they are in it) or --no-bound.
    command = (f"calib validate MODEL_DIR -o {tmp_path / 'small'}-m{need} -m {need} --seed 7 --alpha {runs.ALPHA:g} "
               f"--delta {runs.DELTA:g} --reference-budget 200")
    assert command in sentence and "--no-bound" in sentence
    assert html_escape(command, quote=True) in html or html_escape(command, quote=False) in html
    assert html.count('class="claim nobound"') == 1
    assert "meta-glis vs de" in html and "meta-glis vs glis" in html


def test_a_malformed_run_is_reported_on_the_page_and_the_others_still_render(fixture_root, tmp_path):
    import shutil

    root = tmp_path / "run"
    shutil.copytree(fixture_root, root)
    bad = root / "broken"
    write_manifest(bad, "validation", settings={"alpha": "not a number"})
    summary = render_report(root, tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert "This run could not be drawn: ValueError" in html
    assert any(p.startswith("broken: ValueError") for p in summary.problems)
    assert summary.guarantees and summary.guarantees[0].startswith("With probability")


def test_the_validation_section_tables_and_plots_the_paired_comparison(validation_dir, runs):
    from calib.compare import all_against_best_baseline
    from calib.report.render import build_sections

    sections, _, _ = build_sections(validation_dir)
    (sec,) = [s for s in sections if s.run.kind == "validation"]
    table = next(b for b in sec.blocks if getattr(b, "title", "").startswith("Paired comparison"))
    history = pd.read_parquet(validation_dir / "history.parquet")
    budgets = sorted({int(r[1]) for r in table.rows})
    expected = all_against_best_baseline(history[history["method"] != "de"], budgets, methods=["glis", "meta-glis"])
    assert [(r[0], int(r[1]), r[2]) for r in table.rows] == [(e.method, e.budget, e.baseline) for e in expected]
    assert [r[-1] for r in table.rows] == [e.verdict for e in expected]
    assert [r[7] for r in table.rows] == [f"{e.wins} / {e.ties} / {e.losses}" for e in expected]
    # The stand-in meta-glis searches around the reference's optimum: better than glis everywhere.
    assert {e.verdict for e in expected if e.method == "meta-glis"} == {"better"}
    fig = next(f for f in sec.figures if f.title.startswith("Paired differences"))
    trace = next(t for t in fig.data if t["name"] == "meta-glis")
    mine = [e for e in expected if e.method == "meta-glis"]
    np.testing.assert_allclose(trace["y"], [e.mean_difference for e in mine])
    np.testing.assert_allclose(trace["error_y"]["array"], [e.high - e.mean_difference for e in mine])
    np.testing.assert_allclose(trace["error_y"]["arrayminus"], [e.mean_difference - e.low for e in mine])


def test_a_benchmark_page_shows_its_stored_paired_comparison(validation_dir, tmp_path):
    import shutil

    from calib.benchmark import results_table
    from calib.report.render import build_sections

    root = tmp_path / "bench"
    shutil.copytree(validation_dir, root / "test")
    table = results_table(root / "test", (10, 30))
    write_manifest(root, "benchmark", settings={}, seeds={}, problem={})
    write_json(root / "results.json", table)
    sections, _, _ = build_sections(root)
    (sec,) = [s for s in sections if s.run.kind == "benchmark"]
    shown = next(b for b in sec.blocks if getattr(b, "title", "").startswith("Paired comparison"))
    assert [(r[0], r[1], r[-1]) for r in shown.rows] == [(c["method"], str(c["budget"]), c["verdict"])
                                                          for c in table["comparisons"]]
    assert any(f.title.startswith("Paired differences") for f in sec.figures)


def test_a_reference_of_the_methods_own_budget_is_a_baseline_like_the_others(tmp_path, runs):
    # The demo's reference is GLIS in x at Meta-GLIS's budget: a peer, so it is compared with;
    # a reference of 200 experiments against 30 (the fixture above) stands in for the optimum.
    from calib.report.render import build_sections

    runs.write_validation(tmp_path / "peer", m=10, budget=30, reference_budget=30)
    sections, _, _ = build_sections(tmp_path / "peer")
    (sec,) = [s for s in sections if s.run.kind == "validation"]
    table = next(b for b in sec.blocks if getattr(b, "title", "").startswith("Paired comparison"))
    assert {r[0] for r in table.rows} == {"meta-glis", "glis"}
    assert "de" in {r[2] for r in table.rows}


def test_a_dataset_page_shows_what_each_pass_did_to_the_instance_optima(tmp_path):
    from calib.dataset import SweepSettings, load_dataset, run_sweep
    from calib.dataset.transfer import transfer_optima
    from calib.report.render import build_sections

    ds = tmp_path / "ds"
    run_sweep({"name": "rosenbrock", "options": {"n": 3}}, ds, n=5, seed=3, workers=1,
              settings=SweepSettings(optimizer="random", budget=20, keep=5))
    transfer_optima(ds, workers=1)
    sections, _, _ = build_sections(ds)
    (sec,) = [s for s in sections if s.run.kind == "dataset"]
    fig = next(f for f in sec.figures if f.title == "Best value per instance")
    best = {name: load_dataset(ds, passes=passes).groupby("instance").f.min()
            for name, passes in (("after the sweep", ()), ("after the transfer pass", ("transfer",)))}
    assert [t["name"] for t in fig.data] == list(best)
    for trace in fig.data:
        np.testing.assert_allclose(sorted(set(trace["x"])), sorted(best[trace["name"]]))
    lowered = int((best["after the transfer pass"] < best["after the sweep"]).sum())
    assert lowered > 0  # random search on 5 plants: some plant's best is another's
    assert any(f"The transfer pass lowered the best point of {lowered} of 5 instances" in line for line in sec.intro)
