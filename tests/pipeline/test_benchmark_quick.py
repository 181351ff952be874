"""The quick Rosenbrock protocol end to end: the numbers a small run can check."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from calib.benchmark import ROSENBROCK_QUICK, format_table, run_protocol

TINY = replace(ROSENBROCK_QUICK, train_plants=24, train_budget=8000, keep=100, epochs=300, test_plants=6,
               budget=30, glis_budget=30, reference_budget=8000, budgets=(10, 30), methods=("glis", "stored"),
               latent_searches=("nelder-mead=pca", "floor=pca"), start_plants=2)


@pytest.mark.slow
def test_quick_rosenbrock_protocol(tmp_path):
    ticks: dict[str, list] = {}

    def progress(label, total):
        ticks[label] = []
        return lambda done, total=None: ticks[label].append((getattr(done, "experiments", done), total))

    table = run_protocol(TINY, tmp_path / "bench", workers=2, log=lambda s: None, progress=progress)
    # Every long stage counts its experiments, up to its total (the sweep: 24 plants x 8000).
    assert list(ticks) == ["meta-dataset experiments", "start selection experiments", "test-plant experiments"]
    assert ticks["meta-dataset experiments"][-1][0] == 24 * 8000
    assert ticks["start selection experiments"][-1] == (2 * 2 * 30, 2 * 2 * 30)
    done, total = ticks["test-plant experiments"][-1]
    assert done == total > 6 * 8000  # at least the 6 plants' reference runs
    # Run again, it resumes: the chosen start shows no line, the finished stages show full counts.
    ticks.clear()
    assert run_protocol(TINY, tmp_path / "bench", workers=2, log=lambda s: None, progress=progress) == table
    assert "start selection experiments" not in ticks
    assert ticks["test-plant experiments"][-1] == (total, total)
    m = table["methods"]
    assert set(m) == {"meta-glis", "glis", "stored", "nelder-mead[model-pca]", "floor[model-pca]"}
    # In 20 dimensions, 30 experiments of GLIS in x stay far from the optimum; the latent space
    # learned from 24 plants puts Meta-GLIS within a few percent of the reference.
    assert m["meta-glis"]["median_rel_err@30"] < 0.05
    assert m["glis"]["median_rel_err@30"] > 10 * max(m["meta-glis"]["median_rel_err@30"], 0.01)
    # Best-so-far never gets worse with more experiments.
    assert m["meta-glis"]["mean_best@30"] <= m["meta-glis"]["mean_best@10"]
    # The floor of the PCA latent (20000 experiments of DE in z) is at least as good as 30 NM steps there.
    final = pd.read_parquet(tmp_path / "bench" / "test" / "final.parquet").pivot(index="plant", columns="method", values="best_f")
    assert np.all(final["floor[model-pca]"] <= final["nelder-mead[model-pca]"] * (1 + 1e-9))
    assert "meta-glis" in format_table(table)
    # Only the subject model chooses its start; the PCA space is compared by its search alone.
    assert (tmp_path / "bench" / "model-autoencoder" / "start.json").is_file()
    assert not (tmp_path / "bench" / "model-pca" / "start.json").exists()


def test_transfer_stage_feeds_the_embeddings_and_refits_older_models(tmp_path):
    import json

    from calib.dataset import load_dataset
    from calib.errors import ConfigError

    tiny = replace(ROSENBROCK_QUICK, problem={"name": "rosenbrock", "options": {"n": 4}}, train_plants=5,
                   train_budget=400, keep=20, epochs=20, test_plants=2, budget=4, glis_budget=4, reference_budget=200,
                   budgets=(4,), methods=("stored",), latent_searches=())
    out = tmp_path / "bench"
    run_protocol(tiny, out, workers=1, log=lambda s: None)
    model = out / "model-autoencoder" / "manifest.json"
    weights = (out / "model-autoencoder" / "model.json").read_text()
    assert json.loads(model.read_text())["inputs"]["dataset_transfer"] is None

    # Switching the transfer pass on changes the dataset's K best: the model is refitted on them,
    # and the comparison made with the old model refuses to mix in results of the new one.
    with pytest.raises(ConfigError, match="model was refitted"):
        run_protocol(replace(tiny, transfer=True), out, workers=1, log=lambda s: None)
    inputs = json.loads(model.read_text())["inputs"]
    assert inputs["dataset_transfer"]["nearest"] is None
    assert (out / "model-autoencoder" / "model.json").read_text() != weights
    assert len(list((out / "dataset" / "parts").glob("transfer-*.parquet"))) == 5
    assert load_dataset(out / "dataset")["info.from_plant"].notna().any()


def test_refine_stage_runs_a_first_models_meta_glis_and_feeds_the_embeddings(tmp_path):
    import json

    tiny = replace(ROSENBROCK_QUICK, problem={"name": "rosenbrock", "options": {"n": 4}}, train_plants=5,
                   train_budget=400, keep=20, epochs=20, test_plants=2, budget=4, glis_budget=4, reference_budget=200,
                   budgets=(4,), methods=("stored",), latent_searches=(), transfer=True, refine=3, start_plants=0)
    out = tmp_path / "bench"
    labels = []

    def progress(label, total):
        labels.append(label)
        return lambda done, total=None: None

    run_protocol(tiny, out, workers=1, log=lambda s: None, progress=progress)
    assert labels.index("transfer experiments") < labels.index("refine experiments") < labels.index("test-plant experiments")
    record = json.loads((out / "dataset" / "manifest.json").read_text())["refine"]
    assert record["model"] == str((out / "model-first").resolve()) and record["budget"] == 3
    assert len(list((out / "dataset" / "parts").glob("refine-*.parquet"))) == 5
    # The model the protocol compares is fitted on the refined dataset; the first model is not.
    inputs = json.loads((out / "model-autoencoder" / "manifest.json").read_text())["inputs"]
    assert inputs["dataset_refine"] == record
    assert json.loads((out / "model-first" / "manifest.json").read_text())["inputs"]["dataset_refine"] is None
    # A rerun resumes: the first model is not refitted (the pass records its fit) and nothing reruns.
    first = (out / "model-first" / "model.json").read_text()
    labels.clear()
    run_protocol(tiny, out, workers=1, log=lambda s: None, progress=progress)
    assert (out / "model-first" / "model.json").read_text() == first


def test_a_second_benchmark_into_a_running_ones_directory_is_refused(tmp_path):
    from calib.errors import DataError
    from calib.manifest import DirLock

    with DirLock(tmp_path / "bench", "benchmark"):
        with pytest.raises(DataError, match=r"another benchmark \(process \d+\) is writing"):
            run_protocol(TINY, tmp_path / "bench", workers=1, log=lambda s: None)
    assert not (tmp_path / "bench" / "manifest.json").exists()
