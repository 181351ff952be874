"""The transfer pass of a meta-dataset: every plant tries the best point of the other plants.

A per-plant optimiser with a few hundred experiments ends far from the plant's optimum when
experiments are expensive (the cart-pole: 300 GLIS experiments in 14 dimensions), while the
plants of a family share good regions. Evaluating each plant's best point on every other plant
costs one experiment per pair and, on the medium cart-pole protocol, improved the best stored
point of 22 of 24 plants (mean best J -0.098 -> -0.229): the embedding then learns from optima
that are closer to the real ones.

Each plant's transferred experiments are stored beside its sweep part
(``parts/transfer-000042.parquet``, journal event ``transfer``) and evaluated with that plant's
own sweep evaluation seed, so they are the experiments the sweep would have run for those x.
:func:`calib.dataset.load_dataset` ranks them with the plant's own points and keeps the K best.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from calib.dataset.passes import PassResult, PassSummary, require_finished_sweep, run_pass
from calib.dataset.plan import plant_seeds
from calib.dataset.store import RunStore, plant_log
from calib.errors import ConfigError, DataError
from calib.manifest import MANIFEST, read_manifest, write_json

SOURCE = "info.from_plant"
"""Column naming the plant whose best point a transferred row evaluates (NaN for own points)."""


@dataclass(frozen=True)
class TransferTask:
    """One plant's transfer experiments (picklable, small)."""

    instance: int
    theta: tuple[float, ...]
    family: Mapping[str, Any]
    sweep_seed: int
    first_eval: int
    """``info.eval`` of the first transferred experiment (the plant's sweep budget)."""
    sources: tuple[int, ...]
    """Plants whose best points are tried, in order."""
    X: tuple[tuple[float, ...], ...]
    """Their best points."""
    progress_file: str = ""
    """Where the worker writes how many experiments it has run (live progress only; optional)."""
    log_file: str = ""
    """Where the worker logs each experiment as it ends, and from which a rerun resumes the plant."""

    @property
    def experiments(self) -> int:
        return len(self.X)


def run_transfer(task: TransferTask) -> PassResult:
    """Evaluate one plant's transferred points (executed in a worker process)."""
    from calib.dataset.task import Heartbeat, failed_plant_rows, log_rows
    from calib.history import ExperimentLog
    from calib.optim import make_optimizer
    from calib.problems import cached_family

    started = time.perf_counter()
    family = cached_family(task.family)
    _, eval_seed = plant_seeds(task.sweep_seed, task.instance)
    X = np.asarray(task.X, dtype=float).reshape(len(task.X), family.x_space.dim)
    space = family.x_space
    if len(X):
        key = {k: v for k, v in asdict(task).items() if k not in ("progress_file", "log_file")}
        result = ExperimentLog(task.log_file, key).drive(
            lambda: make_optimizer("stored", space.lower, space.upper, points=X), family, task.theta, len(X),
            seed=eval_seed, progress=Heartbeat(task.progress_file))
        rows = log_rows(family, task, result, np.arange(len(X)))
    else:  # nothing new to try: an empty part still marks the plant done
        rows = failed_plant_rows(family, task, "").iloc[:0]
    rows["info.eval"] += task.first_eval  # numbered after the plant's sweep experiments
    rows[SOURCE] = np.asarray(task.sources, dtype=np.int64)
    return PassResult(rows, time.perf_counter() - started)


def transfer_optima(
    run_dir: str | Path,
    *,
    nearest: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PassSummary:
    """Run (or resume) the transfer pass of a finished sweep in ``run_dir``.

    Every plant with a result tries the best stored point of each other such plant, or of its
    ``nearest`` plants in theta (normalised to the family's box) when given: N (N - 1)
    experiments for N plants, or N x nearest. Plants whose transfer part exists are skipped;
    ``progress(done, total)`` counts this session's experiments, about every second while plants run. Scripts calling this need an
    ``if __name__ == "__main__":`` guard (worker processes, as for :func:`run_sweep`).
    """
    if nearest is not None and nearest < 1:
        raise ConfigError(f"nearest must be >= 1, got {nearest}")
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir, kind="dataset")
    store = RunStore(run_dir)
    store.lock()  # no sweep or second transfer pass writes the directory meanwhile
    try:
        return _transfer(run_dir, manifest, store, nearest, workers, scheduler, dask_workers, progress)
    finally:
        store.unlock()


def _transfer(run_dir, manifest, store, nearest, workers, scheduler, dask_workers, progress) -> PassSummary:
    from calib.dataset.read import load_dataset
    from calib.dataset.select import distinct_in_order
    from calib.problems import cached_family

    require_finished_sweep(run_dir, manifest, store, "transfer")
    settings = {"nearest": nearest, "candidates": "best stored point of each other plant",
                "seed": "each plant's sweep evaluation seed"}
    old = manifest.get("transfer")
    if old is not None and old.get("nearest") != nearest:
        raise DataError(
            f"{run_dir} holds a transfer pass with nearest = {old.get('nearest')}, refusing to mix it with "
            f"nearest = {nearest}; use the same setting"
        )
    family = cached_family(manifest.spec)
    data = load_dataset(run_dir, passes=())
    ok = data[data["ok"].astype(bool)]
    best = ok.sort_values(["instance", "rank"], kind="stable").groupby("instance", sort=True).head(1)
    ids = best["instance"].to_numpy(np.int64)
    theta_cols = [f"theta.{n}" for n in family.theta_space.names]
    x_cols = [f"x.{n}" for n in family.x_space.names]
    thetas = best[theta_cols].to_numpy(float)
    X_best = best[x_cols].to_numpy(float)
    unit = family.theta_space.to_unit(thetas)
    settings_sweep = manifest.settings
    decimals = int(settings_sweep.get("decimals", 6))
    done = store.finished_pass("transfer")
    live = store.progress_dir()
    tasks = []
    for row, instance in enumerate(ids):
        if int(instance) in done:
            continue
        others = np.flatnonzero(ids != instance)
        if nearest is not None:
            d = np.linalg.norm(unit[others] - unit[row], axis=1)
            others = others[np.argsort(d, kind="stable")[:nearest]]
        # A point the plant already stored is not run again.
        own = ok.loc[ok["instance"] == instance, x_cols].to_numpy(float)
        u = family.x_space.to_unit(np.vstack([own, X_best[others]]))
        fresh = distinct_in_order(u, len(u), decimals)
        others = others[fresh[fresh >= len(own)] - len(own)]
        tasks.append(TransferTask(
            int(instance), tuple(map(float, thetas[row])), dict(family.spec), int(manifest.seeds["sweep"]),
            int(settings_sweep.get("budget", 0)), tuple(int(ids[j]) for j in others),
            tuple(tuple(map(float, X_best[j])) for j in others), str(live / f"plant-{int(instance)}"),
            str(plant_log(run_dir, instance, "transfer")),
        ))
    if old is None:
        write_json(run_dir / MANIFEST, {**manifest, "transfer": settings})
    before = dict(zip(ids.tolist(), best["f"].to_numpy(float)))
    return run_pass("transfer", store, tasks, run_transfer, len(done), before, sum(len(t.X) for t in tasks),
                    workers=workers, scheduler=scheduler, dask_workers=dask_workers, progress=progress)
