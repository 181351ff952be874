"""Meta-GLIS: GLIS over the latent box [0, 1]^n_z through a decoder, for one new plant.

Meta-GLIS is itself an ask/tell optimiser over x: ``ask()`` asks the inner GLIS for a latent
point z and returns x = D(z); ``tell(x, f)`` tells GLIS the value at that z. Any other
embedding with ``decode`` (the linear decoders, PCA) plugs in the same way.
"""

from __future__ import annotations

import warnings
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from calib.errors import ConfigError
from calib.history import best_row, drive, frame
from calib.optim.base import AskTellOptimizer
from calib.manifest import write_json, write_manifest
from calib.problems.base import Family
from calib.space import Space
from calib.stored import StoredOptima


@dataclass(frozen=True)
class MetaGLISSettings:
    """Settings of a Meta-GLIS calibration."""

    budget: int = 30
    """Number of experiments (evaluations of f) on the new plant."""
    n_initial: int = 6
    """Initial latent points (the paper uses 6)."""
    initial: str = "data"
    """Where the initial latent points come from: 'lhs' a maximin Latin hypercube of [0, 1]^n_z
    (the paper); 'data' the encodings of representative training optima (k-means medoids of each
    training plant's best point; needs the meta-dataset); 'nearest' the encodings of the best
    points of the training plants nearest in theta (needs the dataset and the plant's theta)."""
    delta: float = 0.5
    """IDW exploration weight of GLIS (REFERENCE.md: 0.5 for the MPC, 0.1 for Rosenbrock)."""
    rbf_epsilon: float = 0.5
    """RBF shape parameter in scaled units."""
    transform: str = "log"
    """Values the GLIS surrogate interpolates: 'log' (log(f - min f + tau), see
    ``GLISSettings.transform``) or 'none' (f itself, as in the paper)."""
    log_offset: float = 0.1
    """tau of the 'log' transform as a fraction of (median f - min f)."""
    seed: int = 0
    """Seed of the initial design and the acquisition search."""

    def __post_init__(self) -> None:
        if self.budget < 1:
            raise ConfigError(f"budget must be >= 1, got {self.budget}")
        if not 1 <= self.n_initial <= self.budget:
            raise ConfigError(f"n_initial must lie in [1, budget={self.budget}], got {self.n_initial}")
        if self.initial not in INITIAL_DESIGNS:
            raise ConfigError(f"initial must be one of {list(INITIAL_DESIGNS)}, got {self.initial!r}")


INITIAL_DESIGNS = ("lhs", "data", "nearest")


def latent_design(embedding: Any, stored: StoredOptima, n: int, how: str, seed: int,
                  theta: np.ndarray | None = None) -> np.ndarray | None:
    """The initial latent points of Meta-GLIS (None for the Latin hypercube).

    The training optima are where the decoder is accurate and where good controllers were
    found, so they make a better start than a design spread over the whole latent box, most of
    which decodes to points no training plant liked. 'data' needs no theta: k-means over the
    encoded best point of every training plant, each cluster represented by its medoid (a real
    encoded optimum), the largest cluster first. 'nearest' takes the n training plants nearest
    to ``theta``. Points are distinct; GLIS fills any shortfall from its Latin hypercube.
    """
    if how == "lhs":
        return None
    if stored.plants == 0:
        raise ConfigError(f"initial design {how!r} needs the training meta-dataset (the model names none; pass it)")
    if how == "nearest" and (theta is None or stored.theta_space is None):
        raise ConfigError("initial design 'nearest' needs the plant's theta and the training plants' thetas")
    Z = np.clip(np.asarray(embedding.encode(stored.best_x[0]), dtype=float), 0.0, 1.0)
    if how == "nearest":
        Z = Z[stored.plant_order(theta)]
    else:
        Z = _medoids(Z, n, seed)
    _, first = np.unique(np.round(Z, 12), axis=0, return_index=True)
    return Z[np.sort(first)][:n]


def _medoids(Z: np.ndarray, k: int, seed: int) -> np.ndarray:
    from scipy.cluster.vq import kmeans2

    if len(Z) <= k:
        return Z
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty cluster only means fewer representatives
        centres, labels = kmeans2(Z, k, seed=np.random.default_rng(seed), minit="++")
    sizes = np.bincount(labels, minlength=k)
    out = []
    for j in np.argsort(-sizes, kind="stable"):
        members = Z[labels == j]
        if len(members):
            out.append(members[np.argmin(((members - centres[j]) ** 2).sum(axis=1))])
    return np.asarray(out)


