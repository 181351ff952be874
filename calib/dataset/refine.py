"""The refine pass of a meta-dataset: every plant runs a model's Meta-GLIS, as a new plant would.

Where experiments are expensive the sweep's per-plant search ends far from each plant's optimum
(the cart-pole: 300 GLIS experiments in 14 dimensions), while a Meta-GLIS trained on those very
results reaches better controllers on new plants in 30 experiments than GLIS in x did in 300.
So each training plant runs the Meta-GLIS of a model fitted on the dataset, with the stored
optima of the *other* plants (leave-one-out: its own are what it would otherwise try first), and
its experiments join its rows: a model fitted afterwards learns from optima closer to the real
ones. This is one step of amortised self-training, costing ``budget`` experiments per plant.

Each plant's refine experiments are stored beside its sweep part (``parts/refine-000042.parquet``,
journal event ``refine``), evaluated with that plant's own sweep evaluation seed and numbered
after its earlier experiments. A point the plant already stored is not stored twice.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from calib.dataset.passes import PassResult, PassSummary, require_finished_sweep, run_pass
from calib.dataset.plan import plant_seeds
from calib.dataset.store import RunStore, plant_log
from calib.errors import ConfigError, DataError
from calib.manifest import MANIFEST, read_manifest, write_json

BEFORE = ("transfer",)
"""The passes whose rows the refine pass starts from (and whose stored optima its Meta-GLIS uses)."""


@dataclass(frozen=True)
class RefineTask:
    """One plant's refine run (picklable, small)."""

    instance: int
    theta: tuple[float, ...]
    family: Mapping[str, Any]
    sweep_seed: int
    first_eval: int
    """``info.eval`` of the first refine experiment (after the plant's sweep and transfer ones)."""
    run_dir: str
    model_dir: str
    fit: str
    """The model's fit digest: a log written with another fit is not replayed."""
    settings: Mapping[str, Any]
    """The Meta-GLIS settings (as a mapping); ``budget`` experiments are run."""
    decimals: int = 6
    """The sweep's: two points are the same when their unit-box coordinates agree to this many decimals."""
    progress_file: str = ""
    log_file: str = ""

    @property
    def experiments(self) -> int:
        return int(self.settings["budget"])


@lru_cache(maxsize=2)
def _start(run_dir: str, fit: str):
    """The dataset as the refine pass started from it, read once per worker process: it does not
    change during the pass (its own parts are not read), and the fit of a first model it was
    fitted on keys it."""
    from calib.dataset.read import load_dataset

    return load_dataset(run_dir, passes=BEFORE)


def _others(run_dir: str, fit: str, instance: int, family: Any):
    """The stored optima of every plant but ``instance`` and the plant's own ok rows, as the
    refine pass started from them."""
    from calib.stored import StoredOptima

    df = _start(run_dir, fit)
    own = df["instance"].to_numpy() == instance
    others = StoredOptima.from_dataset(df[~own], family.theta_space.names, family.x_space.names, family.theta_space)
    return others, df[own & df["ok"].astype(bool).to_numpy()]


def refine_search(embedding: Any, settings: Any, stored: Any, theta: np.ndarray, known: np.ndarray,
                  space: Any, decimals: int) -> Any:
    """The Meta-GLIS a plant of the refine pass runs: the model's, with the stored optima
    ``stored`` of the other plants, its stage-1 list without the points ``known`` to the plant
    (after a transfer pass, a plant's best is often another plant's best point)."""
    from calib.dataset.select import distinct_in_order
    from calib.staged import StagedMetaGLIS, latent_design, parse_stages, stage_one_points

    stages = parse_stages(settings.stages)
    points = None
    if "stored" in stages:
        points = stage_one_points(embedding, stored, settings, theta)
        u = space.to_unit(np.vstack([known, points]))
        fresh = distinct_in_order(u, len(u), decimals)
        points = points[fresh[fresh >= len(known)] - len(known)]
    # The design of the latent search, which stored+local runs too when its stored list does not transfer.
    design = latent_design(embedding, stored, settings.n_initial, settings.initial, settings.seed, theta)
    return StagedMetaGLIS(embedding, settings, None, theta, points=points, design=design)


def run_refine(task: RefineTask) -> PassResult:
    """Run one plant's Meta-GLIS and return its new distinct experiments (executed in a worker)."""
    from calib.calibrate import MetaGLISSettings
    from calib.dataset.select import distinct_in_order
    from calib.dataset.task import Heartbeat, log_rows
    from calib.embed import load_embedding
    from calib.history import ExperimentLog
    from calib.problems import cached_family
    from calib.settings import settings_from_mapping

    started = time.perf_counter()
    family = cached_family(task.family)
    opt_seed, eval_seed = plant_seeds(task.sweep_seed, task.instance)
    settings = settings_from_mapping(MetaGLISSettings, {**task.settings, "seed": int(opt_seed)}, owner="meta-glis")
    embedding = load_embedding(task.model_dir)
    stored, own = _others(task.run_dir, task.fit, task.instance, family)
    known = own[[f"x.{n}" for n in family.x_space.names]].to_numpy(float)
    theta = np.asarray(task.theta, dtype=float)
    key = {k: v for k, v in asdict(task).items() if k not in ("progress_file", "log_file")}
    result = ExperimentLog(task.log_file, key).drive(
        lambda: refine_search(embedding, settings, stored, theta, known, family.x_space, task.decimals),
        family, theta, settings.budget, seed=eval_seed, progress=Heartbeat(task.progress_file))
    # A point the plant (or this run) already tried is stored once, where it was first tried.
    u = family.x_space.to_unit(np.vstack([known, result.X]))
    fresh = distinct_in_order(u, len(u), task.decimals)
    rows = log_rows(family, task, result, fresh[fresh >= len(known)] - len(known))
    rows["info.eval"] += task.first_eval
    return PassResult(rows, time.perf_counter() - started)


