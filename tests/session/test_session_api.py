"""The Python API of a calibration session: the same search as the internal run, one store."""

from __future__ import annotations

import fcntl
from dataclasses import replace
import json
import os

import numpy as np
import pandas as pd
import pytest

from calib.calibrate import MetaGLISSettings, calibrate, model_settings
from calib.embed import load_embedding
from calib.errors import ConfigError, DataError
from calib.problems.rosenbrock import RosenbrockFamily
from calib.session import ASK_FILE, Calibration
from calib.stored import load_stored

FAMILY = RosenbrockFamily(3)
THETA = FAMILY.sample_theta(1, seed=99)[0]


def settings(initial: str = "data", budget: int = 9) -> MetaGLISSettings:
    # The latent Meta-GLIS alone (the staged one: test_a_session_runs_the_staged_meta_glis_...).
    return MetaGLISSettings(budget=budget, n_initial=3, initial=initial, delta=0.1, rbf_epsilon=1.0, seed=4,
                            stages="latent")


def internal(rosen_run, s: MetaGLISSettings) -> pd.DataFrame:
    emb = load_embedding(rosen_run["pca"])
    return calibrate(FAMILY, THETA, emb, s, stored=load_stored(rosen_run["dataset"], FAMILY.spec)).history


def drive_session(session: Calibration, rounds: int) -> list[np.ndarray]:
    asked = []
    for _ in range(rounds):
        x = session.ask()
        asked.append(x)
        session.tell(x, FAMILY.evaluate(x, THETA).value)
    return asked


@pytest.mark.parametrize("initial, theta", [("data", None), ("nearest", THETA)])
def test_session_asks_the_points_of_the_internal_run(rosen_run, tmp_path, initial, theta):
    s = settings(initial)
    session = Calibration(rosen_run["pca"], tmp_path / "s", theta=theta, settings=s)
    asked = drive_session(session, s.budget)
    h = internal(rosen_run, s)
    np.testing.assert_array_equal(np.array(asked), h[[f"x.{n}" for n in FAMILY.x_space.names]].to_numpy())
    x_best, f_best = session.best()
    assert f_best == h["f"].min()
    stored = pd.read_parquet(tmp_path / "s" / "history.parquet")
    np.testing.assert_array_equal(stored["f"], h["f"])
    np.testing.assert_array_equal(stored[["z.0", "z.1"]], h[["z.0", "z.1"]])


def test_asking_again_returns_the_waiting_point_in_every_process(rosen_run, tmp_path):
    run = tmp_path / "s"
    a = Calibration(rosen_run["pca"], run, settings=settings())
    drive_session(a, 4)  # past the initial design: the next point comes from the surrogate
    x = a.ask()
    np.testing.assert_array_equal(a.ask(), x)
    # A fresh object (another process, a restarted notebook) sees the same waiting point...
    b = Calibration.open(run)
    np.testing.assert_array_equal(b.ask(), x)
    assert json.loads((run / ASK_FILE).read_text())["trial"] == 4
    # ...and either may tell it; the other continues from there.
    b.tell(x, 1.5)
    assert not (run / ASK_FILE).exists()
    x5 = a.ask()
    assert not np.array_equal(x5, x)
    c = Calibration(rosen_run["pca"], tmp_path / "fresh", settings=settings())
    for k in range(5):
        xk = c.ask()
        c.tell(xk, a.history()["f"].iloc[k])
    np.testing.assert_array_equal(c.ask(), x5)


def test_a_tell_without_its_ask_is_refused(rosen_run, tmp_path):
    s = Calibration(rosen_run["pca"], tmp_path / "s", settings=settings())
    with pytest.raises(ConfigError, match="no point .* is waiting"):
        s.tell(value=1.0)
    x = s.ask()
    with pytest.raises(ConfigError, match="this x was never asked"):
        s.tell(x + 0.1, 1.0)
    with pytest.raises(ConfigError, match="trial 3 is not the one waiting"):
        s.tell(value=1.0, trial=3)
    with pytest.raises(ConfigError, match="finite"):
        s.tell(x, float("nan"))
    with pytest.raises(ConfigError, match="exactly one"):
        s.tell(x, 1.0, failed="stop")
    assert s.status().told == []


