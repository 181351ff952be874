"""What every latent embedding offers, and the model directory it is saved in.

An embedding maps the latent box [0, 1]^n_z onto points of the decision box X (``decode``) and
points of X back into the latent box (``encode``). Meta-GLIS only needs ``decode``; the latent views
(:mod:`calib.embed.view`) use ``encode`` and :func:`embedding_summary`.

A model directory holds ``model.json`` (kind, variable names and bounds, latent dimension,
settings, loss curve, small arrays) and, for torch models, ``weights.pt`` (a plain state_dict of
tensors, read back with ``torch.load(weights_only=True)`` and checked against the SHA-256 stored
in ``model.json``), plus the run manifest. Nothing is ever unpickled.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np

from calib.errors import ConfigError, DataError
from calib.space import Space

MODEL_JSON = "model.json"
FORMAT = "calib-embedding"
FORMAT_VERSION = 1


class Embedding:
    """Base of all embeddings: shape checks, the x box, saving and loading."""

    kind: ClassVar[str] = ""

    # --- interface ----------------------------------------------------------------------------
    @property
    def latent_dim(self) -> int:
        return int(self.settings.latent_dim)  # type: ignore[attr-defined]

    @property
    def x_space(self) -> Space:
        self._check_fitted()
        return self.x_space_  # type: ignore[attr-defined]

    def decode(self, Z: np.ndarray) -> np.ndarray:
        """Map latent points (k, n_z) (or one point (n_z,)) to points of the x box (k, n_x)."""
        self._check_fitted()
        Z = np.asarray(Z, dtype=float)
        single = Z.ndim == 1
        Z2 = np.atleast_2d(Z)
        if Z2.ndim != 2 or Z2.shape[1] != self.latent_dim:
            raise ConfigError(f"z has shape {Z.shape}, expected (k, {self.latent_dim}) or ({self.latent_dim},)")
        if not np.all(np.isfinite(Z2)):
            raise ConfigError("z contains NaN or infinite values")
        U = self._decode_unit(Z2)
        X = self.x_space.clip(self.x_space.from_unit(U))
        return X[0] if single else X

    def encode(self, X: np.ndarray) -> np.ndarray:
        """Map points of the x box (k, n_x) (or one point) to the latent box [0, 1]^n_z."""
        self._check_fitted()
        X = self.x_space.check(X)
        single = X.ndim == 1
        U = self.x_space.to_unit(np.atleast_2d(X))
        Z = np.clip(self._encode_unit(U), 0.0, 1.0)
        return Z[0] if single else Z

    def reconstruct(self, X: np.ndarray) -> np.ndarray:
        return self.decode(self.encode(X))

    # --- subclasses implement -----------------------------------------------------------------
    def _decode_unit(self, Z: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _encode_unit(self, U: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _state(self, directory: Path) -> dict[str, Any]:  # pragma: no cover - abstract
        """Write the learned arrays (files or JSON) and return what model.json must hold."""
        raise NotImplementedError

    @classmethod
    def _from_state(cls, meta: Mapping[str, Any], directory: Path) -> "Embedding":  # pragma: no cover
        raise NotImplementedError

    # --- shared -------------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "x_space_"):
            raise ConfigError(f"this {type(self).__name__} is not fitted yet: call fit() first")

    def describe(self) -> dict[str, Any]:
        """Kind, names, bounds, latent dimension and settings (what model.json starts with)."""
        self._check_fitted()
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "kind": self.kind,
            "latent_dim": self.latent_dim,
            "names": self.x_space.names,
            "lower": self.x_space.lower.tolist(),
            "upper": self.x_space.upper.tolist(),
            "x_space": self.x_space.to_dicts(),
            "settings": self.settings.to_dict(),  # type: ignore[attr-defined]
        }

    def save(self, directory: str | Path, *, problem: Mapping[str, Any] | None = None,
             inputs: Mapping[str, Any] | None = None, summary: Mapping[str, Any] | None = None) -> Path:
        """Write the model directory (model.json, arrays, manifest.json) and return its path.

        ``problem`` (the family description) and ``inputs`` (the dataset) go into the manifest;
        ``summary`` (final losses, reconstruction errors) into both files.
        """
        from calib.manifest import write_json, write_manifest

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        meta = self.describe()
        meta.update(self._state(directory))
        if summary is not None:
            meta["summary"] = dict(summary)
        write_json(directory / MODEL_JSON, meta)
        write_manifest(
            directory,
            "model",
            settings={"kind": self.kind, **meta["settings"]},
            seeds={"seed": meta["settings"].get("seed")},
            problem=problem,
            inputs=inputs,
            extra={"embedding": {k: meta[k] for k in ("kind", "latent_dim", "names")},
                   "summary": dict(summary or {})},
        )
        return directory


def embedding_summary(emb: Embedding, X: np.ndarray, weights: np.ndarray | None = None) -> dict[str, Any]:
    """Reconstruction error of ``decode(encode(X))`` per coordinate.

    Returns names, per-coordinate RMS error in x units (``rmse``) and divided by the range
    (``rmse_normalised``), mean absolute error (``mae``), the RMS over all coordinates (``rms``,
    ``rms_normalised``) and the number of points. ``weights`` (e.g. lambda^rank) weight the
    points' squared errors.
    """
    space = emb.x_space
    X = space.check(np.atleast_2d(X))
    if len(X) == 0:
        raise DataError("embedding_summary needs at least one point")
    w = np.ones(len(X)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(X),) or np.any(w < 0) or w.sum() <= 0:
        raise ConfigError(f"weights must be {len(X)} non-negative numbers with a positive sum")
    w = w / w.sum()
    err = emb.reconstruct(X) - X
    width = space.upper - space.lower
    mse = w @ err**2
    return {
        "names": space.names,
        "rmse": np.sqrt(mse),
        "rmse_normalised": np.sqrt(mse) / width,
        "mae": w @ np.abs(err),
        "rms": float(np.sqrt(mse.mean())),
        "rms_normalised": float(np.sqrt((mse / width**2).mean())),
        "n_points": int(len(X)),
    }
