"""The stored optima of a meta-dataset: each training plant's best points with its theta.

The simplest meta-learning (try the optima of the nearest training plants) and the data-driven
initial design of Meta-GLIS both start from here.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from calib.space import Space


class StoredOptima:
    """The best stored points of the training plants, with each plant's theta.

    ``best_x[r, i]`` is the point of rank r of training plant i (depth ranks per plant).
    """

    def __init__(self, thetas: np.ndarray, best_x: np.ndarray, theta_space: Space | None):
        self.thetas = np.asarray(thetas, dtype=float)
        self.best_x = np.asarray(best_x, dtype=float)
        if self.best_x.ndim == 2:
            self.best_x = self.best_x[None]
        self.theta_space = theta_space

    @classmethod
    def empty(cls, theta_dim: int, x_dim: int) -> "StoredOptima":
        return cls(np.zeros((0, theta_dim)), np.zeros((1, 0, x_dim)), None)

    @classmethod
    def from_dataset(cls, df: pd.DataFrame, theta_names: list[str], x_names: list[str], theta_space: Space | None,
                     depth: int = 20) -> "StoredOptima":
        ok = df[df["ok"]] if "ok" in df else df
        ranked = ok.sort_values(["instance", "f"], kind="stable")
        counts = ranked.groupby("instance").size()
        depth = int(min(depth, counts.min())) if len(counts) else 0
        top = ranked.groupby("instance", sort=True).head(depth)
        thetas = top.groupby("instance", sort=True).head(1)[[f"theta.{n}" for n in theta_names]].to_numpy(float)
        X = top[[f"x.{n}" for n in x_names]].to_numpy(float).reshape(len(thetas), depth, len(x_names))
        return cls(thetas, X.transpose(1, 0, 2), theta_space)

    def __len__(self) -> int:
        return int(self.best_x.shape[0] * self.best_x.shape[1])

    @property
    def plants(self) -> int:
        return int(self.best_x.shape[1])

    def plant_order(self, theta: np.ndarray | None) -> np.ndarray:
        """Training plants nearest to ``theta`` (normalised distance) first; stored order without it."""
        order = np.arange(self.plants)
        if theta is not None and self.theta_space is not None and len(self.thetas):
            d = np.linalg.norm(self.theta_space.to_unit(self.thetas) - self.theta_space.to_unit(theta), axis=1)
            order = np.argsort(d, kind="stable")
        return order

    def ordered_for(self, theta: np.ndarray | None) -> np.ndarray:
        """Every distinct stored point: the best of each plant first, nearest plant (normalised
        theta) first. A point stored by several plants (after a transfer pass, one plant's
        optimum is often the best point of others too) comes once, where it first appears."""
        points = self.best_x[:, self.plant_order(theta)].reshape(-1, self.best_x.shape[2])
        _, first = np.unique(points, axis=0, return_index=True)
        return points[np.sort(first)]

    def mean(self) -> np.ndarray:
        return self.best_x[0].mean(axis=0)


@lru_cache(maxsize=4)
def _load(dataset_dir: str, spec_key: str, version: tuple[int, int]) -> StoredOptima:
    from calib.dataset import load_dataset
    from calib.problems import cached_family

    family = cached_family(json.loads(spec_key))
    df = load_dataset(dataset_dir)
    return StoredOptima.from_dataset(df, family.theta_space.names, family.x_space.names, family.theta_space)


def load_stored(dataset_dir: str | Path, spec: dict) -> StoredOptima:
    """The stored optima of a ``calib dataset`` directory (cached per process until its journal
    changes: a plant or a transfer pass finished since)."""
    try:
        st = (Path(dataset_dir) / "journal.jsonl").stat()
        version = (st.st_mtime_ns, st.st_size)
    except OSError:
        version = (0, 0)
    return _load(str(dataset_dir), json.dumps(spec, sort_keys=True), version)
