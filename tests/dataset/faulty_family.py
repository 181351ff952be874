"""A deliberately faulty problem family for the sweep fault tests (``faulty_family:make``).

theta = (mode, a). f(x; theta) = sum((x - a)^2), x in [-1, 1]^2, except by mode (rounded):
0 normal; 1 the worker process exits (os._exit) on every attempt; 2 the objective raises
(a plain RuntimeError: every experiment fails); 3 the worker kills itself with SIGKILL on the first attempt only (a marker
file in ``marker_dir`` remembers the attempt); 4 a segfault; 5 experiments with x2 > 0.3 fail with
a SimulationError (a failed experiment, recorded as data); 6 returns NaN for x[0] > 0.5; 7 raises on the 4th experiment of the plant; 8 raises while a
file ``broken`` exists in ``marker_dir``,
the worker process exits (a fault the user fixes between runs); 9 the FMU cannot load (FMUError:
a configuration error, the command stops); 10 the experiment hangs; 11 the process aborts (SIGABRT).
``delay`` seconds are slept per experiment, to make plants last long enough to interrupt.
"""

from __future__ import annotations

import ctypes
import os
import signal
import time
from pathlib import Path

import numpy as np

from calib.errors import FMUError, SimulationError
from calib.problems.base import BaseFamily, Evaluation
from calib.space import Space, Variable


class FaultyFamily(BaseFamily):
    def __init__(self, marker_dir: str = "", delay: float = 0.0):
        self.name = "faulty"
        self.marker_dir = marker_dir
        self.delay = float(delay)
        self._calls: dict[float, int] = {}
        self.theta_space = Space((Variable("mode", 0.0, 11.0), Variable("a", -1.0, 1.0)))
        self.x_space = Space((Variable("x1", -1.0, 1.0), Variable("x2", -1.0, 1.0)))
        self.failure_value = 99.0

    @property
    def spec(self):
        return {"name": "faulty_family:make", "options": {"marker_dir": self.marker_dir, "delay": self.delay}}

    def evaluate(self, x, theta, seed=0):
        mode, a = int(round(theta[0])), float(theta[1])
        if self.delay:
            time.sleep(self.delay)
        if mode == 1:
            os._exit(1)
        if mode == 2:
            raise RuntimeError(f"bug in the objective for a={a}")
        if mode == 3:
            marker = Path(self.marker_dir) / f"killed-{a:.6f}"
            if not marker.exists():
                marker.write_text(str(os.getpid()))
                os.kill(os.getpid(), signal.SIGKILL)
        if mode == 4:
            ctypes.string_at(0)
        if mode == 8 and (Path(self.marker_dir) / "broken").exists():
            os._exit(1)
        if mode == 10:
            time.sleep(3600)
        if mode == 11:
            os.abort()
        if mode == 9:
            raise FMUError("faulty.fmu has no binary for this platform")
        if mode == 7:
            self._calls[a] = self._calls.get(a, 0) + 1
            if self._calls[a] == 4:
                raise RuntimeError("bug after three experiments")
        if mode == 5 and x[1] > 0.3:
            raise SimulationError("plant fell over", fmu="faulty", time=1.5, status="error")
        if mode == 6 and x[0] > 0.5:
            return self.guard(float("nan"))
        value = float(np.sum((np.asarray(x) - a) ** 2))
        return Evaluation(value, True, "", {"mode": mode, "shift": a})


def make(marker_dir: str = "", delay: float = 0.0) -> FaultyFamily:
    return FaultyFamily(marker_dir=marker_dir, delay=delay)


def write_plan(path: Path, rows: list[tuple[float, float]]) -> Path:
    """A table plan of (mode, a) rows for this family."""
    import pandas as pd

    pd.DataFrame({"mode": [r[0] for r in rows], "a": [r[1] for r in rows]}).to_csv(path, index=False)
    return path
