"""What the refine pass (calib.dataset.refine) buys where the training optima are unconverged.

The meta-dataset of a benchmark protocol (default ``rosenbrock-staged-short``: Rosenbrock n = 20,
150 plants x 20,000 DE experiments): one copy as swept (model ``before``), one after the refine
pass of 30 Meta-GLIS experiments a plant run with a first model fitted on it (model ``after``,
refitted). Both models then calibrate the same 40 new plants (seed 31337), each start of the
staged Meta-GLIS for 50 experiments; the error is relative to DE with the protocol's reference
budget on each plant. Prints the median error per budget and the paired comparison
(calib.compare) of ``after`` against ``before``.

    nice -n 10 python bench/refine_gain.py runs/refine-gain [rosenbrock-staged-short | curved-staged]
"""

from __future__ import annotations

import json
import multiprocessing as mp
import shutil
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

BUDGETS = (5, 10, 20, 30, 50)
PLANTS, SEED, REFINE = 40, 31337, 30


def _theta(spec: dict, k: int) -> np.ndarray:
    from calib.problems import resolve_family

    return resolve_family(spec).sample_theta(PLANTS, SEED)[k]


def reference(args: tuple[dict, int, int]) -> float:
    from calib.history import drive
    from calib.optim import make_optimizer
    from calib.problems import resolve_family

    spec, k, budget = args
    fam = resolve_family(spec)
    return drive(make_optimizer("de", fam.x_space.lower, fam.x_space.upper, seed=k), fam, _theta(spec, k), budget).best_f


def best_so_far(args: tuple[dict, int, str, str]) -> list[float]:
    from calib.calibrate import meta_glis, model_settings
    from calib.embed import load_embedding
    from calib.history import drive
    from calib.problems import resolve_family
    from calib.stored import load_stored

    spec, k, model, stages = args
    fam, theta = resolve_family(spec), _theta(spec, k)
    dataset = json.loads((Path(model) / "manifest.json").read_text())["inputs"]["dataset_dir"]
    settings = replace(model_settings(model), budget=max(BUDGETS), seed=k, stages=stages)
    run = drive(meta_glis(load_embedding(model), settings, load_stored(dataset, spec), theta), fam, theta,
                max(BUDGETS), seed=k)
    return [float(run.best_so_far[b - 1]) for b in BUDGETS]


def main(out: Path, name: str) -> None:
    from calib.benchmark import calibration_settings, protocol
    from calib.compare import format_comparisons, paired
    from calib.dataset import SweepSettings, run_sweep
    from calib.dataset.refine import refine_optima
    from calib.pipeline import train

    P = protocol(name)
    spec = dict(P.problem)
    before, after = out / "before", out / "after"
    run_sweep(spec, before / "dataset", n=P.train_plants, seed=P.seed, workers=2,
              settings=SweepSettings(optimizer=P.train_optimizer, budget=P.train_budget, keep=P.keep))
    if not (after / "dataset").exists():
        shutil.copytree(before / "dataset", after / "dataset")
    fit = {"latent_dim": P.latent_dim, "lam": P.lam, "seed": P.seed, "epochs": P.epochs}

    def model(dataset: Path, path: Path) -> Path:
        if not (path / "model.json").is_file():
            train(dataset, path, kind="autoencoder", settings=fit, calibration=calibration_settings(P), start_plants=0)
        return path

    model(before / "dataset", before / "model")
    s = refine_optima(after / "dataset", model(after / "dataset", after / "model-first"), budget=REFINE, workers=2)
    print(f"refine pass: {s.plants} plants, {s.evaluations} experiments, {s.improved} improved", flush=True)
    model(after / "dataset", after / "model")
    # Spawned workers: the fits above ran torch threads in this process, which a fork inherits locked.
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as ex:
        refs = np.array(list(ex.map(reference, [(spec, k, P.reference_budget) for k in range(PLANTS)])))
        best = {(run, stages): np.array(list(ex.map(best_so_far, [(spec, k, str(out / run / "model"), stages)
                                                                 for k in range(PLANTS)])))
                for run in ("before", "after") for stages in ("latent", "stored+local", "stored")}
    print(f"median error against DE {P.reference_budget:,} on {PLANTS} new plants, at " + " / ".join(map(str, BUDGETS)))
    for (run, stages), b in best.items():
        err = (b - refs[:, None]) / np.abs(refs[:, None])
        print(f"  {run:6s} {stages:13s} " + " / ".join(f"{v:.3%}" for v in np.median(err, axis=0)))
    for stages in ("latent", "stored+local", "stored"):
        a, b = best[("after", stages)], best[("before", stages)]
        print(f"{stages}: after against before, paired over the plants")
        print(format_comparisons([paired(a[:, j], b[:, j], names=("after", "before"), budget=n)
                                  for j, n in enumerate(BUDGETS)]))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/refine-gain"),
         sys.argv[2] if len(sys.argv) > 2 else "rosenbrock-staged-short")
