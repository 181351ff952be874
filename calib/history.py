"""Run an optimiser against one plant of a family, and the table of every experiment it ran.

Every command (sweep, transfer, calibrate, validate, benchmark, demo) evaluates f(x; theta)
through :func:`drive`, which hands the family to the one evaluation driver
:func:`calib.optim.base.run`: one failure policy, failures stored with their reason and
penalised value, best-so-far over successes only.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from calib.optim.base import OptimResult, Optimizer, Outcome, run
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
