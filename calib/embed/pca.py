"""PCA embedding: the linear baseline that shows what the nonlinear decoder adds.

Principal components are fitted on the box-normalised points of the training instances, each
weighted by lambda^rank as in the autoencoder loss (lambda = 0 fits on the best point of each
instance only). Latent z in [0, 1]^n_z maps linearly onto [min, max] of the training scores of
each component; decoded points are clipped to the box.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np

from calib.embed.autoencoder import rank_weights
from calib.embed.base import Embedding
from calib.embed.data import point_set, split_instances
from calib.settings import check_float, check_int, settings_dict, settings_from_mapping
from calib.errors import ConfigError, DataError
from calib.space import Space


@dataclass(frozen=True)
class PCASettings:
    """How a PCA embedding is fitted."""

    latent_dim: int = 3
    """Number of principal components n_z."""
    lam: float = 0.9
    """Weight base lambda in [0, 1]: a point of rank r weighs lambda^r."""
    min_weight: float = 1e-4
    """Points whose weight lambda^rank is below this are left out (also of the score range)."""
    val_fraction: float = 0.2
    """Share of the instances held out (same split as an autoencoder with the same seed)."""
    seed: int = 0
    """Seed of the instance split."""

    def __post_init__(self) -> None:
        check_int("latent_dim", self.latent_dim, 1)
        check_float("lam", self.lam, 0.0, 1.0)
        check_float("min_weight", self.min_weight, 0.0, 1.0)
        check_float("val_fraction", self.val_fraction, 0.0, 0.9)
        check_int("seed", self.seed, 0)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> "PCASettings":
        return settings_from_mapping(cls, values)

    def to_dict(self) -> dict[str, Any]:
        return settings_dict(self)

    def replace(self, **changes: Any) -> "PCASettings":
        return settings_from_mapping(type(self), {**dataclasses.asdict(self), **changes})


class PCAEmbedding(Embedding):
    """Weighted PCA of the top-ranked points, scaled so that z in [0, 1] spans the data."""

    kind: ClassVar[str] = "pca"

    def __init__(self, settings: PCASettings | None = None):
        self.settings = settings if settings is not None else PCASettings()

    def fit(self, frame, x_space: Space, callback: Any = None) -> "PCAEmbedding":
        s = self.settings
        if not isinstance(x_space, Space):
            raise ConfigError(f"x_space must be a calib.space.Space, got {type(x_space).__name__}")
        if s.latent_dim > x_space.dim:
            raise ConfigError(f"latent_dim {s.latent_dim} exceeds the number of x variables {x_space.dim}")
        points = point_set(frame, x_space)
        train_ids, val_ids = split_instances(points.instances, s.val_fraction, s.seed)
        train = points.subset(train_ids)
        w = rank_weights(train.rank, s.lam)
        keep = (w >= s.min_weight) & (w > 0)
        U, w = train.U[keep], w[keep]
        if len(U) < 2:
            raise DataError(f"PCA needs at least 2 weighted training points, got {len(U)}")
        w = w / w.sum()
        mean = w @ U
        C = (U - mean).T @ ((U - mean) * w[:, None])
        eigval, eigvec = np.linalg.eigh(C)
        order = np.argsort(eigval)[::-1]
        eigval, eigvec = np.clip(eigval[order], 0.0, None), eigvec[:, order]
        # A deterministic sign: the largest-magnitude loading of each component is positive.
        signs = np.sign(eigvec[np.argmax(np.abs(eigvec), axis=0), np.arange(eigvec.shape[1])])
        eigvec = eigvec * np.where(signs == 0, 1.0, signs)
        V = eigvec[:, : s.latent_dim]
        scores = (U - mean) @ V
        lo, hi = scores.min(axis=0), scores.max(axis=0)
        hi = np.where(hi > lo, hi, lo + 1.0)
        self.x_space_ = x_space
        self.mean_ = mean
        self.components_ = V
        self.score_min_ = lo
        self.score_max_ = hi
        total = eigval.sum()
        self.explained_variance_ = eigval[: s.latent_dim]
        self.explained_variance_ratio_ = eigval[: s.latent_dim] / total if total > 0 else np.zeros(s.latent_dim)
        self.train_instances_ = train_ids
        self.val_instances_ = val_ids
        return self

    def _decode_unit(self, Z: np.ndarray) -> np.ndarray:
        scores = self.score_min_ + Z * (self.score_max_ - self.score_min_)
        return self.mean_ + scores @ self.components_.T

    def _encode_unit(self, U: np.ndarray) -> np.ndarray:
        scores = (U - self.mean_) @ self.components_
        return (scores - self.score_min_) / (self.score_max_ - self.score_min_)

    def normalised_decoder_matrix(self) -> np.ndarray:
        """Components in box coordinates, unit-length columns, shape (n_x, n_z)."""
        self._check_fitted()
        return self.components_.copy()

    def _state(self, directory: Path) -> dict[str, Any]:
        return {
            "arrays": {
                "mean": self.mean_.tolist(),
                "components": self.components_.tolist(),
                "score_min": self.score_min_.tolist(),
                "score_max": self.score_max_.tolist(),
                "explained_variance": self.explained_variance_.tolist(),
                "explained_variance_ratio": self.explained_variance_ratio_.tolist(),
            },
            "fit": {
                "train_instances": self.train_instances_.tolist(),
                "val_instances": self.val_instances_.tolist(),
            },
        }

    @classmethod
    def _from_state(cls, meta: Mapping[str, Any], directory: Path) -> "PCAEmbedding":
        settings = PCASettings.from_dict(meta["settings"])
        space = Space.from_dicts(meta["x_space"])
        a = {k: np.asarray(v, dtype=float) for k, v in meta["arrays"].items()}
        n_x, n_z = space.dim, settings.latent_dim
        shapes = {"mean": (n_x,), "components": (n_x, n_z), "score_min": (n_z,), "score_max": (n_z,),
                  "explained_variance": (n_z,), "explained_variance_ratio": (n_z,)}
        for name, shape in shapes.items():
            if name not in a or a[name].shape != shape or not np.all(np.isfinite(a[name])):
                got = a[name].shape if name in a else None
                raise DataError(f"model.json array {name!r} has shape {got}, expected {shape} finite values")
        emb = cls(settings)
        emb.x_space_ = space
        emb.mean_, emb.components_ = a["mean"], a["components"]
        emb.score_min_, emb.score_max_ = a["score_min"], a["score_max"]
        emb.explained_variance_ = a["explained_variance"]
        emb.explained_variance_ratio_ = a["explained_variance_ratio"]
        fit = meta.get("fit", {})
        emb.train_instances_ = np.asarray(fit.get("train_instances", []), dtype=np.int64)
        emb.val_instances_ = np.asarray(fit.get("val_instances", []), dtype=np.int64)
        return emb
