"""A session on a two-hyperparameter family: stage 3 is GLIS in x (local_method 'auto'), and a
reopened session asks exactly the points of the internal run, failures and hand-ins included."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from calib.calibrate import MetaGLISSettings, calibrate
from calib.embed import load_embedding
from calib.problems.rosenbrock import RosenbrockFamily
from calib.session import Calibration
from calib.stored import load_stored

FAMILY = RosenbrockFamily(2)
FAIL_AT = 1
THETA = FAMILY.sample_theta(1, seed=99)[0]
SETTINGS = MetaGLISSettings(budget=16, n_initial=3, initial="nearest", n_stored=6, stored_patience=2,
                            stages="stored+local", delta=0.1, rbf_epsilon=1.0, seed=4)


@pytest.fixture(scope="module")
def rosen2(tmp_path_factory):
    """A tiny real meta-dataset on Rosenbrock n = 2 and a 1-D PCA model of it."""
    from calib.dataset import SweepSettings, run_sweep
    from calib.embed.fit import train_model

    root = tmp_path_factory.mktemp("rosen2")
    run_sweep(FAMILY.spec, root / "dataset", n=8, seed=0, workers=1,
              settings=SweepSettings(optimizer="de", budget=600, keep=20))
    train_model(root / "dataset", root / "pca", kind="pca", settings={"latent_dim": 1})
    return root


def value(x, i):
    # Experiment FAIL_AT fails as a crashed run would: the local GLIS is told it as a failure too.
    return None if i == FAIL_AT else FAMILY.evaluate(x, THETA).value


def internal(rosen2, s):
    calls = iter(range(10**6))

    class Failing(RosenbrockFamily):
        def evaluate(self, x, theta, seed=0):
            i = next(calls)
            if i == FAIL_AT:
                raise RuntimeError("solver diverged")
            return super().evaluate(x, theta, seed)

    emb = load_embedding(rosen2 / "pca")
    return calibrate(Failing(2), THETA, emb, s, stored=load_stored(rosen2 / "dataset", FAMILY.spec)).history


def drive(session, rounds, start=0):
    asked = []
    for i in range(start, start + rounds):
        x = session.ask()
        asked.append(x)
        v = value(x, i)
        session.tell(x, v) if v is not None else session.tell(x, failed="solver diverged")
    return asked


def test_a_two_gain_session_refines_with_glis_and_reopens_on_the_same_points(rosen2, tmp_path):
    h = internal(rosen2, SETTINGS)
    assert set(h["stage"]) == {1, 3} and not h["ok"].iloc[1]
    first3 = int(np.flatnonzero(h["stage"].to_numpy() == 3)[0])
    run = tmp_path / "s"
    session = Calibration(rosen2 / "pca", run, theta=THETA, settings=SETTINGS, dataset=rosen2 / "dataset")
    asked = drive(session, first3 + 2)  # into stage 3, then the session is closed
    asked += drive(Calibration.open(run), SETTINGS.budget - first3 - 2, start=first3 + 2)
    cols = [f"x.{n}" for n in FAMILY.x_space.names]
    np.testing.assert_array_equal(np.array(asked), h[cols].to_numpy())
    np.testing.assert_array_equal(pd.read_parquet(run / "history.parquet")["stage"], h["stage"])
    # Stage 3 was GLIS: the CMA-ES run asks the same stage 1 and other points after it.
    cma = internal(rosen2, replace(SETTINGS, local_method="cmaes"))
    np.testing.assert_array_equal(cma[cols].to_numpy()[:first3], h[cols].to_numpy()[:first3])
    assert not np.array_equal(cma[cols].to_numpy()[first3 + 1:], h[cols].to_numpy()[first3 + 1:])
