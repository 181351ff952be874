"""Theorem 1's bound for a model's default Meta-GLIS, against the reference of a finished validation.

    nice -n 10 python bench/default_bound.py VALIDATION_DIR MODEL_DIR [--workers 2]

A validation's reference (DE with 100,000 experiments on 1000 Rosenbrock plants: 50 CPU-min) is
the expensive part of a bound. This runs Meta-GLIS with the model's own settings (the start it
chose, calib.start) on the validation's plants with the validation's experiment seeds, takes the
reference's best value per plant from the validation's history (the same plant and seed give
the same reference run), and prints the median and 90 % quantile of Psi per budget, the bound
Psi_(k*) at the validation's alpha and delta, and the paired comparison (calib.compare) with
each method the validation ran. The model must be the validation's (same meta-dataset).

Measured on the m = 1000 run of bench/rosenbrock_bound.py (converged Rosenbrock, DE reference
with 100,000 experiments), the model having chosen 'stored+local' (48 of 48 checkpoints): the
default's bound Psi_(943) at alpha 0.1, delta 0.05 is 0.271 % and its empirical 90 % quantile
0.158 % (the staged stored+latent+local: 0.452 % and 0.306 %; the paper: 1.14 % and 0.68 %).
Median Psi 0.099 / 0.084 / 0.071 / 0.063 / 0.046 / 0.024 % at 5 / 10 / 20 / 30 / 50 / 100
experiments, the stored optima's 0.099 / 0.084 / 0.078 / 0.076 / 0.075 / 0.073 %; paired over the
1000 plants the default is undecided against them at 10 to 50 (wins/ties/losses 71/908/21 at
10, 709/123/168 at 30) and better at 100 (929/14/57). 40 s with 2 workers.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

BUDGETS = (5, 10, 20, 30, 50, 100)


def _plant(task: dict) -> pd.DataFrame:
    from calib.calibrate import meta_glis, model_settings
    from calib.embed import load_embedding
    from calib.history import drive
    from calib.problems import cached_family
    from calib.stored import load_stored

    family = cached_family(task["spec"])
    settings = replace(model_settings(task["model"]), seed=task["seed"], budget=task["budget"])
    theta = np.asarray(task["theta"], dtype=float)
    opt = meta_glis(load_embedding(task["model"]), settings, load_stored(task["dataset"], task["spec"]), theta)
    res = drive(opt, family, theta, settings.budget, seed=task["seed"])
    return pd.DataFrame({"plant": task["plant"], "eval": np.arange(len(res.F)), "method": "default",
                         "f": res.raw, "ok": res.ok})


def main() -> None:
    from multiprocessing import get_context

    from calib.bounds import gap_bound, performance_gap
    from calib.calibrate import model_settings
    from calib.compare import best_at, format_comparisons, paired
    from calib.dataset.plan import plant_seeds

    ap = argparse.ArgumentParser()
    ap.add_argument("validation")
    ap.add_argument("model")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    val, model = Path(a.validation), Path(a.model)
    from calib.manifest import read_manifest

    manifest = json.loads((val / "manifest.json").read_text())
    s = manifest["settings"]
    spec = read_manifest(val, "validation").spec
    plants = pd.read_parquet(val / "plants.parquet")
    history = pd.read_parquet(val / "history.parquet")
    thetas = plants[[c for c in plants.columns if c.startswith("theta.")]].to_numpy(float)
    tasks = [{"plant": int(p), "theta": thetas[i].tolist(), "seed": plant_seeds(s["seed"], int(p))[0],
              "spec": spec, "model": str(model), "dataset": manifest["inputs"]["dataset_dir"],
              "budget": int(s["budget"])} for i, p in enumerate(plants["plant"])]
    print(f"default of {model}: stages {model_settings(model).stages!r}, {len(tasks)} plants", flush=True)
    with get_context("forkserver").Pool(a.workers) as pool:
        mine = pd.concat(pool.map(_plant, tasks, chunksize=8), ignore_index=True)
    mine.to_parquet(Path.cwd() / "default-history.parquet")
    ref = history[history["method"] == s["reference"]].groupby("plant")["f"].min()
    runs = pd.concat([history[history["method"] != s["reference"]][["plant", "eval", "method", "f", "ok"]], mine])
    print("\nmedian / 90 % quantile of Psi (%) per budget")
    for b in BUDGETS:
        table = best_at(runs, b).loc[ref.index]
        cells = []
        for m in table.columns:
            psi = performance_gap(table[m].to_numpy(), ref.to_numpy())
            cells.append(f"{m} {100 * np.median(psi):.3f}/{100 * np.quantile(psi, 0.9):.3f}")
        print(f"  {b:>3}: " + "  ".join(cells))
    final = best_at(runs, int(s["budget"])).loc[ref.index]
    psi = performance_gap(final["default"].to_numpy(), ref.to_numpy())
    bound = gap_bound(psi, s["alpha"], s["delta"])
    print(f"\nbound at alpha {s['alpha']}, delta {s['delta']} (m = {len(psi)}): {bound}")
    print("\nthe default against each other method, paired over plants")
    rows = []
    for b in BUDGETS:
        table = best_at(runs, b).loc[ref.index]
        for m in table.columns:
            if m != "default":
                rows.append(paired(table["default"].to_numpy(), table[m].to_numpy(), names=("default", m), budget=b))
    print(format_comparisons(rows))


if __name__ == "__main__":
    main()
