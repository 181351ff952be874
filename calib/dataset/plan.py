"""Sweep plans: which plants (theta rows) a meta-dataset sweep runs, and their seeds.

A plan is a table of plant ids and theta rows. It is drawn once, written into the run directory
and fingerprinted, so a resumed run checks it is continuing the same sweep. Per-plant seeds come
from the sweep seed and the plant id alone (``numpy.random.SeedSequence(seed, spawn_key=(id,))``),
so a plant's result does not depend on which worker ran it or in which order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from calib.errors import ConfigError, DataError
from calib.space import Space, fingerprint

PLAN_KINDS = ("random", "lhs", "grid", "table")


@dataclass(frozen=True)
class SweepPlan:
    """The plants of a sweep: ids and parameter vectors."""

    kind: str
    """How theta was chosen: random, lhs, grid or table."""
    instances: np.ndarray = field(repr=False)
    """Plant ids, shape (n,), unique non-negative integers."""
    theta: np.ndarray = field(repr=False)
    """Parameter vectors, shape (n, theta_space.dim)."""
    names: tuple[str, ...]
    """Theta variable names, in column order."""
    seed: int
    """Sweep seed the plan (and every plant seed) derives from."""
    source: str = ""
    """Table file the plan was read from, or the grid levels, for the manifest."""

    @property
    def n(self) -> int:
        return len(self.instances)

    def fingerprint(self) -> str:
        # repr of the float64 bytes: a plan is "the same" only if every theta is bit-identical.
        return fingerprint(
            {
                "names": list(self.names),
                "instances": self.instances.tolist(),
                "theta": self.theta.astype(np.float64).tobytes().hex(),
            }
        )

    def describe(self) -> dict[str, Any]:
        """What the manifest records about the plan (theta itself lives in plan.parquet)."""
        return {
            "kind": self.kind,
            "n": self.n,
            "seed": self.seed,
            "source": self.source,
            "fingerprint": self.fingerprint(),
        }

    def to_frame(self):
        import pandas as pd

        data = {"instance": self.instances.astype(np.int64)}
        for j, name in enumerate(self.names):
            data[f"theta.{name}"] = self.theta[:, j]
        return pd.DataFrame(data)


def plant_seeds(seed: int, plant: int) -> tuple[int, int]:
    """Two seeds of one plant (a sweep's optimiser and evaluation seeds; a validation plant's
    experiment seed is the first), functions of the run's seed and the plant id only, so a plant's
    result does not depend on which worker ran it or in which order."""
    state = np.random.SeedSequence(int(seed), spawn_key=(int(plant),)).generate_state(2, dtype=np.uint32)
    return int(state[0]), int(state[1])


def make_plan(
    family: Any,
    kind: str = "random",
    n: int | None = None,
    seed: int = 0,
    *,
    table: str | Path | None = None,
    levels: Mapping[str, int] | None = None,
) -> SweepPlan:
    """Choose the plants of a sweep.

    - ``random``: ``n`` draws from the family's p(theta) (``family.sample_theta``), seeded.
    - ``lhs``: a Latin hypercube of ``n`` points on the theta box (scipy.stats.qmc), seeded.
    - ``grid``: a full grid; ``levels`` maps variable names to level counts (unlisted variables
      sit at the box centre), or, without ``levels``, ``n`` must be L**dim for some integer L.
    - ``table``: the rows of a CSV or Parquet file with one column per theta variable (named
      ``A`` or ``theta.A``) and an optional ``instance`` column; ``n`` takes the first rows.
    """
    space: Space = family.theta_space
    if kind not in PLAN_KINDS:
        raise ConfigError(f"unknown plan {kind!r}; use one of {', '.join(PLAN_KINDS)}")
    if kind != "table" and table is not None:
        raise ConfigError(f"a plan file was given but the plan is {kind!r}; use --plan table")
    source = ""
    if kind in ("random", "lhs"):
        if n is None or n < 1:
            raise ConfigError(f"a {kind} plan needs the number of plants n >= 1, got {n}")
        seq = np.random.SeedSequence(int(seed), spawn_key=(2**31 - 1,))  # apart from plant seeds
        if kind == "random":
            theta = np.asarray(family.sample_theta(n, np.random.default_rng(seq)), dtype=float)
        else:
            theta = space.sample(n, np.random.default_rng(seq), method="lhs")
        instances = np.arange(n)
    elif kind == "grid":
        theta, source = _grid(space, n, levels)
        instances = np.arange(len(theta))
    else:
        if table is None:
            raise ConfigError("a table plan needs a plan file (CSV or Parquet of theta rows)")
        instances, theta = read_table(table, space)
        if n is not None:
            if n > len(theta):
                raise ConfigError(f"plan file {table} has {len(theta)} rows, fewer than the {n} plants asked for")
            instances, theta = instances[:n], theta[:n]
        source = str(Path(table).resolve())
    if theta.shape != (len(instances), space.dim):
        raise ConfigError(f"plan theta has shape {theta.shape}, expected ({len(instances)}, {space.dim})")
    return SweepPlan(kind, np.asarray(instances, dtype=np.int64), theta, tuple(space.names), int(seed), source)


def _grid(space: Space, n: int | None, levels: Mapping[str, int] | None) -> tuple[np.ndarray, str]:
    if levels:
        counts = []
        unknown = sorted(set(levels) - set(space.names))
        if unknown:
            raise ConfigError(f"grid levels name unknown theta variable(s) {unknown}; known: {space.names}")
        for name in space.names:
            count = int(levels.get(name, 1))
            if count < 1:
                raise ConfigError(f"grid levels for {name!r} must be >= 1, got {count}")
            counts.append(count)
    else:
        if n is None or n < 1:
            raise ConfigError("a grid plan needs grid levels or the number of plants n")
        per_axis = round(n ** (1.0 / space.dim))
        if per_axis**space.dim != n:
            lo = max(1, math.floor(n ** (1.0 / space.dim)))
            raise ConfigError(
                f"a grid over {space.dim} theta variables needs n = L**{space.dim} plants; {n} is not; "
                f"nearest are {lo**space.dim} and {(lo + 1) ** space.dim}, or give levels per variable in the TOML"
            )
        counts = [per_axis] * space.dim
    axes = [
        np.linspace(lo, hi, c) if c > 1 else np.array([(lo + hi) / 2])
        for lo, hi, c in zip(space.lower, space.upper, counts)
    ]
    mesh = np.meshgrid(*axes, indexing="ij")
    theta = np.stack([m.ravel() for m in mesh], axis=1)
    if n is not None and levels and n != len(theta):
        raise ConfigError(f"grid levels give {len(theta)} plants but n = {n} was asked for")
    return theta, "levels " + ",".join(f"{name}={c}" for name, c in zip(space.names, counts))


def read_table(path: str | Path, space: Space) -> tuple[np.ndarray, np.ndarray]:
    """Read explicit theta rows from a CSV or Parquet file."""
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"plan file {path} does not exist")
    try:
        frame = pd.read_parquet(path) if path.suffix.lower() in (".parquet", ".pq") else pd.read_csv(path)
    except Exception as exc:  # pandas raises many types for a malformed file
        raise DataError(f"cannot read plan file {path}: {exc}") from None
    columns = []
    for name in space.names:
        if f"theta.{name}" in frame.columns:
            columns.append(f"theta.{name}")
        elif name in frame.columns:
            columns.append(name)
        else:
            raise DataError(f"plan file {path} has no column {name!r} (or 'theta.{name}'); columns: {list(frame.columns)}")
    theta = frame[columns].to_numpy(dtype=float)
    if len(theta) == 0:
        raise DataError(f"plan file {path} has no rows")
    if not np.all(np.isfinite(theta)):
        bad = int(np.argmax(~np.all(np.isfinite(theta), axis=1)))
        raise DataError(f"plan file {path} row {bad} has a missing or non-finite theta value")
    outside = ~space.contains(theta)
    if outside.any():
        row = int(np.argmax(outside))
        raise DataError(
            f"plan file {path} row {row} lies outside the theta box: "
            + ", ".join(f"{n}={v:g}" for n, v in zip(space.names, theta[row]))
        )
    if "instance" in frame.columns:
        instances = frame["instance"].to_numpy()
        if not np.issubdtype(instances.dtype, np.integer) or (instances < 0).any():
            raise DataError(f"plan file {path}: column 'instance' must hold non-negative integers")
        if len(np.unique(instances)) != len(instances):
            raise DataError(f"plan file {path}: column 'instance' has duplicate plant ids")
    else:
        instances = np.arange(len(theta))
    return instances.astype(np.int64), theta
