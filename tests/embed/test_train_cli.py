"""``calib train`` on a tiny dataset directory written like ``calib dataset`` writes one."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from calib.dataset.store import RunStore
from calib.embed import load_embedding
from calib.manifest import write_manifest
from calib.problems.rosenbrock import RosenbrockFamily
from calib_cli.main import app


def _dataset_dir(tmp_path, make_frame):
    family = RosenbrockFamily(5)
    frame = make_frame(family.x_space, 12, 8, seed=7)
    frame.loc[frame.index[-1], "ok"] = False  # a failed point: stored, never trained on
    run = tmp_path / "data"
    (run / "parts").mkdir(parents=True)
    write_manifest(run, "dataset", settings={}, problem=family.describe())
    store = RunStore(run)
    for i, part in frame.groupby("instance"):
        store.write_part(int(i), part)
        store.append({"event": "plant", "instance": int(i)})
    return run, frame


def test_train_command_writes_a_loadable_model(tmp_path, make_frame):
    run, frame = _dataset_dir(tmp_path, make_frame)
    out = tmp_path / "model"
    # This dataset has no thetas, so no start can be chosen (tests/pipeline/test_start.py does).
    result = CliRunner().invoke(app, ["train", str(run), "-o", str(out), "--latent-dim", "2", "--epochs", "30",
                                      "--hidden", "16,8", "--seed", "1", "--threads", "1", "--start-plants", "0"])
    assert result.exit_code == 0, result.output
    assert "val loss" in result.output and "RMS reconstruction error" in result.output
    meta = json.loads((out / "model.json").read_text())
    assert meta["kind"] == "autoencoder" and meta["latent_dim"] == 2
    assert meta["names"] == [f"x{i}" for i in range(1, 6)] and meta["lower"] == [-2.5] * 5
    assert meta["settings"]["epochs"] == 30 and meta["settings"]["hidden"] == [16, 8]
    assert len(meta["history"]["train"]) == meta["fit"]["epochs_run"] <= 30
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "model" and manifest["problem"]["name"] == "rosenbrock"
    assert manifest["inputs"]["dataset_dir"] == str(run.resolve())
    emb = load_embedding(out)
    assert emb.decode(np.full((1, 2), 0.5)).shape == (1, 5)

    assert "no start chosen: the latent search" in result.output
    pca = CliRunner().invoke(app, ["train", str(run), "-o", str(tmp_path / "pca"), "--kind", "pca", "--latent-dim", "2",
                                   "--start-plants", "0"])
    assert pca.exit_code == 0, pca.output
    assert load_embedding(tmp_path / "pca").kind == "pca"


def test_train_command_reports_bad_input_in_one_line(tmp_path, make_frame):
    run, _ = _dataset_dir(tmp_path, make_frame)
    runner = CliRunner()
    no_theta = runner.invoke(app, ["train", str(run), "-o", str(tmp_path / "m0"), "--epochs", "5"])
    assert no_theta.exit_code == 2 and len(no_theta.output.strip().splitlines()) == 1
    assert "no theta columns" in no_theta.output and "--start-plants 0" in no_theta.output
    assert not (tmp_path / "m0" / "model.json").exists()  # found before the fit
    bad_kind = runner.invoke(app, ["train", str(run), "-o", str(tmp_path / "m"), "--kind", "vae", "--start-plants", "0"])
    assert bad_kind.exit_code == 2 and "unknown embedding kind 'vae'" in bad_kind.output
    pca_epochs = runner.invoke(app, ["train", str(run), "-o", str(tmp_path / "m"), "--kind", "pca", "--epochs", "5", "--start-plants", "0"])
    assert pca_epochs.exit_code == 2 and "do not apply to --kind pca" in pca_epochs.output
    missing = runner.invoke(app, ["train", str(tmp_path / "none"), "-o", str(tmp_path / "m")])
    assert missing.exit_code == 2 and "not a calib run directory" in missing.output
    assert "Traceback" not in missing.output
