"""calib's default GLIS against the glis package (2.0.2), side by side in one run.

Two problems, each at every n of ``--dims``:

- ``rosenbrock``: the plain Rosenbrock function sum 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2 on
  [-2.5, 2.5]^n (f* = 0 at x = 1), the same function for every seed;
- ``family``: the paper's Rosenbrock family (calib.problems.rosenbrock), one random theta per
  seed.

Both implementations get the problem-level settings the papers use for Rosenbrock (eps = 1,
delta = 0.1, alpha = 1) and their own defaults for everything else: calib's ``GLISSettings()``
(its default surrogate, width selection, acquisition optimiser and initial design), the
package's own (inverse-quadratic RBF, pyDOE maximin LHS of 2 n points, pyswarm PSO, raw f).
Seed k of calib and seed k of the package optimise the same function (a paired comparison).

For every budget along the way (10, 20, ..., ``--budget``) the table gives the median over
seeds of the best value so far of each, and the paired per-seed comparison of log10(best) by
calib.compare: the mean of log10(calib best / package best) with its 95 % bootstrap interval
(negative: calib lower), wins / ties / losses of calib, and the verdict (better or worse only
where the interval excludes 0). A budget meets the target when calib is not worse there in
either sense: mean log ratio <= 0 and at least as many wins as losses. (The medians of the
family's values mix instances of different scales; the paired log ratios do not.)

Time: optimiser time (ask + tell, or initialize + update) per evaluation, summed over the run;
the ratio is package time / calib time, the median over the paired seeds. Target (issue 17):
ok at every n and budget, and a ratio >= 5.

BLAS is pinned to one thread for both implementations (set before numpy loads): on a shared
2-core machine a multi-threaded BLAS makes small factorisations 10-100x slower.

    nice -n 10 python bench/glis_speed.py                        # the full comparison
    python bench/glis_speed.py --dims 3 --seeds 3 --budget 40     # quick look
    python bench/glis_speed.py --set eps_selection=fixed          # a calib variant vs the package
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import contextlib
import io
import json
import time

import numpy as np

from calib.compare import paired
from calib.optim.glis import GLIS, GLISSettings
from calib.problems import parse_options
from calib.problems.rosenbrock import RosenbrockFamily

COMMON = {"eps": 1.0, "delta": 0.1, "alpha": 1.0}
PROBLEMS = ("rosenbrock", "family")


def problem_theta(problem: str, n: int, seed: int) -> np.ndarray:
    """theta of seed ``seed``: the plain Rosenbrock (A = 100, B = 1, s = 1) or a family draw."""
    if problem == "rosenbrock":
        return np.concatenate([[100.0, 1.0], np.ones(n - 1)])
    return RosenbrockFamily(n).sample_theta(1, 12345 + 1000 * n + seed)[0]


def run_calib(n: int, theta: np.ndarray, seed: int, budget: int, extra: dict) -> dict:
    fam = RosenbrockFamily(n)
    t0 = time.perf_counter()
    opt = GLIS(fam.x_space.lower, fam.x_space.upper, seed, settings=GLISSettings(**COMMON, **extra))
    elapsed = time.perf_counter() - t0  # the initial design, as the package's initialize()
    values = []
    for _ in range(budget):
        t0 = time.perf_counter()
        x = opt.ask()
        t1 = time.perf_counter()
        f = float(fam.values(x[None, :], theta)[0])
        t2 = time.perf_counter()
        opt.tell(x, f)
        elapsed += (t1 - t0) + (time.perf_counter() - t2)
        values.append(f)
    return {"time": elapsed, "values": values}


def run_package(n: int, theta: np.ndarray, seed: int, budget: int) -> dict:
    from glis.solvers import GLIS as PackageGLIS

    fam = RosenbrockFamily(n)
    # pyswarm and pyDOE draw from the global numpy RNG: seeding it is the only way to seed them.
    np.random.seed(seed)
    values = []
    with contextlib.redirect_stdout(io.StringIO()):
        t0 = time.perf_counter()
        prob = PackageGLIS(
            bounds=(fam.x_space.lower, fam.x_space.upper), rbf_epsil=COMMON["eps"], delta=COMMON["delta"],
            alpha=COMMON["alpha"], display=0,
        )
        prob.expected_max_evals = budget
        x = prob.initialize()
        elapsed = time.perf_counter() - t0
        for k in range(budget):
            # The package needs a numpy scalar (it calls .copy() on max F - min F).
            f = fam.values(np.asarray(x)[None, :], theta)[0]
            values.append(float(f))
            if k == budget - 1:
                break  # the package would propose one more point; it is not timed
            t0 = time.perf_counter()
            x = prob.update(f)
            elapsed += time.perf_counter() - t0
    return {"time": elapsed, "values": values}


def budgets_of(budget: int) -> list[int]:
    return sorted(set(range(10, budget + 1, 10)) | {budget})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dims", type=int, nargs="+", default=[3, 20])
    ap.add_argument("--problems", nargs="+", choices=PROBLEMS, default=list(PROBLEMS))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first_seed .. first_seed + seeds - 1")
    ap.add_argument("--budget", type=int, default=100)
    ap.add_argument("--set", nargs="*", default=[], help="calib GLIS settings k=v (default: GLISSettings())")
    ap.add_argument("--out", default="", help="write every run and the summary as JSON here")
    args = ap.parse_args()
    extra = parse_options(args.set)
    budgets = budgets_of(args.budget)

    # Compile the package's numba acquisition outside the timed runs.
    with contextlib.redirect_stdout(io.StringIO()):
        run_package(2, np.array([100.0, 1.0, 1.0]), 0, 6)

    report, all_ok = [], True
    for problem in args.problems:
        for n in args.dims:
            runs: dict[str, list[dict]] = {"calib": [], "package": []}
            # Interleave implementations per seed so machine load hits them alike.
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                theta = problem_theta(problem, n, seed)
                runs["calib"].append(run_calib(n, theta, seed, args.budget, extra))
                runs["package"].append(run_package(n, theta, seed, args.budget))
                c, p = runs["calib"][-1], runs["package"][-1]
                print(f"  {problem} n={n} seed={seed}: calib {min(c['values']):.4g} in {c['time']:.2f} s, "
                      f"package {min(p['values']):.4g} in {p['time']:.2f} s", flush=True)
            ratio = float(np.median([p["time"] / c["time"] for c, p in zip(runs["calib"], runs["package"])]))
            rows = []
            for b in budgets:
                cb = np.array([min(r["values"][:b]) for r in runs["calib"]])
                pb = np.array([min(r["values"][:b]) for r in runs["package"]])
                cmp = paired(np.log10(cb), np.log10(pb), names=("calib", "glis package"), budget=b)
                ok = bool(cmp.mean_difference <= 0 and cmp.wins >= cmp.losses)
                all_ok &= ok
                rows.append({"calib": float(np.median(cb)), "package": float(np.median(pb)), **cmp.to_dict(),
                             "target": ok})
            all_ok &= ratio >= 5
            report.append({"problem": problem, "n": n, "speed_ratio": ratio,
                           "calib_s_per_eval": float(np.median([r["time"] for r in runs["calib"]])) / args.budget,
                           "package_s_per_eval": float(np.median([r["time"] for r in runs["package"]])) / args.budget,
                           "rows": rows, "runs": runs})

    print(f"\nGLIS, calib default{' + ' + ' '.join(args.set) if args.set else ''} vs the glis package, "
          f"{args.seeds} paired seeds; medians of the best value so far")
    for rep in report:
        print(f"\n{rep['problem']} n={rep['n']}: package / calib time {rep['speed_ratio']:.1f}x "
              f"({rep['package_s_per_eval'] * 1e3:.1f} vs {rep['calib_s_per_eval'] * 1e3:.2f} ms per evaluation)")
        print(f"{'budget':>6} {'calib':>11} {'package':>11} {'log10 ratio [95% interval]':>28} {'W-T-L':>8} "
              f"{'verdict':>9}  target")
        for row in rep["rows"]:
            ci = f"{row['mean_difference']:+.2f} [{row['low']:+.2f}, {row['high']:+.2f}]"
            wtl = f"{row['wins']}-{row['ties']}-{row['losses']}"
            print(f"{row['budget']:>6} {row['calib']:>11.4g} {row['package']:>11.4g} {ci:>28} {wtl:>8} "
                  f"{row['verdict']:>9}  {'met' if row['target'] else 'MISSED'}")
    print(f"\ntarget (mean paired log10 ratio <= 0 and wins >= losses at every n and budget, "
          f">= 5x faster): {'MET' if all_ok else 'MISSED'}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"settings": {**COMMON, **extra}, "budget": args.budget, "seeds": args.seeds,
                       "first_seed": args.first_seed,
                       "report": report}, fh, indent=1)


if __name__ == "__main__":
    main()
