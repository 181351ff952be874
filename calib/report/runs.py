"""Finding the run directories a report is built from, and reading their files tolerantly.

A report root may be one run directory or a directory holding several (a demo or benchmark run
with dataset/, model/, validation/ inside). Every directory with a ``manifest.json`` is a run.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa

from calib.errors import DataError
from calib.manifest import KINDS, MANIFEST, Manifest, read_manifest

ORDER = {kind: i for i, kind in enumerate(("demo", "benchmark", "dataset", "model", "calibration", "validation", "simulation"))}


@dataclass
class Run:
    """One run directory: where it is, what kind it is, its manifest, and problems reading it."""

    path: Path
    kind: str
    manifest: Manifest
    rel: str
    """Path relative to the report root, for display."""
    problems: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        """How the page names this run: its path below the root, or the root's own name."""
        return self.path.resolve().name if self.rel == "." else self.rel

    @property
    def problem(self) -> dict[str, Any]:
        return self.manifest.problem

    @property
    def settings(self) -> dict[str, Any]:
        return self.manifest.settings

    def file(self, name: str) -> Path | None:
        path = self.path / name
        return path if path.is_file() else None

    def parquet(self, name: str) -> pd.DataFrame | None:
        """Read a Parquet file of the run; a missing or unreadable file is noted, not raised."""
        path = self.file(name)
        if path is None:
            return None
        try:
            return pd.read_parquet(path)
        except (OSError, ValueError, pa.ArrowException) as exc:  # a corrupt or half-written file
            self.problems.append(f"{self.rel}/{name} could not be read: {type(exc).__name__}: {str(exc)[:200]}")
            return None

    def json(self, name: str) -> Any:
        path = self.file(name)
        if path is None:
            return None
        try:
            return json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            self.problems.append(f"{self.rel}/{name} is not valid JSON: {exc}")
            return None


def find_runs(root: str | os.PathLike) -> list[Run]:
    """Every run directory at or below ``root``, parents before children, in pipeline order."""
    root = Path(root)
    if not root.exists():
        raise DataError(f"run directory {root} does not exist")
    if not root.is_dir():
        raise DataError(f"{root} is not a directory; calib report takes a run directory")
    runs = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        if MANIFEST not in filenames:
            continue
        path = Path(dirpath)
        rel = "." if path == root else path.relative_to(root).as_posix()
        try:
            manifest = read_manifest(path)
        except DataError as exc:
            runs.append(Run(path, "unreadable", Manifest(), rel, [str(exc)]))
            continue
        kind = manifest.get("kind")
        if kind not in KINDS:
            runs.append(Run(path, "unknown", manifest, rel, [f"{rel}/{MANIFEST} has an unknown kind {kind!r}"]))
            continue
        runs.append(Run(path, kind, manifest, rel))
    if not runs:
        raise DataError(f"{root} holds no calib run: no {MANIFEST} in it or below it")
    runs.sort(key=lambda r: (r.rel.count("/") if r.rel != "." else -1, ORDER.get(r.kind, 99), r.rel))
    return runs


LINK_KEYS = ("model_dir", "dataset_dir", "dataset")
"""Manifest inputs naming the runs a run was made from (``dataset``: models of calib before 0.2)."""


def linked_runs(runs: list[Run]) -> list[Run]:
    """Runs named in the inputs of ``runs`` that live outside the report root and exist."""
    known = {r.path.resolve() for r in runs}
    found: list[Run] = []
    queue = list(runs)
    while queue:
        run = queue.pop(0)
        inputs = run.manifest.inputs
        for key in LINK_KEYS:
            target = inputs.get(key) or run.manifest.get(key)
            if not isinstance(target, str) or not target:
                continue
            path = Path(target)
            if not (path / MANIFEST).is_file() or path.resolve() in known:
                continue
            known.add(path.resolve())
            try:
                manifest = read_manifest(path)
            except DataError as exc:
                run.problems.append(f"{run.rel} names {key} {target}, which cannot be read: {exc}")
                continue
            if manifest.get("kind") not in KINDS:
                continue
            linked = Run(path, manifest["kind"], manifest, str(path))
            found.append(linked)
            queue.append(linked)
    return found
