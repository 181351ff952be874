"""Reading a sweep's run directory: the dataset table and a summary of the sweep."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from calib.dataset.store import PASSES, RunStore, logged_experiments, part_name, pass_name
from calib.errors import DataError
from calib.manifest import Manifest, read_manifest

def load_dataset(run_dir: str | Path, *, require_complete: bool = False, passes: tuple[str, ...] = PASSES):
    """The dataset of a sweep as one DataFrame, one row per stored point.

    Columns: ``instance``, ``theta.<name>``..., ``x.<name>``..., ``f``, ``rank`` (0 = best ok point
    of its instance; failures ranked after), ``ok``, ``reason`` ("" when ok), and ``info.<key>``
    scalars (``info.eval`` is the index of the evaluation within its plant's run). Rows are sorted
    by instance then rank. Only finished plants are included; with ``require_complete`` a sweep
    with pending plants is an error.

    A plant with a transfer part (:mod:`calib.dataset.transfer`) or a refine part
    (:mod:`calib.dataset.refine`) is ranked over its own and those experiments together, keeping
    the sweep's K best ok points (then every failure); ``info.from_plant`` names the plant a
    transferred point came from. ``passes`` names the passes read (``()``: the sweep's own rows).
    """
    import pandas as pd

    manifest = read_manifest(run_dir, kind="dataset")
    store = RunStore(run_dir)
    finished = store.finished()
    if require_complete:
        total = int(manifest.section("plan").get("n", len(finished)))
        if len(finished) < total:
            raise DataError(f"{run_dir} holds {len(finished)} of {total} plants; run the sweep command again to finish it")
    names = _names(manifest)
    done = {kind: store.finished_pass(kind) for kind in passes}
    keep = int(manifest.settings.get("keep", 0)) or None
    frames = []
    for instance in sorted(finished):
        frame = _read_part(store.parts / part_name(instance), instance)
        extra = [_read_part(store.parts / pass_name(kind, instance), instance)
                 for kind in passes if instance in done[kind]]
        if extra:
            frame = _rank_with_passes(frame, extra, keep)
        frames.append(frame)
    if not frames:
        columns = ["instance", *[f"theta.{n}" for n in names["theta"]], *[f"x.{n}" for n in names["x"]],
                   "f", "rank", "ok", "reason"]
        return pd.DataFrame({c: [] for c in columns})
    frame = pd.concat(frames, ignore_index=True)
    return frame.sort_values(["instance", "rank"], kind="stable").reset_index(drop=True)


def best_by_pass(run_dir: str | Path) -> dict[str, Any]:
    """Each plant's best ok value after each stage the dataset went through: ``{"sweep": s,
    "transfer": s, "refine": s}`` (pandas Series by instance), a pass present once it has run on
    some plant, each stage over the sweep and every pass before it. Reads each part's f and ok
    columns once."""
    import pandas as pd

    store = RunStore(run_dir)
    done = {kind: store.finished_pass(kind) for kind in PASSES}
    kinds = [kind for kind in PASSES if done[kind]]
    best: dict[str, dict[int, float]] = {kind: {} for kind in ("sweep", *kinds)}
    for instance in sorted(store.finished()):
        value = _best_ok(store.parts / part_name(instance), instance)
        best["sweep"][instance] = value
        for kind in kinds:
            if instance in done[kind]:
                value = float(np.fmin(value, _best_ok(store.parts / pass_name(kind, instance), instance)))
            best[kind][instance] = value
    return {kind: pd.Series(values, dtype=float).dropna() for kind, values in best.items()}


def _best_ok(path: Path, instance: int) -> float:
    frame = _read_part(path, instance, columns=["f", "ok"])
    f = frame["f"].to_numpy(float)[frame["ok"].astype(bool).to_numpy()]
    return float(f.min()) if f.size else float("nan")


def pass_gains(stages: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """For each pass of :func:`best_by_pass`: how many plants' best value it lowered, and the mean
    best over the plants before and after it."""
    gains = {}
    names = list(stages)
    for before, after in zip(names, names[1:]):
        b, a = stages[before], stages[after]
        common = a.index.intersection(b.index)
        if common.empty:
            continue
        gains[after] = {"lowered": int((a[common] < b[common]).sum()),
                        "mean_before": float(b[common].mean()), "mean_after": float(a[common].mean())}
    return gains


def _read_part(path: Path, instance: int, columns: list[str] | None = None):
    import pandas as pd

    try:
        return pd.read_parquet(path, columns=columns)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise DataError(f"part of plant {instance} in {path.parent} cannot be read: {exc}") from None


def _rank_with_passes(own, extra: list, keep: int | None):
    """One plant's rows ranked over its own and its passes' experiments: the ``keep`` best ok
    points (ties to its own, then to earlier rows), then every failure in stored order."""
    import pandas as pd

    rows = pd.concat([own, *extra], ignore_index=True)
    ok = rows["ok"].astype(bool).to_numpy()
    good = rows[ok].sort_values("f", kind="stable").head(keep)
    ranked = pd.concat([good, rows[~ok]], ignore_index=True)
    ranked["rank"] = np.arange(len(ranked), dtype=np.int64)
    return ranked


def _names(manifest: Manifest) -> dict[str, list[str]]:
    return {which: [v["name"] for v in manifest.problem.get(f"{which}_space", [])] for which in ("theta", "x")}


def dataset_info(run_dir: str | Path) -> dict[str, Any]:
    """Summary of a sweep: plants done and pending, failures by reason, best value per plant, time."""
    manifest = read_manifest(run_dir, kind="dataset")
    store = RunStore(run_dir)
    entries = store.entries()
    finished = store.finished()
    plan = store.read_plan()
    planned = [int(i) for i in plan["instance"]]
    pending = [i for i in planned if i not in finished]
    plant_failures = Counter(e.get("reason", "").splitlines()[0] if e.get("reason") else "?"
                             for e in finished.values() if e.get("status") != "ok")
    experiment_failures: Counter = Counter()
    for e in finished.values():
        if e.get("status") == "ok":
            experiment_failures.update(e.get("failure_reasons", {}))
    data = load_dataset(run_dir)
    # The last stage's best per plant is the dataset's (its K best over the sweep and every pass).
    stages = best_by_pass(run_dir)
    best = {int(k): float(v) for k, v in list(stages.values())[-1].items()}
    sessions = [e for e in entries if e.get("event") == "session"]
    values = np.array(list(best.values())) if best else np.empty(0)
    gains = pass_gains(stages)
    transfers = store.finished_pass("transfer")
    refines = store.finished_pass("refine")
    return {
        "run_dir": str(run_dir),
        "problem": manifest.problem.get("name", "?"),
        "settings": manifest.settings,
        "plan": manifest.section("plan"),
        "plants": len(planned),
        "done": len(finished),
        "pending": len(pending),
        "pending_ids": pending,
        "failed_plants": sum(plant_failures.values()),
        "plant_failures": dict(plant_failures),
        "experiments": int(sum(e.get("evaluations", 0) for e in finished.values())),
        "failed_experiments": int(sum(e.get("failed_evaluations", 0) for e in finished.values())),
        "experiment_failures": dict(experiment_failures),
        "rows": int(len(data)),
        "best": best,
        "best_summary": (
            {"min": float(values.min()), "median": float(np.median(values)), "max": float(values.max())}
            if len(values) else {}
        ),
        "plant_seconds": float(sum(e.get("seconds", 0.0) for e in finished.values())),
        "plant_cpu_seconds": float(sum(e.get("cpu_seconds", 0.0) for e in finished.values())),
        # Sessions of calib 0.1 journaled their seconds on the session line, at its end.
        "wall_seconds": float(sum(e.get("seconds", 0.0) for e in entries if e.get("event") in ("session", "session_end"))),
        "sessions": len(sessions),
        "worker_deaths": sum(1 for e in entries if e.get("event") == "worker_died"),
        "interrupted_plants": sum(1 for e in entries if e.get("event") == "interrupted"),
        "inflight": logged_experiments(run_dir, pending),
        "transfer": manifest.get("transfer"),
        "transfer_plants": len(transfers),
        "transfer_experiments": int(sum(e.get("evaluations", 0) for e in transfers.values())),
        "transfer_failed_experiments": int(sum(e.get("failed_evaluations", 0) for e in transfers.values())),
        "refine": manifest.get("refine"),
        "refine_plants": len(refines),
        "refine_experiments": int(sum(e.get("evaluations", 0) for e in refines.values())),
        "refine_failed_experiments": int(sum(e.get("failed_evaluations", 0) for e in refines.values())),
        "pass_gains": gains,
    }

