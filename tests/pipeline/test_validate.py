import json

import numpy as np
import pandas as pd
import pytest

from calib.bounds import gap_bound, performance_gap
from calib.errors import BoundError, ConfigError, DataError
from calib.validate import ValidationSettings, validate

SMALL = dict(plants=4, seed=1000, budget=12, glis_budget=12, reference="de", reference_budget=600,
             methods=("meta-glis", "glis", "stored", "meta-glis:stored+latent+local"), n_initial=4, require_bound=False)


@pytest.fixture(scope="module")
def val(rosen_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("val") / "v"
    s = ValidationSettings(**SMALL, extra_models=(f"floor={rosen_run['pca']}",))
    bounds = validate(rosen_run["pca"], out, s, workers=1)
    return out, bounds, s


def test_every_method_runs_on_every_plant(val):
    out, _, s = val
    final = pd.read_parquet(out / "final.parquet")
    methods = {"de", "meta-glis", "glis", "stored", "meta-glis:stored+latent+local", "floor[pca]"}
    assert set(final["method"]) == methods
    assert final.groupby("method").size().eq(s.plants).all()
    ev = final.set_index(["plant", "method"])["evals"]
    assert (ev.xs("meta-glis", level="method") == 12).all()
    assert (ev.xs("de", level="method") == 600).all()


def test_psi_and_bounds_are_computed_from_the_final_values(val):
    out, bounds, _ = val
    final = pd.read_parquet(out / "final.parquet").pivot(index="plant", columns="method", values="best_f")
    entry = bounds["meta-glis vs de"]
    np.testing.assert_allclose(entry["psi"], performance_gap(final["meta-glis"].to_numpy(), final["de"].to_numpy()))
    assert entry["bound"] is None and "at least m =" in entry["error"]
    assert json.loads((out / "bounds.json").read_text()).keys() == bounds.keys()
    # The floor of the latent space can never be beaten by a search in the same latent space.
    assert "meta-glis vs floor[pca]" in bounds


def test_resume_skips_finished_plants_and_refuses_changes(val, rosen_run):
    out, _, s = val
    stamp = {p.name: p.stat().st_mtime_ns for p in (out / "parts").glob("*.parquet")}
    validate(rosen_run["pca"], out, s, workers=1)
    assert {p.name: p.stat().st_mtime_ns for p in (out / "parts").glob("*.parquet")} == stamp
    with pytest.raises(ConfigError, match="settings differ in \\['budget'\\]"):
        validate(rosen_run["pca"], out, ValidationSettings(**{**SMALL, "budget": 13}, extra_models=s.extra_models), workers=1)


def test_a_model_refitted_in_place_is_not_mixed_into_its_old_validation(rosen_run, tmp_path):
    import shutil

    from calib.embed.fit import train_model

    model = tmp_path / "pca"
    shutil.copytree(rosen_run["pca"], model)
    s = ValidationSettings(**{**SMALL, "plants": 1, "methods": ("stored",)})
    validate(model, tmp_path / "v", s, workers=1)
    # The same fit again is the same model: the validation resumes.
    train_model(rosen_run["dataset"], model, kind="pca", settings={"latent_dim": 2})
    validate(model, tmp_path / "v", s, workers=1)
    from dataclasses import replace

    from calib.calibrate import guarantee_lines, guarantees, model_settings

    ran = replace(model_settings(model), budget=SMALL["budget"], n_initial=SMALL["n_initial"])
    here = str((tmp_path / "v").resolve())  # the copied model also holds the validations of its source
    matching, _ = guarantees(model, ran)
    assert [e["validation"] for e in matching].count(here) == 2
    train_model(rosen_run["dataset"], model, kind="pca", settings={"latent_dim": 1})
    with pytest.raises(ConfigError, match="model was refitted"):
        validate(model, tmp_path / "v", s, workers=1)
    # Its validations list still holds the old fit's line; calibrate must not offer it for this fit.
    assert (model / "validations.jsonl").read_text().count(here) == 2
    assert guarantees(model, ran) == ([], [])
    line, = guarantee_lines(model, ran)
    assert line.startswith("no guarantee: this model has not been validated"), line


def test_training_seed_is_refused(rosen_run, tmp_path):
    with pytest.raises(ConfigError, match="equals the training sweep's seed"):
        validate(rosen_run["pca"], tmp_path / "v", ValidationSettings(**{**SMALL, "seed": 0}), workers=1)


def test_too_few_plants_for_the_bound_fails_before_work(rosen_run, tmp_path):
    with pytest.raises(BoundError, match="at least m = 185 plants.*--no-bound"):
        validate(rosen_run["pca"], tmp_path / "v", ValidationSettings(**{**SMALL, "require_bound": True}), workers=1)
    assert not (tmp_path / "v").exists()


def test_a_bound_without_meta_glis_among_the_methods_fails_before_work(rosen_run, tmp_path):
    settings = ValidationSettings(**{**SMALL, "plants": 200, "methods": ("stored",), "require_bound": True})
    with pytest.raises(ConfigError, match=r"the bound is about meta-glis, which the methods \['stored'\] leave out"):
        validate(rosen_run["pca"], tmp_path / "v", settings, workers=1)
    assert not (tmp_path / "v").exists()


def test_the_cli_always_validates_meta_glis_beside_the_given_baselines():
    from calib_cli.validate import _methods

    assert _methods(None) == ("meta-glis", "glis")
    assert _methods(["stored"]) == ("meta-glis", "stored")
    assert _methods(["glis", "meta-glis", "glis", "meta-glis:latent"]) == ("meta-glis", "glis", "meta-glis:latent")


def test_bound_with_enough_plants_matches_pure_function(rosen_run, tmp_path):
    s = ValidationSettings(plants=12, seed=7, alpha=0.5, delta=0.5, budget=6, glis_budget=6, reference="de",
                           reference_budget=200, methods=("meta-glis",), n_initial=3)
    bounds = validate(rosen_run["pca"], tmp_path / "v", s, workers=2)
    entry = bounds["meta-glis vs de"]
    expected = gap_bound(np.asarray(entry["psi"]), 0.5, 0.5)
    assert entry["bound"] == pytest.approx(expected.to_dict())
    assert len(entry["psi"]) == 12


def test_outside_plants_lie_beyond_the_box_but_within_the_margin():
    from calib.problems.rosenbrock import RosenbrockFamily
    from calib.validate import sample_outside

    space = RosenbrockFamily(3).theta_space
    th = sample_outside(space, 200, seed=0, fraction=0.1)
    assert th.shape == (200, 4)
    assert not space.contains(th).any()
    assert space.contains(th, tol=0.1 + 1e-12).all()


def test_a_dask_cluster_gives_the_same_validation(val, rosen_run, tmp_path):
    """The same plants on a real local Dask cluster (two worker processes) as in this process."""
    out, _, s = val
    validate(rosen_run["pca"], tmp_path / "dask", s, dask_workers=2)
    cols = ["plant", "method", "best_f", "evals", "failures"]
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "dask" / "final.parquet")[cols],
                                  pd.read_parquet(out / "final.parquet")[cols])


