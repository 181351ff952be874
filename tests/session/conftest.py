"""A tiny cart-pole model (short experiments) and the stand-in plant script."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

T_EXP = 0.5
"""Experiment length of the stand-in plant, s: short keeps 40 closed loops cheap."""


@pytest.fixture(scope="session")
def cart_model(tmp_path_factory) -> dict[str, Path]:
    """A real cart-pole meta-dataset of 4 plants (3 random experiments each, 0.5 s long) and its PCA."""
    from calib.dataset import SweepSettings, run_sweep
    from calib.embed.fit import train_model

    root = tmp_path_factory.mktemp("cart")
    run_sweep({"name": "cartpole", "options": {"T_exp": T_EXP}}, root / "dataset", n=4, seed=3, workers=1,
              settings=SweepSettings(optimizer="random", budget=3, keep=3))
    train_model(root / "dataset", root / "pca", kind="pca", settings={"latent_dim": 2})
    return {"root": root, "dataset": root / "dataset", "model": root / "pca", "T_exp": T_EXP}


@pytest.fixture(scope="session")
def stand_in():
    """tests/session/stand_in_plant.py as a module (pytest imports test folders by path)."""
    path = Path(__file__).with_name("stand_in_plant.py")
    spec = importlib.util.spec_from_file_location("stand_in_plant", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
