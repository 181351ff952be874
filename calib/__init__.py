"""calib: calibrate controller hyperparameters of FMU plants with Meta-GLIS.

The library is organised along the pipeline: plant -> closed loop -> objective -> optimiser ->
dataset -> embedding -> calibration -> bound -> report. The pipeline's functions are exported
here (:mod:`calib.pipeline`, imported on first use so ``import calib`` stays light)::

    import calib
    ds = calib.sweep("rosenbrock", "runs/ds", plants=40, settings={"budget": 4000, "keep": 100})
    model = calib.train(ds, "runs/model", kind="pca")
    run = calib.calibrate_plant(model, {"A": 100.0}, "runs/cal")
    val = calib.validate_model(model, "runs/val", {"plants": 20, "require_bound": False})
    calib.render_report("runs", "report.html")

The CLI (package ``calib_cli``) is a thin layer over the same functions.
"""

from calib.errors import (
    BoundError,
    CalibError,
    ConfigError,
    DataError,
    FMUError,
    SimulationError,
    ToolchainError,
)

__version__ = "0.1.0"

PIPELINE = ("sweep", "train", "calibrate_plant", "validate_model", "render_report")


def __getattr__(name: str):
    if name == "Calibration":  # an external ask/tell session (calib.session)
        from calib.session import Calibration

        return Calibration
    if name in PIPELINE:
        from calib import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'calib' has no attribute {name!r}")

__all__ = [
    "BoundError",
    "Calibration",
    "CalibError",
    "ConfigError",
    "DataError",
    "FMUError",
    "SimulationError",
    "ToolchainError",
    "__version__",
    *PIPELINE,
]
