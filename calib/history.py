"""Run an optimiser against one plant of a family, and the table of every experiment it ran.

Every command (sweep, transfer, calibrate, validate, benchmark, demo) evaluates f(x; theta)
through :func:`drive`, which hands the family to the one evaluation driver
:func:`calib.optim.base.run`: one failure policy, failures stored with their reason and
penalised value, best-so-far over successes only.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from calib.errors import ReplayMismatch
from calib.optim.base import AskTellOptimizer, OptimResult, Optimizer, Outcome, run
from calib.problems.base import Family


def drive(
    optimizer: Optimizer,
    family: Family,
    theta: np.ndarray,
    budget: int,
    *,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    replay: Sequence[tuple[np.ndarray, Outcome]] = (),
    record: Callable[[np.ndarray, Outcome], None] | None = None,
) -> OptimResult:
    """Minimise f(x; theta) with ``optimizer`` for ``budget`` experiments of seed ``seed``
    (``replay``, ``record``: resuming an interrupted run, see :func:`calib.optim.base.run`).

    A vectorised family's formula evaluates whole populations at once (for optimisers that
    propose them); a closed-loop family runs one experiment per point.
    """
    theta = np.asarray(theta, dtype=float)
    space = family.x_space
    batch = (lambda X: family.values(space.clip(X), theta)) if family.vectorised else None
    return run(optimizer, lambda x: family.evaluate(space.clip(x), theta, seed), budget, batch=batch,
               failure_value=family.failure_value, progress=progress, replay=replay, record=record)


def frame(result: OptimResult, x_names: Sequence[str], method: str = "") -> pd.DataFrame:
    """One row per experiment: ``eval``, ``method``, ``stage`` (staged Meta-GLIS), ``z.*`` (latent searches), ``x.*``, ``f`` (the
    penalised value the optimiser was told), ``ok``, ``reason``, ``best_so_far`` (successes only),
    ``seconds``, ``attempts`` and the family's scalar ``info.*``."""
    n = len(result.F)
    data: dict[str, Any] = {"eval": np.arange(n), "method": method}
    extra_keys = sorted({k for row in result.extra.values() for k in row})
    if "stage" in extra_keys:  # the staged Meta-GLIS (calib.staged): 1 stored, 2 latent, 3 local
        data["stage"] = [int(result.extra.get(i, {}).get("stage", 0)) for i in range(n)]
    for key in (k for k in extra_keys if k.startswith("z.")):
        data[key] = [result.extra.get(i, {}).get(key, np.nan) for i in range(n)]
    for j, name in enumerate(x_names):
        data[f"x.{name}"] = result.X[:, j] if n else np.zeros(0)
    data.update(f=result.F, ok=result.ok, reason=result.reasons, best_so_far=result.best_so_far,
                seconds=result.eval_seconds,
                attempts=[result.extra.get(i, {}).get("attempts", 1) for i in range(n)])
    for key in (k for k in extra_keys if k.startswith("info.")):
        data[key] = [result.extra.get(i, {}).get(key) for i in range(n)]
    return pd.DataFrame(data)


def best_row(history: pd.DataFrame) -> pd.Series:
    """The successful experiment with the lowest value (ties: the earliest); the lowest of all if
    none succeeded."""
    ok = history[history["ok"].astype(bool)]
    return (ok if len(ok) else history).sort_values("f", kind="stable").iloc[0]


def outcome_entry(x: np.ndarray, outcome: Outcome) -> dict[str, Any]:
    """One experiment as a JSON-ready record (floats round-trip exactly through JSON)."""
    info = {k: v.item() if isinstance(v, np.generic) else v for k, v in outcome.info.items()}
    return {"x": np.asarray(x, dtype=float).tolist(), "value": float(outcome.value), "ok": bool(outcome.ok),
            "reason": outcome.reason, "info": info, "seconds": float(outcome.seconds), "attempts": int(outcome.attempts)}


def entry_outcome(entry: Mapping[str, Any]) -> tuple[np.ndarray, Outcome]:
    """(x, outcome) of a record written by :func:`outcome_entry`."""
    return (np.asarray(entry["x"], dtype=float),
            Outcome(float(entry["value"]), bool(entry["ok"]), str(entry["reason"]), dict(entry["info"]),
                    float(entry["seconds"]), int(entry["attempts"])))