@pytest.fixture
def faulty_model(tmp_path, monkeypatch):
    """A PCA model of the faulty test family (tests/dataset/faulty_family.py), importable by workers."""
    import os
    from pathlib import Path

    from calib.dataset import SweepSettings, run_sweep
    from calib.embed.fit import train_model

    here = Path(__file__).parents[1] / "dataset"
    monkeypatch.syspath_prepend(str(here))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(here), os.environ.get("PYTHONPATH", "")]))
    from faulty_family import write_plan

    # isolate=false: the test is about a validation surviving a worker process that dies.
    spec = {"name": "faulty_family:make", "options": {"marker_dir": str(tmp_path), "delay": 0.0, "isolate": False}}
    plan = write_plan(tmp_path / "plan.csv", [(0, 0.1), (0, -0.3), (0, 0.5), (0, 0.7)])
    run_sweep(spec, tmp_path / "data", plan="table", plan_file=plan, workers=1,
              settings=SweepSettings(optimizer="random", budget=12, keep=5))
    train_model(tmp_path / "data", tmp_path / "model", kind="pca", settings={"latent_dim": 1})
    return tmp_path / "model"


def test_a_plant_that_kills_its_worker_is_retried_or_reported_after_the_others(faulty_model, tmp_path):
    s = ValidationSettings(plants=4, seed=1000, budget=4, glis_budget=4, reference="de", reference_budget=40,
                           methods=("meta-glis",), n_initial=2, require_bound=False)
    # Plant 1 is SIGKILLed on its first attempt only (retried, then fine); plant 2 exits every time.
    thetas = np.array([[0, 0.2], [3, 0.4], [1, -0.2], [0, -0.6]])
    out = tmp_path / "v"
    with pytest.raises(DataError, match=r"validation plant\(s\) \[2\] crashed their worker process .*rerun the same command"):
        validate(faulty_model, out, s, thetas=thetas, workers=2)
    assert sorted(p.name for p in (out / "parts").glob("plant-*.parquet")) == [
        "plant-00000.parquet", "plant-00001.parquet", "plant-00003.parquet"]
    assert (tmp_path / "killed-0.400000").is_file()
    assert not (out / "final.parquet").exists()


