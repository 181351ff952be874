"""The driver's record of a vectorised population: History.add_values against add + penalised
row by row, on the rows of a DE run with 100,000 Rosenbrock experiments (the reference of
`calib validate --reference de`), side by side in one process.

    python bench/history_bulk.py [--rows 100000] [--population 200] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from calib.optim.base import History, Outcome
from calib.problems.rosenbrock import RosenbrockFamily


def row_by_row(X: np.ndarray, raw: np.ndarray, population: int) -> np.ndarray:
    """What the driver did before add_values: an Outcome per row, then add + penalised."""
    h, out = History(X.shape[1], 1e9), []
    for start in range(0, len(X), population):
        rows = raw[start:start + population]
        outcomes = [Outcome(float(v), True, "", {}, 0.0) if math.isfinite(v)
                    else Outcome(float(v), False, f"objective returned {v}", {}, 0.0) for v in rows]
        for x, outcome in zip(X[start:start + population], outcomes):
            r, _, _ = h.add(x, outcome)
            out.append(h.penalised(r))
    return np.asarray(out)


def bulk(X: np.ndarray, raw: np.ndarray, population: int) -> np.ndarray:
    h = History(X.shape[1], 1e9)
    return np.concatenate([h.add_values(X[s:s + population], raw[s:s + population]) for s in range(0, len(X), population)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=100_000)
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    fam = RosenbrockFamily(20)
    rng = np.random.default_rng(0)
    X = rng.uniform(-2.5, 2.5, size=(a.rows, 20))
    raw = fam.values(X, fam.sample_theta(1, 0)[0])
    times = {"row by row": [], "bulk": []}
    for _ in range(a.repeats):
        for name, fn in (("row by row", row_by_row), ("bulk", bulk)):
            t = time.perf_counter()
            values = fn(X, raw, a.population)
            times[name].append(time.perf_counter() - t)
    np.testing.assert_array_equal(row_by_row(X, raw, a.population), bulk(X, raw, a.population))
    best = {k: min(v) for k, v in times.items()}
    for k, v in best.items():
        print(f"{k:>11}: {v:.3f} s for {a.rows} rows (best of {a.repeats})")
    print(f"ratio row-by-row / bulk: {best['row by row'] / best['bulk']:.1f}x (identical values)")


if __name__ == "__main__":
    main()