class ExperimentLog:
    """The experiments of one search in flight (a plant of a sweep, a method on a validation
    plant), one JSON line each, so that a killed run loses at most the experiment it was running:
    the same command replays the log through :func:`drive` and goes on.

    Lines are flushed to the operating system, not fsynced: a killed process, an interrupt or a
    dead worker keeps them; after a machine crash the log's valid prefix is kept. The first line
    is the search's ``key`` (everything its experiments depend on: plant, seeds, settings); a log
    under another key, or one the search does not reproduce (:meth:`drive`), is discarded, never
    replayed. Writing is best effort, as the live progress files are: a worker that cannot reach
    the run directory runs without a log.
    """

    def __init__(self, path: str | os.PathLike | None, key: Mapping[str, Any] | None = None):
        self.path = Path(path) if path else None
        self.key = json.loads(json.dumps(dict(key or {}), sort_keys=True, default=str))
        self._entries: list[dict[str, Any]] = []
        if self.path is None or not self.path.is_file():
            return
        lines, good = self._read(self.path)
        if not lines or lines[0] != {"log": self.key}:
            good, lines = 0, []  # another search's log (or none yet): start afresh
        self._entries = lines[1:]
        if good != self.path.stat().st_size:
            self._truncate(good)

    @staticmethod
    def _read(path: Path) -> tuple[list[dict[str, Any]], int]:
        """The log's valid lines and their length in bytes."""
        good, lines = 0, []
        with open(path, "rb") as fh:
            for line in fh:
                try:
                    if not line.endswith(b"\n"):
                        raise ValueError("torn")
                    lines.append(json.loads(line))
                except ValueError:
                    break  # a torn or corrupt line: the log is its prefix before it
                good += len(line)
        return lines, good

    @classmethod
    def peek(cls, path: str | os.PathLike) -> list[dict[str, Any]]:
        """The experiments a log holds, read without touching it (for ``calib dataset info``)."""
        try:
            lines, _ = cls._read(Path(path))
        except OSError:
            return []
        return lines[1:] if lines and set(lines[0]) == {"log"} else []

    def __len__(self) -> int:
        """Experiments the log holds from an earlier run (after :meth:`drive`: those it replayed)."""
        return len(self._entries)

    @property
    def replayed_seconds(self) -> float:
        """What the experiments :meth:`drive` replayed took when they ran."""
        return float(sum(e["seconds"] for e in self._entries))

    def _truncate(self, size: int) -> None:
        try:
            with open(self.path, "r+b") as fh:
                fh.truncate(size)
        except OSError:
            self.path = None

    def replay(self) -> list[tuple[np.ndarray, Outcome]]:
        return [entry_outcome(e) for e in self._entries]

    def record(self, x: np.ndarray, outcome: Outcome) -> None:
        if self.path is None:
            return
        line = json.dumps(outcome_entry(x, outcome), sort_keys=True).encode() + b"\n"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "ab") as fh:
                if fh.tell() == 0:
                    fh.write(json.dumps({"log": self.key}, sort_keys=True).encode() + b"\n")
                fh.write(line)
        except OSError:
            self.path = None  # unreachable from this worker: the run goes on without a log

    def drive(self, build: Callable[[], Optimizer], family: Family, theta: np.ndarray, budget: int, *,
              seed: int = 0, progress: Callable[[int], None] | None = None) -> OptimResult:
        """:func:`drive` with the optimiser ``build()`` returns, resumed from and recorded in this
        log. A driven optimiser (DE, Nelder-Mead) replays as an ask/tell one does: seeded, its
        library loop asks the same points again. Only on a vectorised formula, whose populations
        cost less than their record, does it run from the start, unrecorded."""
        optimizer = build()
        if self.path is None or (family.vectorised and not isinstance(optimizer, AskTellOptimizer)):
            return drive(optimizer, family, theta, budget, seed=seed, progress=progress)
        if self._entries:
            try:
                return drive(optimizer, family, theta, budget, seed=seed, progress=progress, replay=self.replay(),
                             record=self.record)
            except ReplayMismatch:
                # The key matches but the search asks other points (another calib version, say):
                # the log is stale. Start the search afresh.
                optimizer, self._entries = build(), []
                self._truncate(0)
        return drive(optimizer, family, theta, budget, seed=seed, progress=progress, record=self.record)

    def discard(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)