def test_a_failure_is_recorded_and_penalised_with_the_familys_value(rosen_run, tmp_path):
    s = Calibration(rosen_run["pca"], tmp_path / "s", settings=settings())
    s.tell(s.ask(), 2.0)
    told = s.tell(s.ask(), failed="emergency stop at t = 3 s")
    assert (told.ok, told.value, told.reason, told.source) == (False, FAMILY.failure_value, "emergency stop at t = 3 s", "failed")
    h = s.history()
    assert h["ok"].tolist() == [True, False] and h["best_so_far"].tolist() == [2.0, 2.0]
    assert s.best()[1] == 2.0


def test_the_budget_ends_the_session(rosen_run, tmp_path):
    s = Calibration(rosen_run["pca"], tmp_path / "s", settings=settings(budget=3))
    drive_session(s, 3)
    with pytest.raises(ConfigError, match="budget of 3 experiments is spent; the best is trial"):
        s.ask()


def test_a_second_process_waits_for_the_lock_then_is_refused(rosen_run, tmp_path):
    run = tmp_path / "s"
    s = Calibration(rosen_run["pca"], run, settings=settings(), lock_wait=0.0)
    x = s.ask()
    fd = os.open(run / ".lock", os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # another process in the middle of a step
    os.ftruncate(fd, 0)
    os.pwrite(fd, b"4242\n", 0)
    try:
        with pytest.raises(DataError, match=r"another process \(4242\) is using the session"):
            s.tell(x, 1.0)
    finally:
        os.close(fd)
    s.tell(x, 1.0)
    assert len(s.status().told) == 1


def test_a_refitted_model_or_other_settings_are_refused(rosen_run, tmp_path):
    import shutil

    model = tmp_path / "model"
    shutil.copytree(rosen_run["pca"], model)
    s = Calibration(model, tmp_path / "s", settings=settings())
    drive_session(s, 2)
    with pytest.raises(DataError, match="another settings"):
        Calibration(model, tmp_path / "s", settings=settings(budget=12))
    meta = json.loads((model / "model.json").read_text())
    meta["refit"] = 1
    (model / "model.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match="was refitted since this session started"):
        Calibration.open(tmp_path / "s").ask()


def test_theta_outside_the_training_box_warns(rosen_run, tmp_path):
    with pytest.warns(UserWarning, match="outside the training distribution: A="):
        s = Calibration(rosen_run["pca"], tmp_path / "s", theta=FAMILY.theta_space.upper * 1.2)
    assert s.settings == model_settings(rosen_run["pca"])
    assert "outside the training" in Calibration.open(tmp_path / "s").warning


def test_a_step_killed_half_way_leaves_a_session_that_continues(rosen_run, tmp_path):
    run = tmp_path / "s"
    s = Calibration(rosen_run["pca"], run, settings=settings())
    drive_session(s, 3)
    x = s.ask()
    # Killed during a tell: its journal line half written, its history not yet rewritten.
    (run / "history.parquet").unlink()
    with open(run / "journal.jsonl", "a") as fh:
        fh.write('{"event": "tell", "trial": 3, "val')
    again = Calibration.open(run)
    np.testing.assert_array_equal(again.ask(), x)  # the torn tell does not count: trial 3 still waits
    assert len(pd.read_parquet(run / "history.parquet")) == 3
    again.tell(x, 0.5)
    assert again.history()["f"].tolist()[-1] == 0.5 and len(again.history()) == 4


@pytest.mark.parametrize("stages", ["stored+local", "stored+latent+local"])
def test_a_session_runs_the_staged_meta_glis_as_the_internal_run(rosen_run, tmp_path, stages):
    import shutil

    dataset = tmp_path / "dataset"
    shutil.copytree(rosen_run["dataset"], dataset)
    s = MetaGLISSettings(budget=14, n_initial=3, initial="nearest", n_stored=4, stored_patience=2, stages=stages,
                         delta=0.1, rbf_epsilon=1.0, seed=4, local_popsize=4)
    emb = load_embedding(rosen_run["pca"])
    h = calibrate(FAMILY, THETA, emb, s, stored=load_stored(dataset, FAMILY.spec)).history
    assert set(h["stage"]) >= {1, 3}  # the stored optima and the local search both run
    run = tmp_path / "s"
    session = Calibration(rosen_run["pca"], run, theta=THETA, settings=s, dataset=dataset)
    asked = drive_session(session, 5)
    # The stage-1 list was fixed when the session started: the dataset may go.
    shutil.rmtree(dataset)
    again = Calibration.open(run)
    asked += drive_session(again, s.budget - 5)
    np.testing.assert_array_equal(np.array(asked), h[[f"x.{n}" for n in FAMILY.x_space.names]].to_numpy())
    assert again.best()[1] == h["f"].min()
    # The session's history says which stage proposed each point, as calibrate's does.
    np.testing.assert_array_equal(pd.read_parquet(run / "history.parquet")["stage"], h["stage"])


def test_a_session_takes_the_start_the_model_chose(rosen_run, tmp_path):
    import shutil

    from calib.calibrate import MODEL_SETTINGS
    from calib.session import session_settings

    model = tmp_path / "model"
    shutil.copytree(rosen_run["pca"], model)
    chosen = {**json.loads((model / MODEL_SETTINGS).read_text()), "stages": "stored+local"} \
        if (model / MODEL_SETTINGS).is_file() else {"stages": "stored+local"}
    (model / MODEL_SETTINGS).write_text(json.dumps(chosen))
    known = session_settings(model, {}, theta_known=True)
    # With theta the session runs the model's settings, exactly those calib calibrate runs.
    assert known == model_settings(model)
    assert (known.stages, known.stored_points, known.initial) == ("stored+local", "nearest", "data")
    unknown = session_settings(model, {}, theta_known=False)
    assert (unknown.stages, unknown.stored_points, unknown.initial) == ("stored+local", "data", "data")
    with pytest.raises(ConfigError, match="stages"):
        session_settings(model, {"stages": "local+stored"}, theta_known=True)
    # A model whose initial design needs theta keeps it with theta and falls back without.
    (model / MODEL_SETTINGS).write_text(json.dumps({**chosen, "initial": "nearest"}))
    assert session_settings(model, {}, theta_known=True).initial == "nearest"
    assert session_settings(model, {}, theta_known=False).initial == "data"
    # Without theta the stored optima come from all training plants (k-means representatives).
    session = Calibration(model, tmp_path / "s", settings=unknown)
    x0 = session.ask()
    best = load_stored(rosen_run["dataset"], FAMILY.spec).best_x[0]
    assert any(np.array_equal(x0, b) for b in best)


def test_a_session_whose_stored_points_all_fail_searches_the_latent_space_and_replays(rosen_run, tmp_path):
    """The transfer check in a session: the stored points the operator reports as failed send the
    search to the latent space, and a reopened session asks the same points as one that ran on."""
    s = MetaGLISSettings(budget=10, n_initial=3, initial="nearest", n_stored=4, stored_patience=2, stages="stored+local",
                         delta=0.1, rbf_epsilon=1.0, seed=4, local_popsize=4)

    def drive(session, rounds, start=0):
        asked = []
        for i in range(start, start + rounds):
            x = session.ask()
            asked.append(x)
            if i < 3:  # stage 1 ends after its first point and two more without a gain
                session.tell(x, failed="the pole fell")
            else:
                session.tell(x, FAMILY.evaluate(x, THETA).value)
        return asked

    whole = drive(Calibration(rosen_run["pca"], tmp_path / "a", theta=THETA, settings=s, dataset=rosen_run["dataset"]), 10)
    stages = pd.read_parquet(tmp_path / "a" / "history.parquet")["stage"].tolist()
    assert stages[:4] == [1, 1, 1, 2] and 3 in stages
    first = Calibration(rosen_run["pca"], tmp_path / "b", theta=THETA, settings=s, dataset=rosen_run["dataset"])
    asked = drive(first, 4)
    asked += drive(Calibration.open(tmp_path / "b"), 6, start=4)
    np.testing.assert_array_equal(np.array(asked), np.array(whole))
    # Without the check the failed stored points are refined locally.
    drive(Calibration(rosen_run["pca"], tmp_path / "c", theta=THETA, settings=replace(s, transfer_check=False),
                      dataset=rosen_run["dataset"]), 10)
    assert 2 not in pd.read_parquet(tmp_path / "c" / "history.parquet")["stage"].tolist()


def test_a_session_started_before_the_transfer_check_runs_without_it(rosen_run, tmp_path):
    from calib.manifest import read_manifest

    s = MetaGLISSettings(budget=6, n_initial=3, initial="nearest", stages="stored+local", seed=4)
    Calibration(rosen_run["pca"], tmp_path / "s", theta=THETA, settings=s, dataset=rosen_run["dataset"])
    path = tmp_path / "s" / "manifest.json"
    m = json.loads(path.read_text())
    del m["settings"]["transfer_check"]
    path.write_text(json.dumps(m))
    assert read_manifest(tmp_path / "s")["settings"].get("transfer_check") is None
    assert Calibration.open(tmp_path / "s").settings.transfer_check is False
