"""Latent embeddings of good decision points: autoencoder, linear decoders, PCA.

Every embedding has ``latent_dim``, ``x_space``, ``decode(Z)`` ([0, 1]^n_z -> points of the x
box), ``encode(X)`` and ``save(directory)``; :func:`load_embedding` reads any kind back.
"""

from calib.embed.autoencoder import (
    Autoencoder,
    AutoencoderSettings,
    rank_weights,
    weighted_reconstruction_loss,
)
from calib.embed.base import Embedding, embedding_summary
from calib.embed.data import point_set, read_dataset, split_instances
from calib.embed.fit import KINDS, fit_embedding, load_embedding, make_settings, reconstruction_report, train_model
from calib.embed.pca import PCAEmbedding, PCASettings

__all__ = [
    "KINDS",
    "Autoencoder",
    "AutoencoderSettings",
    "Embedding",
    "PCAEmbedding",
    "PCASettings",
    "embedding_summary",
    "fit_embedding",
    "load_embedding",
    "make_settings",
    "point_set",
    "rank_weights",
    "read_dataset",
    "reconstruction_report",
    "split_instances",
    "train_model",
    "weighted_reconstruction_loss",
]
