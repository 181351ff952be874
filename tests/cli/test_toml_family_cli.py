"""The whole pipeline through the CLI on the README's own TOML family (DC-motor speed control):
generic code must never assume the cart-pole's signals. The report renders stored results only."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.dataset.read import load_dataset
from calib_cli.main import app

pytestmark = pytest.mark.slow  # real FMU experiments: about 30 s

TOML = Path(__file__).resolve().parents[1] / "data" / "dcmotor_speed.toml"
runner = CliRunner()


def _ok(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def dcmotor(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dcmotor")
    _ok(["dataset", "--problem", str(TOML), "-n", "3", "--optimizer", "random", "--budget", "8", "-k", "8",
         "--workers", "1", "-o", str(root / "dataset")])
    _ok(["train", str(root / "dataset"), "-o", str(root / "model"), "--kind", "linear", "--latent-dim", "2",
         "--epochs", "30", "--restarts", "1", "--calibration", "budget=4", "--calibration", "n_initial=2",
         "--calibration", "initial=lhs", "--start-plants", "3"])
    return root


def test_validate_and_report_run_on_a_toml_family(dcmotor):
    val = dcmotor / "validation"
    out = _ok(["validate", str(dcmotor / "model"), "-o", str(val), "-m", "2", "--reference", "random",
               "--reference-budget", "4", "--no-bound", "--workers", "1", "--method", "meta-glis", "--method", "glis",
               "--method", "nearest"])
    # The validation ran the model's own Meta-GLIS settings, and says so.
    assert "budget=4" in out and "n_initial=2" in out
    traj = pd.read_parquet(val / "trajectories.parquet")
    assert {"omega", "omega_ref", "V"} <= set(traj.columns) and not {"p", "psi"} & set(traj.columns)
    history = pd.read_parquet(val / "history.parquet")
    assert set(history["method"]) == {"random", "meta-glis", "glis", "nearest"}
    assert history.groupby(["plant", "method"]).size().max() == 4
    # calib train chose the start on this TOML family's own plants, and the validation ran it.
    import json

    from calib.start import CANDIDATES, decide, settled

    choice = json.loads((dcmotor / "model" / "start.json").read_text())
    assert choice["stages"] in CANDIDATES and choice["planned"] == 3 and choice["checkpoints"] == [4]
    # The evidence is the first plants, as many as settled the choice (all 3 if none did).
    used = choice["plants"]
    assert 1 <= used <= 3 and len(choice["best"]["latent"]) == used
    assert all(np.isfinite(r[0]) for r in choice["best"]["latent"])
    evidence = {c: np.array(choice["best"][c], dtype=float) for c in CANDIDATES}
    assert decide(evidence)[0] == choice["stages"] and (used == 3 or settled(evidence, (3 - used) * len(choice["checkpoints"])))
    covers = json.loads((val / "manifest.json").read_text())["covers"]
    assert covers["stages"] == choice["stages"]
    stages = set(history[history["method"] == "meta-glis"]["stage"])
    # 4 experiments: all stored points (fewer than the patience of 7), or all latent ones.
    assert stages == ({1} if choice["stages"] == "stored+local" else {2})
    # A method the family cannot serve is one line, before any experiment.
    bad = runner.invoke(app, ["validate", str(dcmotor / "model"), "-o", str(dcmotor / "v2"), "-m", "2", "--no-bound",
                              "--method", "glis-warm", "--workers", "1"])
    assert bad.exit_code == 2 and "has no warm_start point" in bad.output and "Traceback" not in bad.output
    # The report renders in a process that never imports torch (the latent views are stored).
    code = ("import sys; from calib.report import render_report; "
            f"s = render_report({str(dcmotor)!r}, {str(dcmotor / 'report.html')!r}); "
            "assert 'torch' not in sys.modules, 'torch imported at render time'; print(s.figures, s.problems)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    html = (dcmotor / "report.html").read_text()
    assert "omega" in html and "Training optima in the latent space" in html and "The bounds cover Meta-GLIS" in html
    assert "could not be drawn" not in html


def test_calibrate_uses_the_models_settings_and_says_what_is_guaranteed(dcmotor, tmp_path):
    out = _ok(["calibrate", str(dcmotor / "model"), "-o", str(tmp_path / "cal"), "--theta", "R=1.0"])
    saved = json.loads((tmp_path / "cal" / "result.json").read_text())
    assert saved["evaluations"] == 4 and saved["theta"]["R"] == 1.0
    assert "guarantee" in out or "validated" in out
    # Other settings: the command says the validation does not cover them.
    out = _ok(["calibrate", str(dcmotor / "model"), "-o", str(tmp_path / "cal2"), "--budget", "3"])
    assert "no guarantee" in out
    # A second calibration into the same directory is refused, and nothing is overwritten.
    again = runner.invoke(app, ["calibrate", str(dcmotor / "model"), "-o", str(tmp_path / "cal")])
    assert again.exit_code == 2 and "never overwritten" in again.output
    assert json.loads((tmp_path / "cal" / "result.json").read_text()) == saved


def test_the_refine_pass_runs_on_a_toml_family_and_the_refit_model_learns_from_it(tmp_path):
    ds, model = tmp_path / "dataset", tmp_path / "model"
    _ok(["dataset", "--problem", str(TOML), "-n", "3", "--optimizer", "random", "--budget", "6", "-k", "6",
         "--workers", "1", "-o", str(ds)])
    train = ["train", str(ds), "--kind", "linear", "--latent-dim", "2", "--epochs", "30", "--restarts", "1",
             "--calibration", "n_initial=2", "--calibration", "initial=lhs", "--start-plants", "0"]
    _ok(train + ["-o", str(model)])
    before = pd.read_parquet(sorted((ds / "parts").glob("plant-*"))[0])
    out = _ok(["dataset", "refine", str(ds), str(model), "--budget", "3", "--workers", "1"])
    assert "refine pass of" in out and "3 plants (0 from earlier runs), 9 experiments" in out
    rows = pd.read_parquet(ds / "parts" / "refine-000000.parquet")
    assert len(rows) == 3 and list(rows["info.eval"]) == [6, 7, 8] and rows["ok"].all()
    assert set(rows.columns) >= set(before.columns)  # the TOML family's own variables and infos
    info = _ok(["dataset", "info", str(ds)])
    assert f"refine pass (Meta-GLIS of {model.resolve()}, 3 experiments a plant): 3/3 plants, 9 experiments" in info
    best = lambda d: d[d["ok"]].groupby("instance")["f"].min()  # noqa: E731
    start, end = best(load_dataset(ds, passes=())), best(load_dataset(ds))
    lowered = int((end < start).sum())
    assert (f"lowered the best point of {lowered} plant{'s' if lowered != 1 else ''}, "
            f"mean best {start.mean():.6g} -> {end.mean():.6g}") in info
    # Another budget is refused in one line, before any experiment.
    result = runner.invoke(app, ["dataset", "refine", str(ds), str(model), "--budget", "4"])
    assert result.exit_code == 2 and "refine pass with other inputs (budget: 3 -> 4)" in result.output
    _ok(train + ["-o", str(tmp_path / "refit")])
    inputs = json.loads((tmp_path / "refit" / "manifest.json").read_text())["inputs"]
    assert inputs["dataset_refine"]["budget"] == 3
