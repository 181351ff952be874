"""One exception hierarchy for calib.

Every error a user can cause derives from :class:`CalibError` and also from the builtin it
resembles, so ``except ValueError`` keeps working for callers that do not know calib.
The CLI prints ``str(error)`` as one line and exits non-zero, so messages name the value and
the rule that it broke.
"""

from __future__ import annotations


class CalibError(Exception):
    """Base class of every error calib raises on purpose."""


class ConfigError(CalibError, ValueError):
    """A setting, option, config file or problem definition is invalid."""


class DataError(CalibError, ValueError):
    """A dataset, model directory or run directory is missing, corrupt or inconsistent."""


class ReplayMismatch(DataError):
    """A record of experiments that the search resuming from it does not reproduce (it asks
    another point): the record belongs to another search."""


class FMUError(CalibError, ValueError):
    """An FMU file cannot be used: not an FMU, no co-simulation, no binary, unknown variable."""


class SimulationError(CalibError, RuntimeError):
    """A simulation failed while running.

    Carries the FMU (or model) name, the simulation time and the FMI status so a closed loop
    can record the failure as a failed experiment instead of crashing.
    """

    def __init__(self, message: str, *, fmu: str = "", time: float = float("nan"), status: str = ""):
        super().__init__(message)
        self.fmu = fmu
        self.time = time
        self.status = status


class BoundError(CalibError, ValueError):
    """The sub-optimality bound cannot be computed for the requested alpha, delta and m."""


class ToolchainError(CalibError, RuntimeError):
    """Building an FMU from Modelica source failed (parser, code generation or compiler)."""


class ExperimentTimeout(SimulationError):
    """One experiment ran longer than its time limit. Transient: the driver retries it a bounded
    number of times before recording it as a failed experiment with reason ``timeout``."""

    reason = "timeout"


class WorkerDied(CalibError, RuntimeError):
    """The process running an experiment died (killed, out of memory, segfault). Transient."""

    reason = "worker died"


TRANSIENT = (ExperimentTimeout, WorkerDied)
"""Errors the evaluation driver retries before recording a failed experiment."""

CONFIGURATION = (ConfigError, FMUError)
"""Errors that mean the family cannot run at all: the command stops before spending its budget."""
