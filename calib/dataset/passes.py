"""What the passes over a finished sweep share (calib.dataset.transfer, calib.dataset.refine).

A pass gives some plants of a finished sweep more experiments: one task per plant, run by the
sweep's executors, each plant's rows written as one part (``<pass>-000042.parquet``) with a
journal event, its experiments logged as they end so that an interrupted pass resumes. The
rows are evaluated with the plant's own sweep evaluation seed and numbered after its earlier
experiments; :func:`calib.dataset.load_dataset` ranks them with the plant's own points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from calib.dataset.executors import Crash, run_tasks
from calib.dataset.store import RunStore
from calib.errors import DataError
from calib.manifest import Manifest


@dataclass
class PassSummary:
    run_dir: Path
    plants: int
    """Plants with a part of this pass (this session's and earlier ones)."""
    resumed: int
    evaluations: int
    """Experiments run in this session."""
    failed_evaluations: int
    improved: int
    """Plants (of this session) whose best value the pass lowered."""
    seconds: float


@dataclass
class PassResult:
    rows: Any  # pandas.DataFrame in the dataset row format
    seconds: float


def require_finished_sweep(run_dir: Path, manifest: Manifest, store: RunStore, kind: str) -> dict[int, Any]:
    """The finished plants of the sweep in ``run_dir``; a DataError while any is pending."""
    finished = store.finished()
    planned = int(manifest.section("plan").get("n", len(finished)))
    if len(finished) < planned:
        raise DataError(
            f"{run_dir} holds {len(finished)} of {planned} plants; finish the sweep (run its command again) "
            f"before the {kind} pass, which needs every plant's best point"
        )
    return finished


def run_pass(kind: str, store: RunStore, tasks: list, worker: Callable[[Any], PassResult], resumed: int,
             before: dict[int, float], total: int, *, workers: int | None, scheduler: str | None,
             dask_workers: int | None, progress: Callable[[int, int], None] | None) -> PassSummary:
    """Run the plants ``tasks`` of pass ``kind`` (``resumed`` plants have their part from earlier
    sessions) and record each plant's part as it finishes. ``before``: each plant's best value
    before the pass; ``total``: this session's experiments, for ``progress(done, total)``, which
    counts finished plants' experiments and what the plants in flight report."""
    from calib.dataset.sweep import _running

    live = store.progress_dir()
    started = time.perf_counter()
    evaluations = failed = improved = finished_experiments = 0
    done = resumed
    failed_plants: dict[int, str] = {}

    def report() -> None:
        if progress:
            progress(min(finished_experiments + _running(live), total), total)

    report()
    for task, outcome in run_tasks(tasks, worker, _instance, workers=workers, scheduler=scheduler,
                                   dask_workers=dask_workers, on_tick=report):
        Path(task.progress_file).unlink(missing_ok=True)
        finished_experiments += task.experiments
        if isinstance(outcome, Crash):
            failed_plants[task.instance] = outcome.reason
            continue
        rows = outcome.rows
        ok = rows["ok"].astype(bool)
        store.record_pass(kind, task.instance, rows, failed=int((~ok).sum()), seconds=outcome.seconds)
        Path(task.log_file).unlink(missing_ok=True)  # the part holds the plant's experiments now
        done += 1
        evaluations += len(rows)
        failed += int((~ok).sum())
        good = rows.loc[ok, "f"]
        improved += int(len(good) > 0 and float(good.min()) < before[task.instance])
        report()
    if failed_plants:
        listed = ", ".join(f"{k} ({v})" for k, v in sorted(failed_plants.items()))
        raise DataError(f"the {kind} pass failed for plant(s) {listed}; the others are saved: "
                        "fix the cause and run the same command again to retry them")
    return PassSummary(store.run_dir, done, resumed, evaluations, failed, improved, time.perf_counter() - started)


def _instance(task: Any) -> int:
    return task.instance


def summary_line(kind: str, run_dir: Any, s: PassSummary, what: str) -> str:
    """The line ``calib dataset transfer`` / ``refine`` end with."""
    return (f"{kind} pass of {run_dir}: {s.plants} plants ({s.resumed} from earlier runs), {s.evaluations} "
            f"experiments ({s.failed_evaluations} failed) in {s.seconds:.1f} s; {s.improved} plant{'s' if s.improved != 1 else ''} {what}")