class MetaGLIS(AskTellOptimizer):
    """Ask/tell GLIS in the latent space of ``embedding``, returning decoded points x.

    Its history is over x (the points the plant ran), each row with the latent point ``z.*``
    behind it; the inner GLIS keeps its own history over z.
    """

    name = "meta-glis"

    def __init__(self, embedding: Any, settings: MetaGLISSettings = MetaGLISSettings(), z0: np.ndarray | None = None,
                 **glis_options: Any):
        """``z0``: the first latent points to evaluate (see :func:`latent_design`); GLIS completes
        the initial design to ``settings.n_initial`` points with its Latin hypercube."""
        from calib.optim import make_optimizer

        space = embedding.x_space
        super().__init__(space.lower, space.upper, seed=settings.seed)
        self.embedding = embedding
        self.settings = settings
        nz = int(embedding.latent_dim)
        self._glis = make_optimizer(
            "glis",
            np.zeros(nz),
            np.ones(nz),
            seed=settings.seed,
            x0=None if z0 is None else np.asarray(z0, dtype=float)[: settings.n_initial],
            n_initial=settings.n_initial,
            delta=settings.delta,
            eps=settings.rbf_epsilon,
            transform=settings.transform,
            log_offset=settings.log_offset,
            **glis_options,
        )
        self._pending: deque[np.ndarray] = deque()

    def set_failure_value(self, value: float) -> None:
        super().set_failure_value(value)
        self._glis.set_failure_value(value)

    def ask(self) -> np.ndarray:
        z = np.asarray(self._glis.ask(), dtype=float)
        self._pending.append(z)
        return np.asarray(self.embedding.decode(z[None, :]), dtype=float)[0]

    def tell(self, x: np.ndarray, value: Any) -> None:
        if not self._pending:
            raise ConfigError("tell() called without a matching ask()")
        z = self._pending.popleft()
        self.history.add(x, value, columns={f"z.{i}": float(v) for i, v in enumerate(z)})
        self._glis.tell(z, value)


@dataclass(frozen=True)
class CalibrationResult:
    """History of a calibration and its best point."""

    history: pd.DataFrame
    best_x: np.ndarray
    best_f: float
    best_z: np.ndarray | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "best_x": self.best_x.tolist(),
            "best_f": self.best_f,
            "best_z": None if self.best_z is None else self.best_z.tolist(),
            "evaluations": int(len(self.history)),
            "failures": int((~self.history["ok"]).sum()),
        }


def training_theta_space(embedding: Any) -> Space | None:
    """The theta box of the dataset the embedding was trained on, when recorded."""
    space = getattr(embedding, "theta_space", None)
    if isinstance(space, Space):
        return space
    if isinstance(space, list):
        return Space.from_dicts(space)
    return None


def warn_if_outside(embedding: Any, theta: np.ndarray) -> str | None:
    """Warn (and return the message) when theta lies outside the training distribution."""
    space = training_theta_space(embedding)
    if space is None or theta is None or len(theta) != space.dim:
        return None
    theta = np.asarray(theta, dtype=float)
    outside = [
        f"{v.name}={t:g} not in [{v.lower:g}, {v.upper:g}]"
        for v, t in zip(space.variables, theta)
        if not v.lower <= t <= v.upper
    ]
    if not outside:
        return None
    message = "theta lies outside the training distribution: " + "; ".join(outside)
    warnings.warn(message, stacklevel=2)
    return message


def calibrate(
    family: Family,
    theta: np.ndarray,
    embedding: Any,
    settings: MetaGLISSettings = MetaGLISSettings(),
    *,
    experiment_seed: int = 0,
    method: str = "meta-glis",
    stored: StoredOptima | None = None,
) -> CalibrationResult:
    """Run Meta-GLIS on plant ``theta`` of ``family`` and return the full history.

    ``stored``: the training optima, needed by the 'data' and 'nearest' initial designs.
    """
    theta = family.theta_space.check(theta, "theta")
    if int(embedding.latent_dim) < 1:
        raise ConfigError("the embedding has no latent dimensions")
    names = list(getattr(embedding, "x_space", family.x_space).names)
    if names != family.x_space.names:
        raise ConfigError(
            f"the model was trained on variables {names[:4]}... but the problem has {family.x_space.names[:4]}..."
        )
    warn_if_outside(embedding, theta)
    if stored is None:
        stored = StoredOptima.empty(family.theta_space.dim, family.x_space.dim)
    z0 = latent_design(embedding, stored, settings.n_initial, settings.initial, settings.seed, theta)
    result = drive(MetaGLIS(embedding, settings, z0=z0), family, theta, settings.budget, seed=experiment_seed)
    history = frame(result, family.x_space.names, method)
    best = best_row(history)
    zcols = [c for c in history.columns if c.startswith("z.")]
    return CalibrationResult(
        history=history,
        best_x=best[[f"x.{n}" for n in family.x_space.names]].to_numpy(dtype=float),
        best_f=float(best["f"]),
        best_z=best[zcols].to_numpy(dtype=float) if zcols else None,
    )


def save_calibration(
    out_dir: str | Path,
    result: CalibrationResult,
    *,
    family: Family,
    theta: np.ndarray,
    settings: MetaGLISSettings,
    model_dir: str | Path,
    experiment_seed: int,
    warning: str | None = None,
) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result.history.to_parquet(out / "history.parquet", index=False)
    write_json(out / "result.json", {**result.to_dict(), "x_names": family.x_space.names})
    write_manifest(
        out,
        "calibration",
        settings=asdict(settings),
        seeds={"glis": settings.seed, "experiment": experiment_seed},
        problem=family.describe() if hasattr(family, "describe") else {"spec": family.spec},
        inputs={"model_dir": str(model_dir)},
        extra={"theta": np.asarray(theta).tolist(), "model_dir": str(model_dir), "warning": warning},
    )


def theta_from_options(family: Family, values: Mapping[str, float] | None, vector: list[float] | None) -> np.ndarray:
    """theta from ``name=value`` pairs (others at the box centre) or a full vector."""
    space = family.theta_space
    if vector:
        return space.check(np.asarray(vector, dtype=float), "theta")
    theta = (space.lower + space.upper) / 2
    for name, value in (values or {}).items():
        theta[space.index(name)] = float(value)
    return theta
