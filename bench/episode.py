"""Speed and reproducibility of one closed-loop experiment of the cart-pole MPC case study.

    python bench/episode.py            # full: 40 s experiments, 50 random configurations
    python bench/episode.py --quick    # smoke: 5 random configurations, 1 repeat

Prints, for the good configuration (N_p = 60, Ts = 20 ms) at theta_o: time per 40 s experiment
(wall and this thread's CPU), OSQP iterations per step, the share of the experiment's wall time
inside OSQP's own solve (its info.solve_time summed over the steps, the cold start included) and
inside OSQP at all (info.run_time: the vector updates and warm starts too), and whether iteration
counts are identical between repeats;
with OSQP 1.x defaults ("before") and calib's settings ("after"). Then the same over 50 random
configurations over the full ranges, and J at theta_o for seeds 0, 1, 2 for the good
configuration and the authors' warm-start vector. Targets (issue 4): <= 0.5 s per experiment at
the good configuration on one core (aim 0.3 s), <= 15 % outside OSQP's solve, identical counts.
Both shares are wall clock over wall clock: run it on a quiet machine.
"""

from __future__ import annotations

import os

# Tiny matrices only: OpenBLAS worker threads would just spin and steal the core (setup of one
# experiment takes 34 ms of CPU with them, 7 ms without). Must be set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import time

import numpy as np

from calib.problems.cartpole import AUTHORS_WARM_START, GOOD_X, THETA_O, CartPoleFamily

TIMING = dict(c0=5e-5, c_it=3e-8)
OSQP_DEFAULTS = dict(alpha=1.6, adaptive_rho_interval=50, check_termination=25, check_dualgap=True, warm_start="previous")
"""OSQP 1.1.3's own defaults, with its own (unshifted) warm start."""


def timed(family, x, theta=THETA_O, seed=0):
    """(result, wall s, CPU s of this thread). The machine is shared: wall time includes waiting
    for the core, the thread's CPU time is what one experiment costs on one core."""
    w, c = time.perf_counter(), time.thread_time()
    res = family.experiment(x, theta, seed)
    return res, time.perf_counter() - w, time.thread_time() - c


def good_config(label, osqp, repeats):
    fam = CartPoleFamily(osqp=osqp, **TIMING)
    timed(fam, GOOD_X)  # build the QP structure and load the FMU once, as a worker would
    walls, cpus, shares, run_shares, its = [], [], [], [], []
    for _ in range(repeats):
        res, wall, cpu = timed(fam, GOOD_X)
        walls.append(wall)
        cpus.append(cpu)
        shares.append(res.cost["osqp_solve_time"] / wall)
        run_shares.append(res.cost["osqp_run_time"] / wall)
        its.append(res.iterations)
    same = all(np.array_equal(its[0], i) for i in its)
    it = its[0]
    print(f"{label:7s} good config: cpu {np.median(cpus):.3f} s (min {min(cpus):.3f}), wall {np.median(walls):.3f} s, "
          f"inside OSQP solve {np.median(shares) * 100:.1f} % (inside OSQP at all {np.median(run_shares) * 100:.1f} %), iterations/step median {np.median(it):.0f} "
          f"mean {it.mean():.1f} max {it.max()}, identical between {repeats} runs: {same}, J {res.J:.4f}")
    return {"wall_s": float(np.median(walls)), "wall_min_s": float(min(walls)), "cpu_s": float(np.median(cpus)),
            "osqp_share": float(np.median(shares)), "osqp_run_share": float(np.median(run_shares)), "iter_median": float(np.median(it)), "iter_mean": float(it.mean()),
            "iter_max": int(it.max()), "identical": bool(same), "J": res.J}


def random_configs(n, seed):
    fam = CartPoleFamily(**TIMING)
    X = fam.x_space.sample(n, seed)
    rows = []
    for x in X:
        a, wall, cpu = timed(fam, x)
        b = fam.experiment(x, THETA_O, 0)
        run = a.iterations > 0
        rows.append({"wall": wall, "cpu": cpu, "share": a.cost["osqp_solve_time"] / max(wall, 1e-9),
                     "iter_median": float(np.median(a.iterations[run])) if run.any() else 0.0,
                     "stop": a.cost["stop_reason"] or "none", "T_stop": a.cost["stop_time"],
                     "identical": bool(np.array_equal(a.iterations, b.iterations) and a.J == b.J), "J": a.J})
    wall = np.array([r["cpu"] for r in rows])
    per40 = np.array([r["cpu"] * 40.0 / max(r["T_stop"], 1e-3) for r in rows if r["T_stop"] > 1.0])
    share = np.array([r["share"] for r in rows])
    stops = {}
    for r in rows:
        stops[r["stop"]] = stops.get(r["stop"], 0) + 1
    print(f"{n} random configurations: cpu per experiment median {np.median(wall):.3f} s, mean {wall.mean():.3f} s, "
          f"max {wall.max():.3f} s; per 40 s of simulated time (runs > 1 s) median {np.median(per40):.3f} s; inside OSQP solve "
          f"median {np.median(share) * 100:.1f} %; iterations/step median of medians "
          f"{np.median([r['iter_median'] for r in rows]):.0f}; identical J and iterations on rerun: "
          f"{sum(r['identical'] for r in rows)}/{n}; stop reasons {stops}")
    return {"rows": rows, "stops": stops}


def authors_numbers():
    """J at theta_o with the disturbance of REFERENCE.md (0.1 N) and with the one the authors'
    code actually applied (~1e-4 N, see CartPoleFamily)."""
    out = {}
    for dstd in (0.1, 1e-4):
        fam = CartPoleFamily(disturbance_std=dstd, **TIMING)
        for label, x in (("good", GOOD_X), ("authors_warm_start", AUTHORS_WARM_START)):
            Js = []
            for seed in (0, 1, 2):
                ev = fam.evaluate(x, THETA_O, seed)
                Js.append(ev.value)
                if ev.reason:
                    print(f"  {label} seed {seed}: {ev.reason}")
            out[f"{label}@{dstd:g}N"] = Js
            print(f"J at theta_o, {label}, disturbance std {dstd:g} N, seeds 0 1 2: " + " ".join(f"{j:.3f}" for j in Js))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 random configurations, 1 repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--configs", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    repeats, n = (1, 5) if args.quick else (args.repeats, args.configs)
    out = {"before": good_config("before", OSQP_DEFAULTS, repeats), "after": good_config("after", None, repeats)}
    out["random"] = random_configs(n, args.seed)
    out["J_theta_o"] = authors_numbers()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
