"""A factory family that logs every experiment it runs and can be interrupted like a Ctrl-C
(``interrupting_family:make``), for the tests of runs interrupted in the middle of a plant.

theta = (a, b); f(x; theta) = (x1 - a)^2 + 2 (x2 - b)^2 + 0.3 sin(5 x1) x2 on [-1, 1]^2. Each
experiment appends its x to ``log_dir/calls``. While ``log_dir/stop_at`` holds a number n, the
experiment that would be the (n+1)-th in ``calls`` raises KeyboardInterrupt instead (the file is
removed then, so the next run goes through). Each experiment sleeps ``delay`` seconds first.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from calib.problems.base import BaseFamily, Evaluation
from calib.space import Space, Variable


class InterruptingFamily(BaseFamily):
    def __init__(self, log_dir: str, delay: float = 0.0):
        self.name = "interrupting"
        self.log_dir, self.delay = Path(log_dir), float(delay)
        self.theta_space = Space((Variable("a", -0.8, 0.8), Variable("b", -0.8, 0.8)))
        self.x_space = Space((Variable("x1", -1.0, 1.0), Variable("x2", -1.0, 1.0)))
        self.failure_value = 50.0

    @property
    def spec(self):
        return {"name": "interrupting_family:make", "options": {"log_dir": str(self.log_dir), "delay": self.delay, "isolate": False}}

    def evaluate(self, x, theta, seed=0):
        time.sleep(self.delay)
        calls, stop = self.log_dir / "calls", self.log_dir / "stop_at"
        done = len(calls.read_text().splitlines()) if calls.is_file() else 0
        if stop.is_file() and done >= int(stop.read_text()):
            stop.unlink()
            raise KeyboardInterrupt
        with open(calls, "a") as fh:
            fh.write(f"{x[0]!r} {x[1]!r}\n")
        a, b = float(theta[0]), float(theta[1])
        if x[0] > 0.9:  # a crashed simulation in a corner of the box: replayed as a failure
            raise RuntimeError("solver diverged")
        value = (x[0] - a) ** 2 + 2 * (x[1] - b) ** 2 + 0.3 * np.sin(5 * x[0]) * x[1]
        return Evaluation(float(value), True, "", {"shift": a})


def make(log_dir: str, delay: float = 0.0) -> InterruptingFamily:
    return InterruptingFamily(log_dir, delay)


def calls(log_dir: str | Path) -> int:
    path = Path(log_dir) / "calls"
    return len(path.read_text().splitlines()) if path.is_file() else 0