def test_two_extra_models_of_one_kind_keep_their_own_labels_and_histories(rosen_run, tmp_path):
    import shutil

    twin = tmp_path / "pca-twin"
    shutil.copytree(rosen_run["pca"], twin)
    s = ValidationSettings(**{**SMALL, "plants": 2, "methods": ("meta-glis",)},
                           extra_models=(str(rosen_run["pca"]), str(twin)))
    validate(rosen_run["pca"], tmp_path / "v", s, workers=1)
    history = pd.read_parquet(tmp_path / "v" / "history.parquet")
    sizes = history.groupby(["plant", "method"]).size().unstack()
    assert {"meta-glis[pca]", "meta-glis[pca-twin]"} <= set(sizes.columns)
    assert (sizes[["meta-glis", "meta-glis[pca]", "meta-glis[pca-twin]"]] == 12).all().all()  # never merged
    with pytest.raises(ConfigError, match=r"would share a label"):
        ValidationSettings(**SMALL, extra_models=(str(rosen_run["pca"]), f"{tmp_path}/other/pca"))


def test_default_settings_give_a_bound_and_come_from_the_model(rosen_run):
    from calib.calibrate import MetaGLISSettings, model_settings

    s = ValidationSettings()  # the defaults are usable: m = 200 gives the bound at alpha 0.1, delta 0.05
    assert not s.resolved and s.plants == 200
    model = model_settings(rosen_run["pca"])
    assert model == MetaGLISSettings()  # trained without settings: the library's defaults
    resolved = s.with_calibration(model)
    assert resolved.calibration() == model and resolved.glis_budget == model.budget


def test_a_second_validation_into_a_directory_being_written_is_refused(rosen_run, tmp_path):
    from calib.manifest import DirLock

    with DirLock(tmp_path / "v", "validation"):
        with pytest.raises(DataError, match="another validation .* is writing"):
            validate(rosen_run["pca"], tmp_path / "v", ValidationSettings(**SMALL), workers=1)
    assert not (tmp_path / "v" / "manifest.json").exists()


def test_the_staged_meta_glis_records_its_stages(val):
    from calib.calibrate import MetaGLISSettings
    from calib.staged import _alternate

    out, _, _ = val
    h = pd.read_parquet(out / "history.parquet")
    staged = h[h["method"] == "meta-glis:stored+latent+local"]
    n = MetaGLISSettings().n_stored
    assert (staged[staged["eval"] == 0]["stage"] == 1).all() and staged["stage"].isin([1, 2, 3]).all()
    # The stored-optima stage evaluates the same points as the stored-optima baseline, in order
    # (with a latent stage, all n_stored of them: stage 1's patience is for stored+local).
    xs = [c for c in h.columns if c.startswith("x.")]
    for plant, rows in h.groupby("plant"):
        mine = rows[(rows["method"] == "meta-glis:stored+latent+local") & (rows["stage"] == 1)].sort_values("eval")[xs].to_numpy()
        stored = rows[rows["method"] == "stored"].sort_values("eval")[xs].to_numpy()[:n]
        np.testing.assert_array_equal(mine, stored[: len(mine)])
        # The start alternates them with the latent design; n_stored outlasts this budget of 12.
        kinds = rows[rows["method"] == "meta-glis:stored+latent+local"].sort_values("eval")["stage"].tolist()
        assert kinds == _alternate(n, kinds.count(2))[: len(kinds)] and len(mine) == kinds.count(1)
    # A model without a chosen start ('auto') runs the latent search alone: decoded points from the first one.
    assert (h[h["method"] == "meta-glis"]["stage"] == 2).all()


def test_results_table_and_paired_comparison(val):
    from calib.validate import results

    out, _, s = val
    table, comparisons = results(out)
    assert list(table.columns) == ["5", "10", "12"]
    assert {"meta-glis", "glis", "stored", "meta-glis:stored+latent+local", "de"} <= set(table.index)
    h = pd.read_parquet(out / "history.parquet")
    at10 = h[(h["method"] == "glis") & (h["eval"] < 10)].groupby("plant")["f"].min().mean()
    assert table.loc["glis", "10"] == pytest.approx(at10)
    assert [c.budget for c in comparisons] == [5, 10, 12]
    assert all(c.method == "meta-glis" and c.baseline != "de" and c.plants == s.plants for c in comparisons)


