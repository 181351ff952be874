"""What running experiments in a killable child process costs: the same cart-pole sweep with the
default (each worker's experiments in a child, a timeout per experiment) and with ``isolate=false``
(experiments in the worker itself), side by side in one run, in alternating order.

    python bench/containment_cost.py                     # 2 plants x 12 experiments, T_exp = 10 s
    python bench/containment_cost.py --plants 4 --budget 20 --repeats 3

Reported: wall seconds of the whole ``run_sweep`` call (worker and child start-up included: what a
user waits for), and whether both give the same dataset (they must: isolation changes where an
experiment runs, not what it computes).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from calib.dataset import SweepSettings, load_dataset, run_sweep


def one(options: dict, out: Path, args) -> tuple[float, object]:
    shutil.rmtree(out, ignore_errors=True)
    settings = SweepSettings(optimizer="random", budget=args.budget, keep=args.budget)
    started = time.perf_counter()
    run_sweep({"name": "cartpole", "options": options}, out, n=args.plants, seed=0, settings=settings,
              workers=args.workers)
    return time.perf_counter() - started, load_dataset(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=2)
    ap.add_argument("--budget", type=int, default=12)
    ap.add_argument("--T-exp", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    base = {"T_exp": args.T_exp, "c0": 5e-5, "c_it": 3e-8}
    root = Path(tempfile.mkdtemp(prefix="calib-containment-"))
    times: dict[str, list[float]] = {"contained": [], "in process": []}
    data = {}
    try:
        for r in range(args.repeats):
            order = [("contained", base), ("in process", {**base, "isolate": False})]
            for label, options in order if r % 2 == 0 else order[::-1]:
                seconds, frame = one(options, root / label.replace(" ", "_"), args)
                times[label].append(seconds)
                data[label] = frame
    finally:
        shutil.rmtree(root, ignore_errors=True)
    n = args.plants * args.budget
    for label, ts in times.items():
        print(f"{label:11s} median {np.median(ts):6.2f} s for {n} experiments ({n / np.median(ts):.2f} exp/s); runs {[round(t, 2) for t in ts]}")
    ratio = np.median(times["contained"]) / np.median(times["in process"])
    same = np.array_equal(data["contained"]["f"].to_numpy(), data["in process"]["f"].to_numpy())
    print(f"contained / in process: {ratio:.3f}x wall time; identical f values: {same}")


if __name__ == "__main__":
    main()
