"""Meta-datasets: sweeps of one optimiser run per plant over a family, stored as Parquet parts.

``run_sweep`` runs (or resumes) a sweep into a run directory; ``load_dataset`` reads it back as
one table with a row per stored point (``instance``, ``theta.*``, ``x.*``, ``f``, ``rank``,
``ok``, ``reason``, ``info.*``); ``dataset_info`` summarises it.
"""

from calib.dataset.plan import PLAN_KINDS, SweepPlan, make_plan, plant_seeds
from calib.dataset.read import load_dataset, dataset_info
from calib.dataset.select import distinct_best
from calib.dataset.sweep import SweepProgress, SweepSettings, SweepSummary, run_sweep, sweep_section
from calib.dataset.task import PlantTask, run_plant
from calib.optim.registry import OPTIMIZERS

__all__ = [
    "OPTIMIZERS",
    "PLAN_KINDS",
    "PlantTask",
    "SweepPlan",
    "SweepProgress",
    "SweepSettings",
    "SweepSummary",
    "dataset_info",
    "distinct_best",
    "load_dataset",
    "make_plan",
    "plant_seeds",
    "run_plant",
    "run_sweep",
    "sweep_section",
]
