"""Compute time of one controller step: the wall clock, or a deterministic model of it.

The model is T_calc = kappa (c0 + c_it n_var iterations): OSQP's time per iteration grows with
the number of QP variables, c0 covers the observer update and the per-solve overhead, and kappa
scales to a slower target (the authors' Raspberry Pi was about 10x slower than their PC).
c0 and c_it are fitted once per machine by ``calib timing calibrate`` and stored in a JSON file
(``$CALIB_TIMING_FILE`` or ``~/.config/calib/timing.json``).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from calib.errors import ConfigError, DataError

DEFAULT_C0 = 50e-6
"""Fallback per-step overhead, s: fitted on the development machine (x86_64 VM, OSQP 1.1.3,
c0 = 52 us, c_it = 31 ns, Pearson r 0.998 over 15 configurations), rounded."""
DEFAULT_C_IT = 30e-9
"""Fallback time per OSQP iteration and QP variable, s (development machine)."""


@dataclass(frozen=True)
class TimingModel:
    """T_calc = kappa (c0 + c_it n_var iterations)."""

    c0: float = DEFAULT_C0
    """Per-step overhead (observer update, solver call), s."""
    c_it: float = DEFAULT_C_IT
    """Time per OSQP iteration per QP variable, s."""
    kappa: float = 1.0
    """Slow-down factor of the target hardware relative to this machine."""
    source: str = "default"
    """Where c0 and c_it came from: 'default', 'explicit' or the calibration file path."""

    def __post_init__(self) -> None:
        for name in ("c0", "c_it", "kappa"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"timing {name} must be a finite number >= 0, got {value!r}")
        if self.kappa <= 0:
            raise ConfigError(f"timing kappa must be positive, got {self.kappa!r}")

    def time(self, n_var: int, iterations: int) -> float:
        """Modelled compute time of one step, s."""
        return self.kappa * (self.c0 + self.c_it * n_var * iterations)

    def times(self, n_var: int, iterations: np.ndarray) -> np.ndarray:
        """:meth:`time` of every entry of ``iterations``, bit for bit (the same operations in the same order)."""
        return self.kappa * (self.c0 + self.c_it * n_var * np.asarray(iterations, dtype=float))

    def first_exceeding(self, n_var: int, limit: float) -> int | None:
        """Smallest iteration count >= 0 whose modelled time exceeds ``limit`` (None: none does).

        Exact for the model as computed: the closed-form estimate is corrected with :meth:`time`
        itself, so ``time(n_var, i) > limit`` holds exactly when ``i >= first_exceeding(...)``
        (time is non-decreasing in i) and the loop can test iteration counts instead.
        """
        if self.time(n_var, 0) > limit:
            return 0
        per_it = self.kappa * self.c_it * n_var
        if per_it <= 0:
            return None
        i = max(1, int(math.floor((limit - self.kappa * self.c0) / per_it)) + 1)
        while i > 1 and self.time(n_var, i - 1) > limit:
            i -= 1
        while not self.time(n_var, i) > limit:
            i += 1
        return i

    def max_iterations(self, n_var: int, limit: float) -> int:
        """Smallest iteration count whose modelled time exceeds ``limit`` (at least 1)."""
        first = self.first_exceeding(n_var, limit)
        return 1_000_000 if first is None else max(1, first)

    def to_dict(self) -> dict:
        return asdict(self)


def timing_file() -> Path:
    """Where the calibrated constants live (``$CALIB_TIMING_FILE`` overrides)."""
    env = os.environ.get("CALIB_TIMING_FILE")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".config" / "calib" / "timing.json"


def load_timing(kappa: float = 1.0, path: str | os.PathLike | None = None) -> TimingModel:
    """The calibrated model of this machine, or the documented defaults if never calibrated."""
    file = Path(path) if path is not None else timing_file()
    if not file.is_file():
        if path is not None:
            raise DataError(f"timing file {str(file)!r} does not exist; run 'calib timing calibrate'")
        return TimingModel(kappa=kappa)
    try:
        data = json.loads(file.read_text())
        return TimingModel(c0=float(data["c0"]), c_it=float(data["c_it"]), kappa=kappa, source=str(file))
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(f"timing file {str(file)!r} is not valid ({exc}); run 'calib timing calibrate' again") from exc


def fit_timing(n_var: np.ndarray, iterations: np.ndarray, seconds: np.ndarray) -> tuple[float, float, float]:
    """Least-squares fit seconds ~ c0 + c_it n_var iterations; returns (c0, c_it, Pearson r)."""
    work = np.asarray(n_var, float) * np.asarray(iterations, float)
    seconds = np.asarray(seconds, float)
    if work.size < 3 or np.ptp(work) == 0:
        raise DataError("timing fit needs at least 3 steps with different amounts of work")
    M = np.column_stack([np.ones_like(work), work])
    (c0, c_it), *_ = np.linalg.lstsq(M, seconds, rcond=None)
    r = float(np.corrcoef(work, seconds)[0, 1])
    return max(float(c0), 0.0), max(float(c_it), 0.0), r
