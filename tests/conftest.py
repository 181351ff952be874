"""Shared fixtures: small real runs (dataset -> model) on the Rosenbrock family."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def rosen_run(tmp_path_factory) -> dict[str, Path]:
    """A tiny real meta-dataset on Rosenbrock n = 3 and a PCA and an autoencoder model of it."""
    from calib.dataset import SweepSettings, run_sweep
    from calib.embed.fit import train_model

    root = tmp_path_factory.mktemp("rosen")
    problem = {"name": "rosenbrock", "options": {"n": 3}}
    run_sweep(problem, root / "dataset", n=8, seed=0, workers=1,
              settings=SweepSettings(optimizer="de", budget=1500, keep=40))
    train_model(root / "dataset", root / "pca", kind="pca", settings={"latent_dim": 2})
    train_model(root / "dataset", root / "ae", kind="autoencoder",
                settings={"latent_dim": 2, "epochs": 60, "seed": 0})
    return {"root": root, "dataset": root / "dataset", "pca": root / "pca", "ae": root / "ae"}


@pytest.fixture(scope="session")
def foreign_fmus(tmp_path_factory) -> dict[str, Path]:
    """The hand-written C FMUs of tests/fmus (FMI 2 and 3, arrays, a fixed step, one that aborts,
    one that hangs, one without inputs), compiled once per session; they stand for users' FMUs."""
    import importlib.util
    import shutil

    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to build the hand-written test FMUs")
    spec = importlib.util.spec_from_file_location("calib_test_fmus", Path(__file__).parent / "fmus" / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build_all(tmp_path_factory.mktemp("foreign-fmus"))


@pytest.fixture(scope="session")
def families():
    """The TOML family texts of tests/fmus/families.py over the hand-written FMUs."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("calib_test_families", Path(__file__).parent / "fmus" / "families.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
