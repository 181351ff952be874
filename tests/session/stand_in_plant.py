"""A stand-in for a real machine: run the asked point with ``calib simulate``, tell calib the CSV.

What an operator's script does between ``calib ask`` and the next ask: read RUN/ask.json, run
the experiment on the machine (here the shipped cart-pole FMU at a theta the session does not
know), and tell the measured trajectory::

    python tests/session/stand_in_plant.py RUN WORK --theta M=1.2 --theta L=0.8 \
        --problem-option T_exp=1 --seed 0

It only shares files with the session: calib is reached through its command line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path
from typing import Callable, Sequence

Calib = Callable[[Sequence[str]], None]


def command_line(args: Sequence[str]) -> None:
    subprocess.run(["calib", *args], check=True)


def one_round(run: Path, work: Path, theta: Sequence[str], options: Sequence[str], seed: int,
              calib: Calib = command_line) -> Path:
    """Run the point waiting in ``run`` and tell its trajectory; returns the measured CSV."""
    ask = run / "ask.json"
    trial = json.loads(ask.read_text())["trial"]
    out = work / f"experiment-{trial:03d}"
    args = ["simulate", "--problem", "cartpole", "--x-file", str(ask), "--seed", str(seed), "--out", str(out)]
    for option in options:
        args += ["--problem-option", option]
    for pair in theta:
        args += ["--theta", pair]
    calib(args)
    csv = out / "trajectories.csv"
    calib(["tell", str(run), "--trajectory", str(csv), "--trial", str(trial)])
    return csv


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("work", type=Path)
    parser.add_argument("--theta", action="append", default=[])
    parser.add_argument("--problem-option", action="append", default=[])
    parser.add_argument("--seed", type=int, default=0)
    a = parser.parse_args(argv)
    print(one_round(a.run, a.work, a.theta, a.problem_option, a.seed))


if __name__ == "__main__":
    main()
