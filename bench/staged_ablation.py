"""What each stage of the staged Meta-GLIS buys, against every alternative, at budgets 5 to 100.

Runs (or resumes) a benchmark protocol's meta-dataset and autoencoder, then one validation on its
held-out plants with, side by side on the same plants and experiment seeds:

- ``meta-glis``: the default, the start the model chose on its selection plants (calib.start):
  ``stored+local`` or ``latent``;
- ``meta-glis:stored`` (stage 1 only, the whole stored list: the same points as ``stored``),
  ``meta-glis:stored+latent`` (1+2), ``meta-glis:stored+local`` (1+3) and ``meta-glis:latent``
  (2 alone: calib's Meta-GLIS before the stages);
- the alternatives: ``stored`` (stored optima, nearest plants first), ``meta-glis:latent``,
  ``meta-glis-lhs`` (the paper's Meta-GLIS: Latin hypercube start, raw f) and ``glis`` (GLIS in x).

It prints the median relative error against the reference (DE) per method and budget, where the
default's stages switched, and the paired comparison (calib.compare: per-plant differences,
95 % bootstrap interval, wins/ties/losses) of the default against the best alternative at each
budget: "better"/"worse" only where the interval excludes zero.

    nice -n 10 python bench/staged_ablation.py rosenbrock-staged runs/staged-rosenbrock
    nice -n 10 python bench/staged_ablation.py curved-staged runs/staged-curved
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

ALTERNATIVES = ("stored", "meta-glis:latent", "meta-glis-lhs", "glis")
ABLATION = {
    "stage 1 only (stored)": "meta-glis:stored",
    "stages 1+2 (stored, latent)": "meta-glis:stored+latent",
    "stages 1+3 (stored, local)": "meta-glis:stored+local",
    "stage 2 alone (calib's Meta-GLIS so far)": "meta-glis:latent",
    "stages 1+2+3": "meta-glis:stored+latent+local",
    "the default (the model's chosen start)": "meta-glis",
}


def prepare(name: str, out: Path, workers: int) -> tuple[Path, Path]:
    from calib.benchmark import _model, protocol
    from calib.dataset import SweepSettings, run_sweep

    p = protocol(name)
    run_sweep(dict(p.problem), out / "dataset", n=p.train_plants, seed=p.seed, workers=workers,
              settings=SweepSettings(optimizer=p.train_optimizer, budget=p.train_budget, keep=p.keep,
                                     optimizer_options=dict(p.train_options)))
    from calib.benchmark import calibration_settings
    from calib.calibrate import save_model_settings
    from calib.start import START_FILE

    model = out / "model-autoencoder"
    if (model / "model.json").is_file() and not (model / START_FILE).is_file():
        # A model fitted before models chose their start: the protocol's settings (as train
        # writes them now), then _model chooses its start.
        save_model_settings(model, calibration_settings(p))
    model = _model(out / "dataset", model, "autoencoder", p, workers)
    return out / "dataset", model


def relative_errors(history: pd.DataFrame, reference: str, budgets: tuple[int, ...]) -> pd.DataFrame:
    """Median over plants of Psi = (best at budget - reference best) / |reference best|."""
    from calib.bounds import performance_gap
    from calib.compare import best_at

    ref = history[history["method"] == reference].groupby("plant")["best_so_far"].min()
    rows = {}
    for b in budgets:
        table = best_at(history[history["method"] != reference], b)
        rows[b] = {m: float(np.median(performance_gap(table[m].loc[ref.index].to_numpy(), ref.to_numpy())))
                   for m in table.columns}
    return pd.DataFrame(rows)


def main(name: str, out: str, workers: int = 2) -> None:
    from calib.benchmark import comparison_settings, protocol
    from calib.compare import against_best_baseline, format_comparisons
    from calib.validate import validate

    p = protocol(name)
    out_dir = Path(out)
    dataset, model = prepare(name, out_dir, workers)
    methods = tuple(dict.fromkeys(("meta-glis", *ALTERNATIVES, *ABLATION.values())))
    settings = replace(comparison_settings(p), methods=methods, extra_models=())
    from calib.start import start_line

    print(start_line(model))
    validate(model, out_dir / "test-default", settings, dataset_dir=dataset, workers=workers)
    history = pd.read_parquet(out_dir / "test-default" / "history.parquet")
    budgets = tuple(b for b in (5, 10, 20, 30, 50, 100) if b <= p.budget)
    err = relative_errors(history, p.reference, budgets)
    plants = history["plant"].nunique()
    print(f"{name}: {plants} held-out plants, reference {p.reference} ({p.reference_budget} experiments)")
    from calib.calibrate import model_settings

    print(f"staged Meta-GLIS settings: {settings.with_calibration(model_settings(model)).calibration()}")
    print("\nmedian relative error against the reference (Psi), per budget")
    print(err.map(lambda v: f"{v:.3%}").to_string())
    print("\nablation (median Psi)")
    print(err.loc[list(ABLATION.values())].set_axis(list(ABLATION)).map(lambda v: f"{v:.3%}").to_string())
    staged = history[history["method"] == "meta-glis"]
    first = staged.groupby(["plant", "stage"])["eval"].min().unstack("stage")
    print("\nstage switches of the default (experiment index where each stage began, over plants):")
    for s in first.columns:
        col = first[s].dropna()
        print(f"  stage {s}: on {len(col)} of {plants} plants, median {col.median():.0f}, "
              f"range {col.min():.0f}-{col.max():.0f}")
    print("\nthe default against the best alternative at each budget (paired over plants)")
    print(format_comparisons(against_best_baseline(history, "meta-glis", budgets, baselines=ALTERNATIVES)))


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: python bench/staged_ablation.py PROTOCOL RUN_DIR [WORKERS]")
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 2)
