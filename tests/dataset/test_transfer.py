"""The transfer pass: every plant tries the other plants' best points; the K best are re-ranked."""

import json

import numpy as np
import pandas as pd
import pytest

from calib.dataset import SweepSettings, dataset_info, load_dataset, run_sweep
from calib.dataset.transfer import SOURCE, transfer_optima
from calib.errors import DataError
from calib.problems import resolve_family
from calib.stored import StoredOptima

PROBLEM = {"name": "rosenbrock", "options": {"n": 3}}
KEEP = 10


@pytest.fixture
def swept(tmp_path):
    run_sweep(PROBLEM, tmp_path / "ds", n=6, seed=3, workers=1,
              settings=SweepSettings(optimizer="random", budget=30, keep=KEEP))
    return tmp_path / "ds"


def _names(family):
    return [f"theta.{n}" for n in family.theta_space.names], [f"x.{n}" for n in family.x_space.names]


def test_every_plant_tries_the_best_point_of_every_other_plant(swept):
    family = resolve_family(PROBLEM)
    theta_cols, x_cols = _names(family)
    own = load_dataset(swept)
    best = own[own["rank"] == 0].set_index("instance")
    summary = transfer_optima(swept, workers=1)
    assert (summary.plants, summary.evaluations, summary.failed_evaluations) == (6, 30, 0)

    for i in best.index:
        rows = pd.read_parquet(swept / "parts" / f"transfer-{i:06d}.parquet")
        assert sorted(rows[SOURCE]) == [j for j in best.index if j != i]
        X = best.loc[rows[SOURCE], x_cols].to_numpy()
        np.testing.assert_array_equal(rows[x_cols].to_numpy(), X)
        np.testing.assert_array_equal(rows["f"], family.values(X, best.loc[i, theta_cols].to_numpy(float)))
        assert list(rows["info.eval"]) == list(range(30, 35))  # after the plant's 30 sweep experiments

    data = load_dataset(swept)
    transferred = pd.concat([pd.read_parquet(p) for p in sorted((swept / "parts").glob("transfer-*"))])
    for i, rows in data.groupby("instance"):
        pool = np.concatenate([own.loc[own.instance == i, "f"], transferred.loc[transferred.instance == i, "f"]])
        # The K best of the plant's own and transferred experiments, ranked 0..K-1.
        np.testing.assert_array_equal(rows["f"], np.sort(pool)[:KEEP])
        assert list(rows["rank"]) == list(range(KEEP))
    assert summary.improved == int((data.groupby("instance").f.min() < own.groupby("instance").f.min()).sum())
    assert summary.improved > 0
    assert data[SOURCE].notna().any()
    raw = load_dataset(swept, passes=())
    pd.testing.assert_frame_equal(raw, own)

    info = dataset_info(swept)
    assert (info["transfer_plants"], info["transfer_experiments"]) == (6, 30)
    assert info["transfer"]["nearest"] is None


def test_nearest_tries_only_the_plants_nearest_in_theta(swept):
    family = resolve_family(PROBLEM)
    theta_cols, _ = _names(family)
    best = load_dataset(swept).query("rank == 0").set_index("instance")
    transfer_optima(swept, nearest=2, workers=1)
    unit = family.theta_space.to_unit(best[theta_cols].to_numpy(float))
    for row, i in enumerate(best.index):
        d = np.linalg.norm(unit - unit[row], axis=1)
        d[row] = np.inf
        expected = sorted(best.index[np.argsort(d, kind="stable")[:2]])
        rows = pd.read_parquet(swept / "parts" / f"transfer-{i:06d}.parquet")
        assert sorted(rows[SOURCE]) == expected


def test_resume_skips_done_plants_and_refuses_another_setting(swept):
    first = transfer_optima(swept, workers=1)
    # A plant whose part is lost (a kill before its journal line) is the only one redone.
    (swept / "parts" / "transfer-000002.parquet").unlink()
    again = transfer_optima(swept, workers=1)
    assert (again.resumed, again.evaluations) == (5, 5) and first.evaluations == 30
    with pytest.raises(DataError, match="nearest = None.*nearest = 3"):
        transfer_optima(swept, nearest=3, workers=1)
    manifest = json.loads((swept / "manifest.json").read_text())
    assert manifest["transfer"]["nearest"] is None
    # The sweep itself still resumes: the transfer section is not part of what identifies it.
    assert run_sweep(PROBLEM, swept, n=6, seed=3, workers=1,
                     settings=SweepSettings(optimizer="random", budget=30, keep=KEEP)).resumed == 6


def test_an_unfinished_sweep_is_refused(tmp_path):
    run_sweep(PROBLEM, tmp_path / "ds", n=3, seed=0, workers=1, settings=SweepSettings(optimizer="random", budget=5, keep=3))
    (tmp_path / "ds" / "parts" / "plant-000001.parquet").unlink()
    with pytest.raises(DataError, match="holds 2 of 3 plants"):
        transfer_optima(tmp_path / "ds", workers=1)


def test_dask_cluster_gives_the_same_rows(swept, tmp_path):
    import shutil

    other = tmp_path / "copy"
    shutil.copytree(swept, other)
    transfer_optima(swept, workers=1)
    transfer_optima(other, dask_workers=2)
    pd.testing.assert_frame_equal(load_dataset(swept), load_dataset(other))


def test_the_portfolio_tries_a_point_stored_by_several_plants_once():
    x = np.array([[0.0, 1.0], [2.0, 3.0], [0.0, 1.0]])  # plants 0 and 2 share their best point
    second = np.array([[5.0, 5.0], [0.0, 1.0], [6.0, 6.0]])
    stored = StoredOptima(np.zeros((3, 1)), np.stack([x, second]), None)
    np.testing.assert_array_equal(stored.ordered_for(None), [[0, 1], [2, 3], [5, 5], [6, 6]])


def test_stored_optima_loaded_before_the_pass_are_not_served_after_it(swept):
    from calib.stored import load_stored

    spec = resolve_family(PROBLEM).spec
    before = load_stored(swept, spec)
    transfer_optima(swept, workers=1)
    after = load_stored(swept, spec)
    best = load_dataset(swept).query("rank == 0").sort_values("instance")
    np.testing.assert_array_equal(after.best_x[0], best[[c for c in best.columns if c.startswith("x.")]].to_numpy())
    assert not np.array_equal(before.best_x[0], after.best_x[0])


def test_progress_counts_the_transfer_experiments_up_to_the_ones_run(swept):
    seen = []
    summary = transfer_optima(swept, workers=1, progress=lambda done, total: seen.append((done, total)))
    # Totals are experiments (6 plants x 5 others), never plants, and the count reaches them.
    assert {total for _, total in seen} == {summary.evaluations} == {30}
    assert seen[0][0] == 0 and seen[-1] == (30, 30)
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))
    # A resumed pass has nothing left to run: its count is of this session's experiments.
    again = []
    transfer_optima(swept, workers=1, progress=lambda done, total: again.append((done, total)))
    assert again == [(0, 0)]
