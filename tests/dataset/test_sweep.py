"""Sweeps on the Rosenbrock family: row format, seeds, resume, refusal of a changed sweep."""

import json
import os

import numpy as np
import pandas as pd
import pytest

from calib.dataset import SweepSettings, dataset_info, load_dataset, run_sweep
from calib.dataset.store import RunStore, part_name
from calib.errors import ConfigError, DataError

SETTINGS = SweepSettings(keep=30, budget=1500)
PROBLEM = {"name": "rosenbrock", "options": {"n": 4}}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    run_sweep(PROBLEM, out, n=5, seed=3, settings=SETTINGS, workers=2)
    return out, load_dataset(out)


def test_row_format(reference):
    out, data = reference
    theta = ["A", "B", "s1", "s2", "s3"]
    x = ["x1", "x2", "x3", "x4"]
    expected = ["instance", *[f"theta.{t}" for t in theta], *[f"x.{v}" for v in x], "f", "rank", "ok", "reason"]
    assert list(data.columns[: len(expected)]) == expected
    assert all(c.startswith("info.") for c in data.columns[len(expected):])
    assert data["instance"].dtype == np.int64 and data["ok"].dtype == bool and data["f"].dtype == float
    assert sorted(data["instance"].unique()) == [0, 1, 2, 3, 4]
    for instance, rows in data.groupby("instance"):
        assert len(rows) == 30
        assert rows["rank"].tolist() == list(range(30))
        assert np.all(np.diff(rows["f"].to_numpy()) >= 0)  # rank follows the value
        assert rows["ok"].all() and (rows["reason"] == "").all()
        # Distinct points: no two rows agree after rounding the unit coordinates.
        u = np.round((rows[[f"x.{v}" for v in x]].to_numpy() + 2.5) / 5.0, 6)
        assert len(np.unique(u, axis=0)) == 30
        assert len(rows[[f"theta.{t}" for t in theta]].drop_duplicates()) == 1
    # The stored f is the Rosenbrock value of the stored x.
    from calib.problems.rosenbrock import rosenbrock_values

    row = data.iloc[0]
    assert row["f"] == pytest.approx(rosenbrock_values(row[[f"x.{v}" for v in x]].to_numpy(float), row[[f"theta.{t}" for t in theta]].to_numpy(float))[0])


def test_manifest_and_info(reference):
    out, data = reference
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "dataset"
    assert manifest["problem"]["name"] == "rosenbrock"
    assert manifest["settings"]["budget"] == 1500 and manifest["settings"]["optimizer"] == "de"
    assert manifest["plan"]["n"] == 5 and manifest["seeds"]["sweep"] == 3
    info = dataset_info(out)
    assert (info["done"], info["pending"], info["failed_plants"]) == (5, 0, 0)
    assert info["experiments"] == 5 * 1500
    best = data[data["rank"] == 0].set_index("instance")["f"]
    assert info["best"] == pytest.approx(best.to_dict())


def test_one_worker_gives_the_same_dataset_as_two(reference, tmp_path):
    _, data = reference
    run_sweep(PROBLEM, tmp_path / "one", n=5, seed=3, settings=SETTINGS, workers=1)
    pd.testing.assert_frame_equal(load_dataset(tmp_path / "one"), data)


def test_resume_redoes_only_missing_plants_and_matches(reference, tmp_path):
    _, data = reference
    out = tmp_path / "run"
    run_sweep(PROBLEM, out, n=5, seed=3, settings=SETTINGS, workers=1)
    store = RunStore(out)
    # Simulate a kill at the worst moments: one part without its journal line, one torn line.
    lines = store.journal.read_text().splitlines()
    plant_lines = [l for l in lines if json.loads(l)["event"] == "plant"]
    gone = [json.loads(l)["instance"] for l in plant_lines[-2:]]
    store.journal.write_text("\n".join(plant_lines[:-2]) + "\n" + plant_lines[-1][:25])
    (store.parts / part_name(gone[0])).unlink()
    assert sorted(store.finished()) == sorted(set(range(5)) - set(gone))
    seen = []
    summary = run_sweep(PROBLEM, out, n=5, seed=3, settings=SETTINGS, workers=1,
                        progress=lambda s: seen.append((s.done, s.experiments, s.experiments_total)))
    assert summary.resumed == 3 and summary.done == 5
    assert seen[0][0] == 3 and seen[-1][0] == 5 and sorted({d for d, _, _ in seen}) == [3, 4, 5]
    # The display counts experiments: the resumed plants' budgets first, all 5 x 1500 at the end.
    assert seen[0][1:] == (3 * 1500, 5 * 1500) and seen[-1][1:] == (5 * 1500, 5 * 1500)
    pd.testing.assert_frame_equal(load_dataset(out), data)
    assert sorted(store.finished()) == [0, 1, 2, 3, 4]


