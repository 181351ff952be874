"""The bound of Theorem 1 for the staged Meta-GLIS on converged Rosenbrock (issue 17).

    nice -n 10 python bench/rosenbrock_bound.py RUN_DIR [--plants 1000] [--workers 1]
    python bench/rosenbrock_bound.py RUN_DIR --summary        # figures from the plants done so far

Builds (or reuses) the meta-dataset and autoencoder of the protocol ``rosenbrock-staged``
(calib.benchmark.ROSENBROCK_STAGED: 120 training plants x 100,000 DE experiments, K = 200,
n_z = 3), then validates on m further plants (seed 2000, as a protocol's bound run): the staged
Meta-GLIS (stages stored+latent+local, the settings the bound covers, so the model records a
guarantee for them), the stored optima and stages 1+3 alone against DE with 100,000
experiments. The validation resumes plant by plant: interrupt it and run the same command again.
The plants are i.i.d. draws from p(theta) run in order, so the first m' finished plants are a
validation set of size m' of their own; ``--summary`` prints, for those plants, the median and
the 90 % quantile of Psi against DE per method at budgets 5 to 100, the paired comparison of the
staged Meta-GLIS with the best alternative, and the bound at alpha 0.1, delta 0.05 (needs
m' >= 185).

Measured (m = 1000, 57 min at one worker under nice on the shared 2-core machine, 3.3 s a plant
of which DE 3.0): the staged Meta-GLIS's bound Psi_(943) against DE is 0.452 % (the empirical
90 % quantile 0.306 %; the paper: 1.14 % and 0.68 %). Its median Psi is 0.122 / 0.099 / 0.092 /
0.084 / 0.075 / 0.051 % at 5 / 10 / 20 / 30 / 50 / 100 experiments, the stored optima's 0.099 /
0.084 / 0.078 / 0.076 / 0.075 / 0.073 %: the alternating start gives half of the first 12
experiments to latent design points, which lose to the next stored optima of the nearest plants
here (stages 1+3 alone: 0.099 / 0.090 / 0.079 / 0.073 / 0.057 / 0.034 %).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

PROTOCOL = "rosenbrock-staged"
STAGES = "stored+latent+local"
METHODS = ("meta-glis", "stored", "meta-glis:stored+local")
"""meta-glis runs STAGES (the validation's stages); meta-glis:stored+local (0.2 s a plant) is the
stages the staged module's docstring measured never worse than the stored optima here. The
reference (DE, about 2.1 CPU-s a plant) costs most of a plant; calib's latent Meta-GLIS
(meta-glis:latent, about 1 CPU-s more) is left out so that m = 1000 fits in two hours of a shared
2-core machine; bench/staged_ablation.py compares it on 30 plants."""
BUDGETS = (5, 10, 20, 30, 50, 100)


def prepare(out: Path, workers: int) -> tuple[Path, Path]:
    from calib.benchmark import _model, protocol
    from calib.dataset import SweepSettings, run_sweep

    p = protocol(PROTOCOL)
    run_sweep(dict(p.problem), out / "dataset", n=p.train_plants, seed=p.seed, workers=workers,
              settings=SweepSettings(optimizer=p.train_optimizer, budget=p.train_budget, keep=p.keep,
                                     optimizer_options=dict(p.train_options)))
    return out / "dataset", _model(out / "dataset", out / "model-autoencoder", "autoencoder", p)


def settings(plants: int):
    from calib.benchmark import comparison_settings, protocol

    # As calib.benchmark.bound_settings (the protocol itself has no bound run).
    p = protocol(PROTOCOL)
    return replace(comparison_settings(p), plants=plants, seed=p.seed + 2000, methods=METHODS, stages=STAGES,
                   require_bound=True)


def summary(out: Path, alpha: float = 0.1, delta: float = 0.05) -> None:
    from calib.bounds import empirical_quantile, gap_bound, minimum_validation_size, performance_gap
    from calib.compare import against_best_baseline, best_at, format_comparisons
    from calib.manifest import read_manifest
    from calib.validate import load_history

    vdir = out / "bound"
    s = read_manifest(vdir, "validation")["settings"]
    history = load_history(vdir)
    reference = s["reference"]
    ref = history[history["method"] == reference].groupby("plant")["best_so_far"].min()
    runs = history[history["method"] != reference]
    m = len(ref)
    print(f"{m} of {s['plants']} plants finished; reference {reference} ({s['reference_budget']} experiments); "
          f"Meta-GLIS stages {s['stages']}")
    rows = {}
    for b in BUDGETS:
        table = best_at(runs, b).loc[ref.index]
        for method in table.columns:
            psi = performance_gap(table[method].to_numpy(), ref.to_numpy())
            rows[(method, "median")] = {**rows.get((method, "median"), {}), b: float(np.median(psi))}
            rows[(method, "q90")] = {**rows.get((method, "q90"), {}), b: empirical_quantile(psi, 0.9)}
    frame = pd.DataFrame(rows).T.sort_index()
    print("\nPsi against the reference (median and empirical 90 % quantile over plants), per budget")
    print(frame.map(lambda v: f"{v:.3%}").to_string())
    print("\nthe staged Meta-GLIS against the best alternative at each budget (paired over plants)")
    print(format_comparisons(against_best_baseline(runs, "meta-glis", BUDGETS)))
    final = runs.groupby(["plant", "method"])["best_so_far"].min().unstack("method").loc[ref.index]
    seconds = history.groupby(["plant", "method"])["method_seconds"].first().unstack("method")
    print("\nseconds per plant (mean): " + ", ".join(f"{k} {v:.2f}" for k, v in seconds.mean().items())
          + f"; all methods {seconds.sum(axis=1).mean():.2f}")
    print(f"\nTheorem 1 at alpha {alpha}, delta {delta} on the first {m} plants:")
    need = minimum_validation_size(alpha, delta)
    for method in final.columns:
        psi = performance_gap(final[method].to_numpy(), ref.to_numpy())
        if m < need:
            print(f"  {method} vs {reference}: m = {m} < {need}, no bound yet; "
                  f"empirical 90 % quantile {empirical_quantile(psi, 0.9):.3%}")
            continue
        g = gap_bound(psi, alpha, delta)
        print(f"  {method} vs {reference}: m = {g.m}, k* = {g.k_star}, eps_m = {g.eps_m:.4f}, "
              f"bound Psi_(k*) = {g.bound:.3%}, empirical 90 % quantile {g.empirical_quantile:.3%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--plants", type=int, default=1000, help="m (keep it fixed across resumed runs)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--summary", action="store_true", help="only print the figures of the finished plants")
    a = ap.parse_args()
    if a.summary:
        summary(a.out)
        return
    from calib.validate import validate

    print("command:", " ".join(sys.argv), flush=True)
    t0 = time.perf_counter()
    dataset, model = prepare(a.out, a.workers)
    print(f"meta-dataset and model ready in {time.perf_counter() - t0:.0f} s", flush=True)
    t0 = time.perf_counter()
    last = [None]

    def progress(done: int, total: int) -> None:
        if last[0] is None:
            last[0] = done
        elapsed = time.perf_counter() - t0
        rate = elapsed / max(done - last[0], 1)
        print(f"{time.strftime('%H:%M:%S')} {done}/{total} plants, {rate:.1f} s per plant", flush=True)

    validate(model, a.out / "bound", settings(a.plants), dataset_dir=dataset, workers=a.workers, progress=progress)
    summary(a.out)


if __name__ == "__main__":
    main()
