"""The cart-pole FMU family plugs into a sweep unchanged (a tiny sweep, short experiments)."""

import numpy as np

from calib.dataset import SweepSettings, dataset_info, load_dataset, run_sweep


def test_cartpole_sweep_stores_rows_with_cost_breakdown(tmp_path):
    problem = {"name": "cartpole", "options": {"T_exp": 2.0}}
    out = tmp_path / "run"
    summary = run_sweep(problem, out, n=2, seed=4, settings=SweepSettings(optimizer="random", budget=3, keep=3), workers=1)
    assert (summary.done, summary.failed, summary.evaluations) == (2, 0, 6)
    data = load_dataset(out)
    assert len(data) == 6
    assert [c for c in data.columns if c.startswith("theta.")] == ["theta.M", "theta.m", "theta.b", "theta.f_psi", "theta.L"]
    assert sum(c.startswith("x.") for c in data.columns) == 14
    assert {"info.J_perf", "info.stop_reason"} <= set(data.columns)
    ok = data[data["ok"]]
    assert np.all(np.isfinite(ok["f"])) and (ok["reason"] == "").all()
    from calib.problems.base import CRASH_VALUE

    assert np.allclose(data.loc[~data["ok"], "f"], CRASH_VALUE)  # a crash is stored at 20.73
    assert dataset_info(out)["done"] == 2
    import json

    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["problem"]["fmu_sha256"]) == 64

    # A moved checkout (another path to the same FMU bytes) resumes; a rebuilt FMU is refused.
    import pytest

    from calib.errors import DataError

    settings = SweepSettings(optimizer="random", budget=3, keep=3)
    manifest["problem"]["fmu"] = "/elsewhere/fmus/CartPole.fmu"
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert run_sweep(problem, out, n=2, seed=4, settings=settings, workers=1).resumed == 2
    manifest["problem"]["fmu_sha256"] = "0" * 64
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DataError, match="problem.fmu_sha256"):
        run_sweep(problem, out, n=2, seed=4, settings=settings, workers=1)


def test_sweep_workers_remove_their_extracted_fmus(tmp_path):
    """Every worker extracts the FMU into the temp folder once; none is left when the run ends
    (workers leave through os._exit, which skips atexit: each used to leave its folder)."""
    import os
    import subprocess
    import sys

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = (
        "from calib.dataset import SweepSettings, run_sweep\n"
        f"run_sweep({{'name': 'cartpole', 'options': {{'T_exp': 1.0}}}}, {str(tmp_path / 'run')!r}, n=3, seed=4,\n"
        "          settings=SweepSettings(optimizer='random', budget=2, keep=2), workers=2)\n"
    )
    subprocess.run([sys.executable, "-c", code], env={**os.environ, "TMPDIR": str(tmp)}, check=True,
                   capture_output=True, timeout=600)
    assert dataset_info(tmp_path / "run")["done"] == 3
    assert sorted(p.name for p in tmp.iterdir() if p.name.startswith("calib-fmu-")) == []


def test_transferred_experiments_use_the_target_plants_own_seed(tmp_path):
    """A transferred cart-pole experiment is exactly the one the plant's sweep would run for
    that x: same theta, same noise seed (a seed of another plant gives another J)."""
    import pandas as pd

    from calib.dataset import plant_seeds
    from calib.dataset.transfer import transfer_optima
    from calib.problems import resolve_family

    problem = {"name": "cartpole", "options": {"T_exp": 1.0}}
    out = tmp_path / "run"
    run_sweep(problem, out, n=2, seed=4, settings=SweepSettings(optimizer="random", budget=3, keep=3), workers=1)
    transfer_optima(out, workers=1)
    family = resolve_family(problem)
    theta_cols = [f"theta.{n}" for n in family.theta_space.names]
    x_cols = [f"x.{n}" for n in family.x_space.names]
    for i, j in ((0, 1), (1, 0)):
        row = pd.read_parquet(out / "parts" / f"transfer-{i:06d}.parquet").iloc[0]
        assert row["info.from_plant"] == j
        x, theta = row[x_cols].to_numpy(float), row[theta_cols].to_numpy(float)
        assert family.evaluate(x, theta, seed=plant_seeds(4, i)[1]).value == row["f"]
        assert family.evaluate(x, theta, seed=plant_seeds(4, j)[1]).value != row["f"]
