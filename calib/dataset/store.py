"""The run directory of a sweep: manifest, plan, Parquet parts and a journal of finished plants.

Layout::

    RUN_DIR/manifest.json        kind "dataset": problem, settings, plan, seeds, versions
    RUN_DIR/plan.parquet         instance, theta.<name> of every planned plant
    RUN_DIR/parts/plant-000042.parquet   rows of one finished plant
    RUN_DIR/parts/transfer-000042.parquet   its transferred experiments (calib.dataset.transfer)
    RUN_DIR/parts/refine-000042.parquet     its refine experiments (calib.dataset.refine)
    RUN_DIR/journal.jsonl        one line per finished plant (and per session)
    RUN_DIR/.inflight/           the experiments of plants in flight (calib.history.ExperimentLog),
                                 removed as each plant's part is written

A part is written to a temporary file and renamed into place, so it is visible only when
complete; the journal line is appended (and fsynced) after the rename. A plant counts as
finished only when it has both. A kill at any moment leaves the plants in flight unfinished;
a re-run redoes them with the same seeds, replaying the experiments their logs hold, so it
loses at most the experiment each was running and gives the same rows.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

from calib.errors import DataError
from calib.manifest import MANIFEST, DirLock, read_manifest, temp_file, write_manifest
from calib.problems.contained import identity

JOURNAL = "journal.jsonl"
LOCK = DirLock.NAME
PLAN = "plan.parquet"
PARTS = "parts"
INFLIGHT = ".inflight"

COMPARED = ("problem", "plan", "settings", "seeds")
"""Manifest sections that must match for a run directory to be resumed."""


def plant_log(run_dir: str | Path, instance: int, kind: str = "plant") -> Path:
    """Where a plant in flight logs each experiment as it ends (calib.history.ExperimentLog): in
    the sweep (``kind`` 'plant') or in a pass over it (:data:`PASSES`)."""
    return Path(run_dir) / INFLIGHT / f"{kind}-{int(instance):06d}.jsonl"


def logged_experiments(run_dir: str | Path, instances: Iterable[int]) -> dict[int, int]:
    """Experiments logged by each of ``instances`` that a stopped session left in flight (the next
    run replays them); plants with none are left out."""
    from calib.history import ExperimentLog

    counts = {int(i): len(ExperimentLog.peek(plant_log(run_dir, i))) for i in instances}
    return {i: n for i, n in counts.items() if n}


def part_name(instance: int) -> str:
    return f"plant-{int(instance):06d}.parquet"


PASSES = ("transfer", "refine")
"""The passes over a finished sweep that add experiments to its plants, in the order they run:
each plant's rows of a pass are one part, ``<pass>-000042.parquet``, and one journal event."""


def pass_name(kind: str, instance: int) -> str:
    return f"{kind}-{int(instance):06d}.parquet"


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for key, value in obj.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    if isinstance(obj, list):
        out = {}
        for index, value in enumerate(obj):
            out.update(_flatten(value, f"{prefix}{index}."))
        return out if obj else {prefix[:-1]: []}
    return {prefix[:-1]: obj}


def describe_difference(old: Mapping[str, Any], new: Mapping[str, Any], limit: int = 5) -> str:
    """Human-readable list of the dotted keys whose values differ between two manifests."""
    a, b = _flatten(json.loads(json.dumps(old, default=str))), _flatten(json.loads(json.dumps(new, default=str)))
    diffs = []
    # Shallow keys first: "plan.n: 8 -> 9" says more than the 40th bound of a space.
    for key in sorted(set(a) | set(b), key=lambda k: (k.count("."), k)):
        if a.get(key, "<missing>") != b.get(key, "<missing>"):
            diffs.append(f"{key}: {_short(a.get(key, '<missing>'))} -> {_short(b.get(key, '<missing>'))}")
    more = f" (and {len(diffs) - limit} more)" if len(diffs) > limit else ""
    return "; ".join(diffs[:limit]) + more