def test_changed_sweep_is_refused_with_what_differs(reference):
    out, _ = reference
    with pytest.raises(DataError, match=r"settings.budget: 1500 -> 2000"):
        run_sweep(PROBLEM, out, n=5, seed=3, settings=SweepSettings(keep=30, budget=2000), workers=1)
    with pytest.raises(DataError, match=r"plan.seed: 3 -> 4"):
        run_sweep(PROBLEM, out, n=5, seed=4, settings=SETTINGS, workers=1)
    with pytest.raises(DataError, match=r"problem.spec.options.n: 4 -> 5"):
        run_sweep({"name": "rosenbrock", "options": {"n": 5}}, out, n=5, seed=3, settings=SETTINGS, workers=1)


def test_optimizer_defaults_are_recorded_and_compared(tmp_path):
    """A dataset records every optimiser setting, so a default changed by a later calib version
    (simulated by editing the record) is refused by name; a dataset from a version that did not
    record them resumes as before."""
    out = tmp_path / "run"
    glis = SweepSettings(optimizer="glis", keep=5, budget=12)
    run_sweep(PROBLEM, out, n=2, seed=3, settings=glis, workers=1)
    path = out / "manifest.json"
    manifest = json.loads(path.read_text())
    recorded = manifest["settings"]["optimizer_settings"]
    assert recorded["delta"] == 0.5 and recorded["transform"] == "log" and manifest["settings"]["optimizer_options"] == {}
    manifest["settings"]["optimizer_settings"]["delta"] = 0.1
    path.write_text(json.dumps(manifest))
    with pytest.raises(DataError, match=r"settings.optimizer_settings.delta: 0.1 -> 0.5"):
        run_sweep(PROBLEM, out, n=2, seed=3, settings=glis, workers=1)
    del manifest["settings"]["optimizer_settings"]
    path.write_text(json.dumps(manifest))
    assert run_sweep(PROBLEM, out, n=2, seed=3, settings=glis, workers=1).resumed == 2


def test_other_optimizers_and_require_complete(tmp_path):
    summary = run_sweep(PROBLEM, tmp_path / "r", n=2, seed=0, settings=SweepSettings(optimizer="random", keep=10, budget=40), workers=1)
    assert summary.evaluations == 80
    data = load_dataset(tmp_path / "r", require_complete=True)
    assert len(data) == 20
    (tmp_path / "r" / "parts" / part_name(1)).unlink()
    with pytest.raises(DataError, match="holds 1 of 2 plants"):
        load_dataset(tmp_path / "r", require_complete=True)


def test_bad_settings_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown optimizer 'pso'"):
        SweepSettings(optimizer="pso")
    with pytest.raises(ConfigError, match="either --scheduler"):
        run_sweep(PROBLEM, tmp_path / "x", n=2, scheduler="tcp://127.0.0.1:1", dask_workers=2)
    with pytest.raises(ConfigError, match=r"unknown setting 'pop' \(did you mean 'popsize'\?\) for optimiser 'de'"):
        run_sweep(PROBLEM, tmp_path / "y", n=1, settings=SweepSettings(keep=5, budget=100, optimizer_options={"pop": 3}), workers=1)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(DataError, match="not empty and holds no dataset manifest"):
        run_sweep(PROBLEM, tmp_path / "full", n=1, settings=SETTINGS, workers=1)