def test_the_papers_meta_glis_keeps_the_fixed_rbf_width_and_calibs_the_leave_one_out(rosen_run):
    from calib.problems import resolve_family
    from calib.stored import load_stored
    from calib.validate import METHODS, Context, _load_embedding

    family = resolve_family({"name": "rosenbrock", "options": {"n": 3}})
    from calib.calibrate import MetaGLISSettings

    settings = ValidationSettings(**{**SMALL, "methods": ("meta-glis", "meta-glis-lhs")}).with_calibration(MetaGLISSettings())
    stored = load_stored(rosen_run["dataset"], family.spec)
    ctx = Context(family, family.theta_space.lower, settings, 0, _load_embedding(rosen_run["pca"]), stored)
    paper = METHODS["meta-glis-lhs"][0](ctx)._glis.settings
    ours = METHODS["meta-glis"][0](ctx)._glis.settings
    assert (paper.eps_selection, paper.transform) == ("fixed", "none")
    assert (ours.eps_selection, ours.transform) == ("loo", "log")


@pytest.mark.parametrize("workers", [1, 2])
def test_progress_counts_experiments_of_every_method(rosen_run, tmp_path, workers):
    # In this process (one worker) and on a pool, the progress total is the plants' experiments
    # over the reference, the methods (each at its own budget) and an extra latent search, and the
    # last call reports all of them done.
    seen = []
    s = ValidationSettings(plants=2, seed=1000, budget=12, glis_budget=10, reference="de", reference_budget=300,
                           methods=("meta-glis", "glis", "stored"), n_initial=4, require_bound=False,
                           extra_models=(f"nelder-mead={rosen_run['pca']}",))
    validate(rosen_run["pca"], tmp_path / "v", s, workers=workers, progress=lambda done, total: seen.append((done, total)))
    final = pd.read_parquet(tmp_path / "v" / "final.parquet")
    per_plant = 300 + 12 + 10 + 12 + 12
    assert final.groupby("plant")["evals"].sum().tolist() == [per_plant, per_plant]
    assert {total for _, total in seen} == {2 * per_plant}
    assert seen[0] == (0, 2 * per_plant) and seen[-1] == (2 * per_plant, 2 * per_plant)
    done = [d for d, _ in seen]
    assert done == sorted(done)


def test_benchmark_results_table_carries_the_paired_comparison_of_every_method(val):
    from calib.benchmark import format_table, results_table
    from calib.compare import against_best_baseline
    from calib.validate import load_history

    out, _, s = val
    table = results_table(out, (5, 12))
    rows = table["comparisons"]
    methods = set(table["methods"])
    # Every method at every budget, against the best other method (never the reference, de).
    assert {(r["method"], r["budget"]) for r in rows} == {(m, b) for m in methods for b in (5, 12)}
    assert all(r["baseline"] in methods - {r["method"]} for r in rows)
    h = load_history(out)
    direct = against_best_baseline(h[h["method"] != "de"], "glis", (12,))[0]
    stored = next(r for r in rows if r["method"] == "glis" and r["budget"] == 12)
    assert stored == direct.to_dict()
    assert stored["wins"] + stored["ties"] + stored["losses"] == s.plants
    text = format_table(table).split("each method against the best other method")[1]
    line = next(l for l in text.splitlines() if l.startswith("glis ") and l.split()[1] == "12")
    assert line.split()[-1] == direct.verdict and f"{direct.wins}/{direct.ties}/{direct.losses}" in line


def test_a_reference_of_the_methods_own_budget_is_a_baseline_and_a_long_one_is_not(rosen_run, tmp_path, val):
    from calib.validate import results

    # GLIS in x at the methods' budget (as in the demo) is compared like any other method.
    short = ValidationSettings(plants=3, seed=1000, budget=12, glis_budget=12, reference="glis", reference_budget=12,
                               methods=("meta-glis",), n_initial=4, require_bound=False)
    validate(rosen_run["pca"], tmp_path / "short", short, workers=1)
    table, comparisons = results(tmp_path / "short")
    assert comparisons and {c.baseline for c in comparisons} == {"glis"}
    assert table.loc["glis"].notna().all()  # a row read at every budget, like the methods
    # The benchmark's table alike: the only other method there is GLIS in x, its baseline.
    from calib.benchmark import results_table

    bench = results_table(tmp_path / "short", (5, 12))
    assert set(bench["methods"]) == {"meta-glis"} and {r["baseline"] for r in bench["comparisons"]} == {"glis"}
    assert [r["budget"] for r in bench["comparisons"]] == [5, 12]
    # DE at 600 experiments stands in for the optimum: never the baseline, read at its final value.
    table, comparisons = results(val[0])
    assert "de" not in {c.baseline for c in comparisons}
    assert table.loc["de"].notna().sum() == 1
