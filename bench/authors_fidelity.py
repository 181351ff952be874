"""Does calib's cart-pole reproduce the authors' closed loop? One table over their 22 configurations.

The reference is what the authors' own code gives at theta_o, seed 0, 40 s
(``tests/data/authors_configs.json``, from ``shared/authors-configs.md``: 20 random configurations
and two good ones). Each is run through calib's cart-pole family (by default under
``profile=authors``) and compared: does it stop (and why), and where neither stops, is J within
0.3 of theirs. Their J leaves out J_calc (their wall clock), so calib's is compared without it too.

The four configurations that stop on compute time in their loop (rand_02, 07, 13, 16) depend on
the machine; they are shown, compared through the profile's timing model, and counted apart from
the 16 whose outcome does not depend on the machine. "worst/limit" is the slowest step in the
timing model against the 2 Ts deadline: a compute-time outcome with the two close is a knife edge.

Two of the 16 depend on the machine too. Their own loop (pendulum_MPC_sim.py and pyMPC with
their package versions, transcribed with numba left out and this thread's CPU time for their
wall clock), run here at the interval OSQP 0.6.7 picks (25), needs 725 iterations in one step of rand_04 (44 ms modelled against 32) and 2950 at
12.84 s in rand_15 (131 ms against 60), so it stops on compute time where their record shows
none; the record needs a machine 1.4x (rand_04) and 2.2x (rand_15) faster, while their rand_07
stop at 0.60 s needs one at most 1.28x faster. Through the same timing model their loop stops
where calib does: rand_04 at 2.80 s (525 iterations, 32.02 ms modelled; 31.1 ms measured there,
its first measured overrun is at 24.13 s), rand_15 at 12.84 s.

The plant: their loop integrated the cart-pole with scipy's vode (BDF) asked for the state every
millisecond, which applies each new input late by vode's internal step (calib.plant.vode); the
profile does the same on the FMU's equations. On the FMU itself (``-o plant=fmu``) 13 of the 16
agree: rand_10 then runs to the end (2950 iterations in its hardest step, in OSQP 0.6.7 as in
1.x, where their loop reaches the 4000 cap and fails) and J is off by 0.029 on average (0.083 at
most) instead of 0.007 (0.027).

    python bench/authors_fidelity.py                         # profile=authors, all 22
    python bench/authors_fidelity.py -o profile=calib -o disturbance_std=1e-4   # calib's own loop
    python bench/authors_fidelity.py -o discretisation=zoh   # one part of the profile undone
    python bench/authors_fidelity.py -o plant=fmu            # the FMU instead of their integrator
    python bench/authors_fidelity.py --ids rand_00,rand_05 --workers 2

Takes about 1 minute on a quiet 2-core machine (the vode plant costs about 3 s a configuration) (the authors' loop: about 10 s per configuration).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SPEC = Path(__file__).resolve().parents[1] / "tests" / "data" / "authors_configs.json"
J_TOLERANCE = 0.3


def _option(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"options look like key=value, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def run_one(args: tuple[dict, dict, int]) -> dict:
    from calib.problems.cartpole import CartPoleFamily

    config, options, seed = args
    family = CartPoleFamily(**options)
    t0 = time.perf_counter()
    res = family.experiment(np.asarray(config["x"], float), np.asarray(SPEC_DOC["theta"], float), seed)
    c = res.cost
    # Their J has no J_calc term (it came from their wall clock): compare like with like.
    J = math.log(max(c["J_perf"], 1e-300)) + math.log1p(c["J_stop"]) if c["stop_reason"] != "crashed" else c["J"]
    return {
        "id": config["id"], "stop": c["stop_reason"] or None, "stop_time": c["stop_time"], "J": J, "J_calc": c["J_calc"],
        "detail": c["stop_detail"], "it_median": c["osqp_iterations_median"], "it_max": c["osqp_iterations_max"],
        # The worst step against the deadline: how far a compute-time outcome is from flipping.
        "worst_ms": 1e3 * c["worst_compute_time"], "limit_ms": 1e3 * family.settings.compute_limit * family.sample_time(config["x"]),
        "seconds": time.perf_counter() - t0,
    }


def agrees(ref: dict, got: dict) -> bool:
    """Same stop / no-stop outcome, and J within J_TOLERANCE where neither stops."""
    if (ref["stop"] is None) != (got["stop"] is None):
        return False
    return ref["stop"] is not None or abs(got["J"] - ref["J"]) <= J_TOLERANCE


def _outcome(stop, t) -> str:
    return "none" if stop is None else f"{stop} {t:.2f} s"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--option", action="append", type=_option, default=[],
                        help="cart-pole problem option key=value (default: profile=authors)")
    parser.add_argument("--ids", default="", help="comma-separated configuration ids (default: all 22)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None, help="also write the rows to this file")
    args = parser.parse_args(argv)

    options = dict(args.option)
    if "profile" not in options:
        options["profile"] = "authors"
    configs = SPEC_DOC["configs"]
    if args.ids:
        wanted = args.ids.split(",")
        unknown = sorted(set(wanted) - {c["id"] for c in configs})
        if unknown:
            parser.error(f"unknown configuration ids {unknown}")
        configs = [c for c in configs if c["id"] in wanted]

    jobs = [(c, options, args.seed) for c in configs]
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(run_one, jobs))
    else:
        rows = [run_one(j) for j in jobs]

    print(f"options: {options}, seed {args.seed}")
    head = (f"{'config':15s} {'authors':28s} {'J':>7s} | {'calib':28s} {'J':>7s} {'it med/max':>11s} "
            f"{'worst/limit ms':>15s} | agree")
    print(head)
    print("-" * len(head))
    tally = {"machine-independent": [0, 0], "compute-time in theirs": [0, 0], "good": [0, 0]}
    errors: list[float] = []
    for ref, got in zip(configs, rows):
        ok = agrees(ref, got)
        group = "good" if not ref["id"].startswith("rand") else (
            "compute-time in theirs" if ref["machine_dependent"] else "machine-independent")
        tally[group][0] += ok
        tally[group][1] += 1
        print(f"{ref['id']:15s} {_outcome(ref['stop'], ref['stop_time'] or 0):28s} {ref['J']:7.3f} | "
              f"{_outcome(got['stop'], got['stop_time']):28s} {got['J']:7.3f} {got['it_median']:5.0f}/{got['it_max']:<5d} "
              f"{got['worst_ms']:7.2f}/{got['limit_ms']:<7.1f} | "
              f"{'yes' if ok else 'NO'}{'' if group == 'machine-independent' else ' *'}")
        if ref["stop"] is None and got["stop"] is None:
            errors.append(abs(got["J"] - ref["J"]))
    print("-" * len(head))
    for group, (ok, n) in tally.items():
        if n:
            print(f"{group}: {ok}/{n} agree")
    if errors:
        print(f"|J - theirs| where neither stops: mean {np.mean(errors):.3f}, max {np.max(errors):.3f} over {len(errors)}")
    print("* not among the 16 machine-independent configurations")
    if args.json:
        args.json.write_text(json.dumps({"options": options, "rows": rows}, indent=1))
    return 0


SPEC_DOC = json.loads(SPEC.read_text())

if __name__ == "__main__":
    raise SystemExit(main())