@pytest.mark.parametrize("optimizer", ["de", "glis", "cmaes", "random"])
def test_every_optimizer_uses_the_exact_budget_and_is_reproducible(optimizer, tmp_path):
    from calib.dataset import PlantTask, run_plant
    from calib.problems import resolve_family

    problem = {"name": "rosenbrock", "options": {"n": 2}}
    settings = SweepSettings(optimizer=optimizer, budget=24, keep=8)
    summary = run_sweep(problem, tmp_path / "a", n=2, seed=11, settings=settings, workers=2)
    assert summary.evaluations == 48 and summary.failed == 0
    data = load_dataset(tmp_path / "a")
    for _, rows in data.groupby("instance"):
        assert len(rows) == 8 and rows["info.eval"].is_unique and rows["info.eval"].between(0, 23).all()
        assert np.all(np.diff(rows["f"].to_numpy()) >= 0)
    # The same plant run here, in this process, gives the rows a pool worker stored.
    theta = data[data["instance"] == 1].filter(like="theta.").iloc[0].to_numpy(float)
    family = resolve_family(problem)
    task = PlantTask(1, tuple(theta), family.spec, optimizer, 24, 8, 8, 6, 11)
    here = run_plant(task).rows
    pd.testing.assert_frame_equal(here, data[data["instance"] == 1].reset_index(drop=True))


def test_default_optimizer_and_budget_follow_the_family():
    from calib.problems import resolve_family

    ros = SweepSettings(keep=100).resolved(resolve_family("rosenbrock", {"n": 20}))
    assert (ros.optimizer, ros.budget, ros.keep_failures) == ("de", 10 * 20 * 100, 100)
    sim = SweepSettings(keep=500).resolved(resolve_family("faulty_family:make"))
    assert (sim.optimizer, sim.budget) == ("glis", 500)
    assert SweepSettings(optimizer="cmaes", budget=50, keep=500).resolved(resolve_family("faulty_family:make")).budget == 50


def test_family_object_and_moved_table_file(tmp_path):
    from calib.problems import resolve_family

    family = resolve_family(PROBLEM)
    plan = family.sample_theta(2, 0)
    first = tmp_path / "a.csv"
    pd.DataFrame(plan, columns=family.theta_space.names).to_csv(first, index=False)
    out = tmp_path / "run"
    run_sweep(family, out, plan="table", plan_file=first, settings=SETTINGS, workers=1)
    moved = tmp_path / "b.csv"
    first.rename(moved)
    summary = run_sweep(family, out, plan="table", plan_file=moved, settings=SETTINGS, workers=1)
    assert summary.resumed == 2 and summary.evaluations == 0
    pd.DataFrame(plan[::-1], columns=family.theta_space.names).to_csv(moved, index=False)
    with pytest.raises(DataError, match="plan.fingerprint"):
        run_sweep(family, out, plan="table", plan_file=moved, settings=SETTINGS, workers=1)


def test_a_second_sweep_into_a_busy_run_directory_is_refused(tmp_path):
    out = tmp_path / "run"
    run_sweep(PROBLEM, out, n=1, seed=0, settings=SweepSettings(keep=5, budget=100), workers=1)
    holder = RunStore(out)
    holder.lock()  # as a running sweep holds it
    try:
        with pytest.raises(DataError, match=rf"another sweep \(process {os.getpid()}\) is writing"):
            run_sweep(PROBLEM, out, n=1, seed=0, settings=SweepSettings(keep=5, budget=100), workers=1)
    finally:
        holder.unlock()
    # Released (as a killed process's lock is), the same command resumes.
    assert run_sweep(PROBLEM, out, n=1, seed=0, settings=SweepSettings(keep=5, budget=100), workers=1).resumed == 1


def test_a_sweep_starting_beside_another_is_refused_for_that_reason(tmp_path):
    """The second of two sweeps started together sees a half-written directory: the refusal must
    name the other sweep, not the half-written state."""
    from calib.errors import DataError
    from calib.manifest import DirLock

    out = tmp_path / "run"
    with DirLock(out, "sweep"):
        (out / "plan.parquet").write_bytes(b"half-written")  # the first sweep has not written its manifest yet
        with pytest.raises(DataError, match=r"another sweep \(process \d+\) is writing"):
            run_sweep({"name": "rosenbrock", "options": {"n": 2}}, out, n=2,
                      settings=SweepSettings(optimizer="random", budget=5, keep=2), workers=1)