def refine_optima(
    run_dir: str | Path,
    model_dir: str | Path,
    *,
    budget: int = 30,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PassSummary:
    """Run (or resume) the refine pass of a finished sweep in ``run_dir`` with the Meta-GLIS of
    ``model_dir`` (a model fitted on this dataset, after its transfer pass if it has one):
    ``budget`` experiments per plant. Plants whose refine part exists are skipped; a second pass
    with another model, fit or budget is refused. ``progress(done, total)`` counts this session's
    experiments. Scripts calling this need an ``if __name__ == "__main__":`` guard (worker
    processes, as for :func:`calib.dataset.run_sweep`).
    """
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ConfigError(f"budget must be an integer >= 1, got {budget!r}")
    run_dir, model_dir = Path(run_dir), Path(model_dir)
    manifest = read_manifest(run_dir, kind="dataset")
    store = RunStore(run_dir)
    store.lock()  # no sweep or other pass writes the directory meanwhile
    try:
        return _refine(run_dir, model_dir, int(budget), manifest, store, workers, scheduler, dask_workers, progress)
    finally:
        store.unlock()


def _refine(run_dir, model_dir, budget, manifest, store, workers, scheduler, dask_workers, progress) -> PassSummary:
    from calib.calibrate import changed_settings, fit_digest, model_settings
    from calib.staged import resolve_stages
    from calib.dataset.read import load_dataset
    from calib.problems import cached_family

    finished = require_finished_sweep(run_dir, manifest, store, "refine")
    model = read_manifest(model_dir, kind="model")
    trained_on = model.get("inputs", {}).get("dataset_dir")
    if trained_on is None or Path(trained_on).resolve() != run_dir.resolve():
        raise ConfigError(f"the model in {model_dir} was fitted on {trained_on}, not on {run_dir}: "
                          "the refine pass needs a model of this dataset")
    if model.get("inputs", {}).get("dataset_transfer") != manifest.get("transfer"):
        raise ConfigError(f"the model in {model_dir} was fitted before the transfer pass of {run_dir}; "
                          "fit it again (calib train) before the refine pass")
    base = model_settings(model_dir)
    settings = asdict(changed_settings(base, {"budget": budget, "stages": resolve_stages(base.stages)}))
    record = {"model": str(model_dir.resolve()), "fit": fit_digest(model_dir), "budget": budget,
              "settings": settings, "stored": "the other plants' (leave-one-out)",
              "seed": "each plant's sweep seeds"}
    old = manifest.get("refine")
    if old is not None and {k: old.get(k) for k in ("model", "fit", "budget")} != \
            {k: record[k] for k in ("model", "fit", "budget")}:
        changed = ", ".join(f"{k}: {old.get(k)} -> {record[k]}" for k in ("model", "fit", "budget")
                            if old.get(k) != record[k])
        raise DataError(f"{run_dir} holds a refine pass with other inputs ({changed}); refusing to mix them")
    family = cached_family(manifest.spec)
    data = load_dataset(run_dir, passes=BEFORE)
    ok = data[data["ok"].astype(bool)]
    best = ok.groupby("instance")["f"].min()
    sweep = manifest.settings
    done = store.finished_pass("refine")
    transfers = store.finished_pass("transfer")
    live = store.progress_dir()
    thetas = data.groupby("instance", sort=True).head(1).set_index("instance")
    theta_cols = [f"theta.{n}" for n in family.theta_space.names]
    tasks = []
    for instance in sorted(finished):
        if instance in done or instance not in best.index:
            continue  # a plant with no ok point has no optimum to refine from either
        first = int(sweep.get("budget", 0)) + int(transfers.get(instance, {}).get("evaluations", 0))
        tasks.append(RefineTask(
            int(instance), tuple(map(float, thetas.loc[instance, theta_cols])), dict(family.spec),
            int(manifest.seeds["sweep"]), first, str(run_dir.resolve()), str(model_dir.resolve()), record["fit"],
            settings, int(sweep.get("decimals", 6)), str(live / f"plant-{int(instance)}"),
            str(plant_log(run_dir, instance, "refine")),
        ))
    if old is None:
        write_json(run_dir / MANIFEST, {**manifest, "refine": record})
    before = {int(k): float(v) for k, v in best.items()}
    return run_pass("refine", store, tasks, run_refine, len(done), before, budget * len(tasks),
                    workers=workers, scheduler=scheduler, dask_workers=dask_workers, progress=progress)
