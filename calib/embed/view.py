"""The latent views of a fitted model, computed once when it is trained and stored beside it.

A report draws these arrays and never runs the model (no torch at render time): the training
optima encoded into the latent box, a Sobol sample of the box decoded into x, the reconstruction
error per coordinate and, for linear decoders, the normalised decoder matrix.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calib.embed.base import Embedding, embedding_summary
from calib.embed.data import x_columns

VIEW = "latent_view.npz"
MAX_POINTS = 2000
"""Most training optima kept in the view (a scatter plot of more says no more)."""
SOBOL_POINTS = 1024


def latent_view(emb: Embedding, frame: pd.DataFrame, seed: int = 0) -> dict[str, np.ndarray]:
    """The arrays of the latent views of ``emb`` over the best point of each training plant."""
    from scipy.stats import qmc

    ok = frame["ok"].astype(bool) if "ok" in frame else pd.Series(True, index=frame.index)
    best = frame[ok & (frame["rank"] == 0)]
    X, f = best[x_columns(emb.x_space)].to_numpy(float), best["f"].to_numpy(float)
    if len(X) > MAX_POINTS:
        keep = np.sort(np.random.default_rng(seed).choice(len(X), MAX_POINTS, replace=False))
        X, f = X[keep], f[keep]
    view = {"X": X, "f": f, "Z": emb.encode(X), "Xd": emb.decode(qmc.Sobol(emb.latent_dim, seed=seed).random(SOBOL_POINTS)),
            "rmse_normalised": np.asarray(embedding_summary(emb, X)["rmse_normalised"], float)}
    if emb.kind in ("linear", "linear-sigmoid"):  # an Autoencoder with a linear decoder
        view["A"] = np.asarray(emb.normalised_decoder_matrix(), float)  # type: ignore[attr-defined]
    return view


def save_view(directory: str | Path, view: dict[str, np.ndarray]) -> None:
    np.savez(Path(directory) / VIEW, **view)


def load_view(directory: str | Path) -> dict[str, np.ndarray] | None:
    """The stored views of a model directory (None for a model trained before they were stored)."""
    path = Path(directory) / VIEW
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
