"""Self-describing run directories: every run writes ``manifest.json`` beside its artefacts.

A manifest records what kind of run it was, the command line, the settings, the seeds, the
problem family, package versions, the machine and when it ran, so a report (or a resume) can be
built from the directory alone.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping

from calib.errors import DataError

MANIFEST = "manifest.json"
KINDS = ("dataset", "model", "calibration", "validation", "simulation", "benchmark", "demo", "session")
"""Run kinds; ``session``: an external ask/tell calibration session."""

_PACKAGES = ("calib", "numpy", "scipy", "pandas", "pyarrow", "torch", "casadi", "fmpy", "osqp", "control", "dask", "plotly")


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "hostname": platform.node(),
    }


def sha256_file(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, read in blocks (FMUs and weights can be large)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_mode() -> int:
    """The mode a new file gets under the user's umask (mkstemp's files are 0600 regardless)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def temp_file(directory: str | os.PathLike, name: str) -> str:
    """A new temporary file beside ``name`` in ``directory``, with the user's umask applied."""
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=".tmp")
    os.fchmod(fd, file_mode())
    os.close(fd)
    return tmp


class DirLock:
    """Holds a run directory for this process: a second command writing it is refused.

    An flock is released by the kernel when the process dies, so a killed run never leaves a
    stale lock behind. The lock file names the holder's pid.
    """

    NAME = ".lock"

    def __init__(self, directory: str | os.PathLike, what: str = "run"):
        self.directory, self.what, self._fd = Path(directory), what, None

    def acquire(self) -> "DirLock":
        import fcntl

        if self._fd is not None:
            return self
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.directory / self.NAME, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise DataError(f"run directory {self.directory} is not writable: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise DataError(f"another {self.what} (process {holder}) is writing {self.directory}; wait for it or "
                            "stop it first") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> "DirLock":
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write a file so that readers see either the old or the complete new content."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_file(path.parent, path.name)
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def files_sha256(folder: str | os.PathLike, exclude: tuple[str, ...] = ()) -> str:
    """Checksum of the names and contents of a folder's files (not its subfolders, hidden files
    or those named in ``exclude``)."""
    import hashlib

    h = hashlib.sha256()
    for path in sorted(Path(folder).iterdir()):
        if path.is_file() and path.name not in exclude and not path.name.startswith("."):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")


def _jsonable(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "to_dict"):
        return obj.to_dict()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


SCHEMA = 2
"""Version of the manifest layout. 1 (no ``schema`` key): calib 0.1, read as is (a model's
dataset was ``inputs.dataset``); 2: one key per fact. A newer schema is refused."""


class Manifest(dict):
    """A run's manifest: the JSON mapping, with one typed accessor per fact every run has.

    Kind-specific facts (a dataset's ``plan``, a validation's ``covers``) are keys of their own;
    :meth:`section` reads any of them as a mapping.
    """

    @property
    def kind(self) -> str:
        return str(self.get("kind"))

    @property
    def schema(self) -> int:
        return int(self.get("schema", 1))

    def section(self, key: str) -> dict[str, Any]:
        """A mapping-valued entry ({} when absent or not a mapping, as in a damaged file)."""
        value = self.get(key)
        return value if isinstance(value, dict) else {}

    @property
    def settings(self) -> dict[str, Any]:
        return self.section("settings")

    @property
    def seeds(self) -> dict[str, Any]:
        return self.section("seeds")

    @property
    def problem(self) -> dict[str, Any]:
        return self.section("problem")

    @property
    def inputs(self) -> dict[str, Any]:
        return self.section("inputs")

    @property
    def spec(self) -> dict[str, Any]:
        """The family spec the run was made with ({} when it records none)."""
        spec = self.problem.get("spec")
        return dict(spec) if isinstance(spec, dict) else {}

    def space(self, which: str) -> Any:
        """The run's ``theta`` or ``x`` space as a :class:`calib.space.Space` (None if not recorded)."""
        from calib.space import Space

        dicts = self.problem.get(f"{which}_space")
        return Space.from_dicts(dicts) if isinstance(dicts, list) and dicts else None

    @property
    def dataset_dir(self) -> str | None:
        """The dataset a run was made from (``inputs.dataset`` in models of schema 1)."""
        return self.inputs.get("dataset_dir") or self.inputs.get("dataset")

    @property
    def model_dir(self) -> str | None:
        return self.inputs.get("model_dir")


def write_manifest(
    run_dir: str | os.PathLike,
    kind: str,
    *,
    settings: Mapping[str, Any],
    seeds: Mapping[str, Any] | None = None,
    problem: Mapping[str, Any] | None = None,
    inputs: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``run_dir/manifest.json`` and return it."""
    if kind not in KINDS:
        raise ValueError(f"unknown run kind {kind!r}")
    manifest = {
        "kind": kind,
        "schema": SCHEMA,
        "command": sys.argv,
        "settings": dict(settings),
        "seeds": dict(seeds or {}),
        "problem": dict(problem or {}),
        "inputs": dict(inputs or {}),
        "versions": versions(),
        "machine": machine(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **dict(extra or {}),
    }
    write_json(Path(run_dir) / MANIFEST, manifest)
    return manifest


def read_manifest(run_dir: str | os.PathLike, kind: str | None = None) -> Manifest:
    """Read a run directory's manifest, checking its kind (when one is expected) and its schema."""
    path = Path(run_dir) / MANIFEST
    if not path.is_file():
        raise DataError(f"{run_dir} is not a calib run directory: {MANIFEST} is missing")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(manifest, dict):
        raise DataError(f"{path} is not a calib manifest (a JSON object)")
    manifest = Manifest(manifest)
    if kind is not None and manifest.kind != kind:
        raise DataError(f"{run_dir} holds a {manifest.get('kind')!r} run, expected a {kind!r} run")
    if manifest.schema > SCHEMA:
        raise DataError(f"{path} has manifest schema {manifest.schema}, written by a newer calib; this calib reads "
                        f"schemas up to {SCHEMA}: upgrade calib to use it")
    return manifest