def _short(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


class RunStore:
    """Reads and writes one run directory of plants: a sweep's (``open`` checks it resumes the same
    sweep) or a validation's (its own resume check); ``what`` names the run in a lock refusal."""

    def __init__(self, run_dir: str | os.PathLike, what: str = "sweep"):
        self.run_dir = Path(run_dir)
        self.what = what
        self.parts = self.run_dir / PARTS
        self.journal = self.run_dir / JOURNAL

    # --- opening --------------------------------------------------------------------------------
    def open(
        self,
        *,
        problem: Mapping[str, Any],
        settings: Mapping[str, Any],
        plan: Any,
        seeds: Mapping[str, Any],
        extra: Mapping[str, Any] | None = None,
        resume: bool = True,
    ) -> bool:
        """Create the run directory, or check that an existing one holds the same sweep.

        Returns True when an existing run is resumed. Refuses (DataError) a directory that holds
        another kind of run, a different sweep, or (with ``resume=False``) any finished plant.
        """
        new = {"problem": dict(problem), "plan": plan.describe(), "settings": dict(settings), "seeds": dict(seeds)}
        # Lock first: a sweep starting at the same moment must be refused for what it is, not for
        # the half-written directory of the other.
        self.lock()
        if (self.run_dir / MANIFEST).is_file():
            old = read_manifest(self.run_dir, kind="dataset")
            old_part = {key: old.get(key, {}) for key in COMPARED}
            # Where a table plan was read from does not matter, its content (fingerprint) does.
            old_part["plan"] = {k: v for k, v in dict(old_part["plan"]).items() if k != "source"}
            compared = {**new, "plan": {k: v for k, v in new["plan"].items() if k != "source"}}
            # Likewise an FMU is identified by its checksum: a moved checkout is the same sweep.
            # And how experiments run (their timeout, a child process or not) is not what they compute.
            for part in (old_part, compared):
                if "fmu_sha256" in part["problem"]:
                    part["problem"] = {k: v for k, v in dict(part["problem"]).items() if k != "fmu"}
                if isinstance(part["problem"].get("spec"), Mapping):
                    part["problem"] = {**part["problem"], "spec": identity(part["problem"]["spec"])}
            # Datasets of calib versions that did not record the optimiser's defaults are
            # compared on the options they name, as those versions did.
            if "optimizer_settings" not in old_part["settings"]:
                compared["settings"] = {k: v for k, v in compared["settings"].items() if k != "optimizer_settings"}
            diff = describe_difference(old_part, json.loads(json.dumps(compared, default=str)))
            if diff:
                raise DataError(
                    f"{self.run_dir} holds a different sweep, refusing to mix them: {diff}; "
                    "use another --out directory or the original settings"
                )
            if not resume and self.finished():
                raise DataError(f"{self.run_dir} already holds finished plants and resume is off; use another --out directory")
            self.ensure_writable()
            return True
        if self.run_dir.exists() and any(p.name != LOCK for p in self.run_dir.iterdir()):
            raise DataError(f"{self.run_dir} exists, is not empty and holds no dataset manifest; use another --out directory")
        self.ensure_writable()
        tmp = self._tmp_path(self.run_dir, PLAN)
        plan.to_frame().to_parquet(tmp, index=False)
        os.replace(tmp, self.run_dir / PLAN)
        write_manifest(self.run_dir, "dataset", settings=settings, seeds=seeds, problem=problem,
                       extra={"plan": plan.describe(), **dict(extra or {})})
        return False

    def lock(self) -> None:
        """Hold the run directory for this process; a second sweep into it is refused."""
        if getattr(self, "_lock", None) is None:
            self._lock = DirLock(self.run_dir, self.what).acquire()

    def unlock(self) -> None:
        if getattr(self, "_lock", None) is not None:
            self._lock.release()
            self._lock = None

    def ensure_writable(self) -> None:
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(dir=self.parts, prefix=".probe-", suffix=".tmp")
            os.write(fd, b"calib")
            os.fsync(fd)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise DataError(f"run directory {self.run_dir} is not writable: {exc.strerror or exc}") from None
        for stale in self.parts.glob(".*.tmp"):  # left by a kill during a write; never a part
            stale.unlink(missing_ok=True)

    def progress_dir(self) -> Path:
        """Where workers report experiments done by plants in flight; emptied for each session."""
        live = self.run_dir / ".progress"
        live.mkdir(exist_ok=True)
        for stale in live.iterdir():
            stale.unlink(missing_ok=True)
        return live

    def check_space(self, needed_bytes: int) -> None:
        """Refuse to start when the disk clearly cannot hold the remaining parts."""
        free = shutil.disk_usage(self.run_dir).free
        if free < needed_bytes:
            raise DataError(
                f"not enough free space in {self.run_dir}: about {needed_bytes / 1e6:.1f} MB needed "
                f"for the remaining plants, {free / 1e6:.1f} MB free"
            )

    # --- journal ------------------------------------------------------------------------------
    def entries(self) -> list[dict[str, Any]]:
        """Journal entries; a torn line (a kill during an append) does not count."""
        if not self.journal.is_file():
            return []
        out = []
        for line in self.journal.read_text().splitlines():
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                # Only a kill during an append tears a line; that plant is simply not finished.
                continue
        return out

    def finished(self) -> dict[int, dict[str, Any]]:
        """Journal entries of plants whose part file exists, by plant id (the last entry wins)."""
        out = {}
        for entry in self.entries():
            if entry.get("event") == "plant" and (self.parts / part_name(entry["instance"])).is_file():
                out[int(entry["instance"])] = entry
        return out

    def finished_pass(self, kind: str) -> dict[int, dict[str, Any]]:
        """Journal entries of plants whose part of pass ``kind`` ('transfer', 'refine') exists, by plant id."""
        return {int(e["instance"]): e for e in self.entries()
                if e.get("event") == kind and (self.parts / pass_name(kind, e["instance"])).is_file()}

    def append(self, entry: Mapping[str, Any]) -> None:
        line = json.dumps(dict(entry), sort_keys=True, default=str)
        with open(self.journal, "a+b") as fh:
            fh.seek(0, os.SEEK_END)
            if fh.tell() > 0:
                fh.seek(-1, os.SEEK_END)
                if fh.read(1) != b"\n":  # a torn line from a kill: start a fresh line
                    fh.write(b"\n")
            fh.write(line.encode() + b"\n")
            fh.flush()
            os.fsync(fh.fileno())

    # --- parts --------------------------------------------------------------------------------
    def _tmp_path(self, directory: Path, name: str) -> str:
        return temp_file(directory, name)

    def write_part(self, instance: int, frame: Any, name: str | None = None) -> Path:
        """Write one plant's rows atomically; on failure no part (and no temp file) is left."""
        target = self.parts / (name or part_name(instance))
        tmp = None
        try:
            tmp = self._tmp_path(self.parts, target.name)
            frame.to_parquet(tmp, index=False)
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except OSError as exc:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
            raise DataError(
                f"cannot write the part of plant {instance} in {self.parts}: {exc.strerror or exc}; "
                "finished plants are saved: fix the disk and run the same command again"
            ) from None
        return target

    def read_plan(self):
        import pandas as pd

        return pd.read_parquet(self.run_dir / PLAN)

    def record_plant(self, result: Any, attempts: int) -> None:
        self.write_part(result.instance, result.rows)
        self.append(
            {
                "event": "plant",
                "instance": int(result.instance),
                "status": result.status,
                "reason": result.reason,
                "rows": int(len(result.rows)),
                "evaluations": int(result.evaluations),
                "replayed": int(getattr(result, "replayed", 0)),
                "failed_evaluations": int(result.failed_evaluations),
                "failure_reasons": result.failure_reasons,
                "seconds": round(float(result.seconds), 4),
                "cpu_seconds": round(float(result.cpu_seconds), 4),
                "worker": result.worker,
                "attempts": int(attempts),
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            }
        )

    def record_pass(self, kind: str, instance: int, rows: Any, *, failed: int, seconds: float) -> None:
        self.write_part(instance, rows, pass_name(kind, instance))
        self.append({"event": kind, "instance": int(instance), "evaluations": int(len(rows)),
                     "failed_evaluations": int(failed), "seconds": round(float(seconds), 4),
                     "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
