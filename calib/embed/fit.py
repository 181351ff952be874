"""Embeddings of any kind: fit one, train one from a dataset directory into a model directory, load one back."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from calib.dataset.store import PASSES
from calib.embed.autoencoder import Autoencoder, AutoencoderSettings, EpochCallback, rank_weights
from calib.embed.base import FORMAT, FORMAT_VERSION, MODEL_JSON, Embedding, embedding_summary
from calib.embed.data import read_dataset, x_columns
from calib.embed.pca import PCAEmbedding, PCASettings
from calib.errors import ConfigError, DataError
from calib.space import Space


REGISTRY: dict[str, type[Embedding]] = {"autoencoder": Autoencoder, "linear": Autoencoder,
                                        "linear-sigmoid": Autoencoder, "pca": PCAEmbedding}
KINDS = tuple(REGISTRY)


def load_embedding(directory: str | Path) -> Embedding:
    """Load a model directory written by :meth:`Embedding.save` (any kind)."""
    directory = Path(directory)
    path = directory / MODEL_JSON
    if not path.is_file():
        raise DataError(f"{directory} is not a calib model directory: {MODEL_JSON} is missing")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DataError(f"{path} is not a calib embedding (format {meta.get('format') if isinstance(meta, dict) else None!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise DataError(f"{path} has format version {meta.get('format_version')!r}; this calib reads {FORMAT_VERSION}")
    kind = meta.get("kind")
    registry = REGISTRY
    if kind not in registry:
        raise DataError(f"{path} holds an unknown embedding kind {kind!r}; known: {list(KINDS)}")
    try:
        return registry[kind]._from_state(meta, directory)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(f"{path} is inconsistent: {type(exc).__name__}: {exc}") from None


def make_settings(kind: str, settings: Any = None) -> AutoencoderSettings | PCASettings:
    """Settings for ``kind`` from a settings object or a dict (unknown keys rejected).

    PCA accepts an AutoencoderSettings and takes the fields they share (latent_dim, lam,
    min_weight, val_fraction, seed), so a PCA baseline uses the same split and weights.
    """
    if kind not in KINDS:
        raise ConfigError(f"unknown embedding kind {kind!r}; use one of {list(KINDS)}")
    cls = PCASettings if kind == "pca" else AutoencoderSettings
    if settings is None:
        return cls()
    if isinstance(settings, cls):
        return settings
    if kind == "pca" and isinstance(settings, AutoencoderSettings):
        shared = {f.name for f in dataclasses.fields(PCASettings)}
        return PCASettings(**{k: v for k, v in dataclasses.asdict(settings).items() if k in shared})
    if isinstance(settings, Mapping):
        return cls.from_dict(settings)
    raise ConfigError(f"settings for kind {kind!r} must be a {cls.__name__} or a dict, got {type(settings).__name__}")


def fit_embedding(frame: pd.DataFrame, x_space: Space, kind: str = "autoencoder", settings: Any = None,
                  callback: EpochCallback | None = None) -> Embedding:
    """Fit an embedding of ``kind`` on the ok rows of a meta-dataset frame."""
    s = make_settings(kind, settings)
    if kind == "pca":
        return PCAEmbedding(s).fit(frame, x_space)  # type: ignore[arg-type]
    return Autoencoder(s, kind=kind).fit(frame, x_space, callback=callback)  # type: ignore[arg-type]


def reconstruction_report(emb: Embedding, frame: pd.DataFrame) -> dict[str, Any]:
    """Final losses and reconstruction errors on the held-out instances (training ones if none)."""
    space = emb.x_space
    held_out = getattr(emb, "val_instances_", np.array([]))
    on = "validation" if len(held_out) else "training"
    ids = held_out if len(held_out) else emb.train_instances_  # type: ignore[attr-defined]
    rows = frame[frame["instance"].isin(ids)]
    if "ok" in rows.columns:
        rows = rows[rows["ok"].astype(bool)]
    X = rows[x_columns(space)].to_numpy(dtype=float)
    rank = rows["rank"].to_numpy()
    w = rank_weights(rank, emb.settings.lam)  # type: ignore[attr-defined]
    weighted = embedding_summary(emb, X, weights=w if w.sum() > 0 else None)
    best = embedding_summary(emb, X[rank == 0]) if np.any(rank == 0) else weighted
    out: dict[str, Any] = {
        "evaluated_on": on,
        "n_instances": int(len(ids)),
        "rms_weighted": weighted["rms"],
        "rms_weighted_normalised": weighted["rms_normalised"],
        "rms_best": best["rms"],
        "rms_best_normalised": best["rms_normalised"],
        "rmse_best_per_coordinate": dict(zip(best["names"], best["rmse"].tolist())),
    }
    history = getattr(emb, "history_", None)
    if history:
        k = emb.best_epoch_ - 1  # type: ignore[attr-defined]
        out.update(final_train_loss=history["train"][k], final_val_loss=history["val"][k],
                   best_epoch=emb.best_epoch_, epochs_run=len(history["train"]))  # type: ignore[attr-defined]
    explained = getattr(emb, "explained_variance_ratio_", None)
    if explained is not None:
        out["explained_variance_ratio"] = explained.tolist()
    return out


def model_is_current(model_dir: str | Path, dataset_dir: str | Path) -> bool:
    """Whether ``model_dir`` holds a model fitted on the dataset as it is now: a transfer or refine
    pass run since the fit changed the dataset's K best points (calib.dataset.transfer, .refine)."""
    from calib.manifest import read_manifest

    if not (Path(model_dir) / "model.json").is_file():
        return False
    inputs = read_manifest(model_dir, "model").get("inputs", {})
    dataset = read_manifest(dataset_dir, "dataset")
    return all(inputs.get(f"dataset_{kind}") == dataset.get(kind) for kind in PASSES)


def train_model(dataset_dir: str | Path, output_dir: str | Path, kind: str = "autoencoder",
                settings: Any = None, callback: EpochCallback | None = None) -> tuple[Embedding, dict[str, Any]]:
    """Read a ``calib dataset`` directory, fit an embedding, save the model directory.

    Returns the embedding and its reconstruction report (also stored in model.json).
    """
    from calib.embed.view import latent_view, save_view

    frame, space, manifest = read_dataset(dataset_dir)
    emb = fit_embedding(frame, space, kind=kind, settings=settings, callback=callback)
    report = reconstruction_report(emb, frame)
    emb.save(output_dir, problem=manifest.problem,
             inputs={"dataset_dir": str(Path(dataset_dir).resolve()),
                     "dataset_created": manifest.get("created"),
                     **{f"dataset_{kind}": manifest.get(kind) for kind in PASSES}},
             summary=report)
    save_view(output_dir, latent_view(emb, frame))
    return emb, report
