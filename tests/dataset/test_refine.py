"""The refine pass: every plant runs its model's Meta-GLIS with the other plants' optima."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from calib.calibrate import meta_glis, model_settings, save_model_settings
from calib.dataset import SweepSettings, dataset_info, load_dataset, run_sweep
from calib.dataset.plan import plant_seeds
from calib.dataset.refine import refine_optima, refine_search
from calib.dataset.store import RunStore
from calib.dataset.transfer import transfer_optima
from calib.embed import load_embedding
from calib.embed.fit import model_is_current, train_model
from calib.errors import ConfigError, DataError
from calib.history import drive
from calib.problems import resolve_family
from calib.stored import StoredOptima

PROBLEM = {"name": "rosenbrock", "options": {"n": 3}}
KEEP, SWEEP, BUDGET = 10, 30, 8


def _sweep(path, n=6):
    run_sweep(PROBLEM, path, n=n, seed=3, workers=1, settings=SweepSettings(optimizer="random", budget=SWEEP, keep=KEEP))
    return path


def _model(dataset, path, stages="stored+local"):
    train_model(dataset, path, kind="pca", settings={"latent_dim": 2})
    save_model_settings(path, replace(model_settings(path), stages=stages, n_initial=3))
    return path


@pytest.fixture
def swept(tmp_path):
    return _sweep(tmp_path / "ds")


def _names(family):
    return [f"theta.{n}" for n in family.theta_space.names], [f"x.{n}" for n in family.x_space.names]


@pytest.mark.parametrize("stages", ["stored+local", "latent"])
def test_each_plant_runs_the_models_meta_glis_with_the_other_plants_optima(swept, tmp_path, stages):
    family = resolve_family(PROBLEM)
    theta_cols, x_cols = _names(family)
    transfer_optima(swept, workers=1)
    model = _model(swept, tmp_path / "model", stages)
    before = load_dataset(swept)
    summary = refine_optima(swept, model, budget=BUDGET, workers=2)
    assert (summary.plants, summary.resumed, summary.failed_evaluations) == (6, 0, 0)

    emb, settings = load_embedding(model), replace(model_settings(model), budget=BUDGET)
    store = RunStore(swept)
    evaluated = 0
    for i, own in before.groupby("instance"):
        theta = own[theta_cols].iloc[0].to_numpy(float)
        others = before[before.instance != i]
        stored = StoredOptima.from_dataset(others, family.theta_space.names, family.x_space.names, family.theta_space)
        known = own.loc[own["ok"], x_cols].to_numpy(float)
        opt_seed, eval_seed = plant_seeds(3, i)
        search = refine_search(emb, replace(settings, seed=int(opt_seed)), stored, theta, known, family.x_space, 6)
        expected = drive(search, family, theta, BUDGET, seed=eval_seed)
        rows = pd.read_parquet(swept / "parts" / f"refine-{i:06d}.parquet")
        np.testing.assert_array_equal(rows[x_cols].to_numpy(), expected.X)
        np.testing.assert_array_equal(rows["f"], expected.F)
        first = SWEEP + int(store.finished_pass("transfer")[i]["evaluations"])
        assert list(rows["info.eval"]) == list(range(first, first + BUDGET))
        # As a new plant's Meta-GLIS, with the *other* plants' optima: stage 1 is their best
        # points, nearest first, without those the plant already tried (its own best and the
        # points the transfer pass gave it), so no experiment repeats a stored point.
        unit = lambda X: {tuple(np.round(family.x_space.to_unit(x), 6)) for x in X}  # noqa: E731
        assert not unit(rows[x_cols].to_numpy()) & unit(known)
        if stages == "stored+local":
            untried = [x for x in stored.ordered_for(theta) if not unit([x]) & unit(known)]
            np.testing.assert_array_equal(rows[x_cols].to_numpy()[0], untried[0])
        evaluated += len(rows)
    assert summary.evaluations == evaluated == 6 * BUDGET

    after = load_dataset(swept)
    refined = pd.concat([pd.read_parquet(p) for p in sorted((swept / "parts").glob("refine-*"))])
    for i, rows in after.groupby("instance"):
        pool = np.concatenate([before.loc[before.instance == i, "f"], refined.loc[refined.instance == i, "f"]])
        np.testing.assert_array_equal(rows["f"], np.sort(pool)[:KEEP])
    gained = after.groupby("instance").f.min() < before.groupby("instance").f.min()
    assert summary.improved == int(gained.sum()) > 0
    # The pass changed the dataset: the model fitted before it is no longer current.
    assert not model_is_current(model, swept)
    refit = tmp_path / "refit"
    train_model(swept, refit, kind="pca", settings={"latent_dim": 2})
    assert model_is_current(refit, swept)
    info = dataset_info(swept)
    assert (info["refine_plants"], info["refine_experiments"], info["refine"]["budget"]) == (6, evaluated, BUDGET)
    # The summary says what each pass bought, from the rows: the refine pass's plants lowered
    # and the mean best before and after it.
    sweep_only = load_dataset(swept, passes=()).groupby("instance").f.min()
    assert info["pass_gains"]["transfer"]["mean_before"] == pytest.approx(sweep_only.mean(), rel=1e-12)
    assert info["pass_gains"]["refine"] == {"lowered": int(gained.sum()),
                                            "mean_before": pytest.approx(before.groupby("instance").f.min().mean(), rel=1e-12),
                                            "mean_after": pytest.approx(after.groupby("instance").f.min().mean(), rel=1e-12)}


def test_a_rerun_redoes_only_the_plants_without_a_part_and_refuses_other_inputs(swept, tmp_path):
    model = _model(swept, tmp_path / "model")
    first = refine_optima(swept, model, budget=BUDGET, workers=1)
    lost = swept / "parts" / "refine-000002.parquet"
    kept = pd.read_parquet(lost)
    lost.unlink()  # as a kill between the part and its journal line leaves it
    again = refine_optima(swept, model, budget=BUDGET, workers=1)
    assert (again.plants, again.resumed, again.evaluations) == (6, 5, len(kept))
    pd.testing.assert_frame_equal(pd.read_parquet(lost), kept)
    assert first.plants == 6

    with pytest.raises(DataError, match=r"other inputs \(budget: 8 -> 9\)"):
        refine_optima(swept, model, budget=9, workers=1)
    other = _model(swept, tmp_path / "other")
    with pytest.raises(DataError, match="other inputs .*model: "):
        refine_optima(swept, other, budget=BUDGET, workers=1)


def test_a_model_of_another_dataset_or_fitted_before_the_transfer_is_refused_before_any_experiment(swept, tmp_path):
    elsewhere = _sweep(tmp_path / "elsewhere", n=3)
    with pytest.raises(ConfigError, match="was fitted on .*elsewhere, not on"):
        refine_optima(swept, _model(elsewhere, tmp_path / "m1"), budget=BUDGET, workers=1)
    early = _model(swept, tmp_path / "m2")
    transfer_optima(swept, workers=1)
    with pytest.raises(ConfigError, match="fitted before the transfer pass"):
        refine_optima(swept, early, budget=BUDGET, workers=1)
    with pytest.raises(ConfigError, match="budget must be an integer >= 1"):
        refine_optima(swept, early, budget=0, workers=1)
    assert not list((swept / "parts").glob("refine-*"))


def test_an_unfinished_sweep_is_refused(tmp_path):
    from calib.dataset.store import part_name

    ds = _sweep(tmp_path / "ds", n=4)
    model = _model(ds, tmp_path / "model")
    (ds / "parts" / part_name(1)).unlink()
    with pytest.raises(DataError, match="holds 3 of 4 plants; finish the sweep .* before the refine pass"):
        refine_optima(ds, model, budget=BUDGET, workers=1)


def test_a_dask_cluster_gives_the_same_rows(swept, tmp_path):
    import shutil

    other = tmp_path / "copy"
    shutil.copytree(swept, other)
    refine_optima(swept, _model(swept, tmp_path / "m1"), budget=BUDGET, workers=1)
    refine_optima(other, _model(other, tmp_path / "m2"), budget=BUDGET, dask_workers=2)
    a, b = load_dataset(swept), load_dataset(other)
    assert len(list((other / "parts").glob("refine-*"))) == 6
    pd.testing.assert_frame_equal(a.drop(columns=[c for c in a if "seconds" in c]),
                                  b.drop(columns=[c for c in b if "seconds" in c]))
