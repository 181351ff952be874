"""Embeddings: loss, ranges, round trips, PCA structure, persistence, determinism."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from calib.embed import (
    KINDS,
    Autoencoder,
    AutoencoderSettings,
    PCAEmbedding,
    PCASettings,
    embedding_summary,
    fit_embedding,
    load_embedding,
    point_set,
    weighted_reconstruction_loss,
)
from calib.embed.autoencoder import padded_instances, rank_weights
from calib.errors import ConfigError, DataError

FAST = dict(latent_dim=2, hidden=(64, 32), epochs=600, lr=1e-2, lr_final=1e-4, patience=100, seed=3, threads=1,
            restarts=1, batch_instances=0)


@pytest.fixture(scope="module")
def fitted(curved_frame, space6):
    return {kind: fit_embedding(curved_frame, space6, kind, AutoencoderSettings(**FAST)) for kind in KINDS}


# --- loss -------------------------------------------------------------------------------------
def test_weighted_loss_matches_hand_computation(space6):
    # Two instances, lambda = 0.5. Instance 0: ranks 0 and 1; instance 1: rank 0 only.
    U = np.array([[[0.2, 0.5], [0.6, 0.6]], [[0.1, 0.3], [0.0, 0.0]]])
    U_hat = np.array([[[0.3, 0.3], [0.9, 0.6]], [[0.1, 0.7], [0.5, 0.5]]])
    W = np.array([[1.0, 0.5], [1.0, 0.0]])  # the padded row of instance 1 weighs nothing
    # (0.1^2 + 0.2^2) * 1 + (0.3^2 + 0) * 0.5 + (0 + 0.4^2) * 1 = 0.05 + 0.045 + 0.16 = 0.255; / 2
    loss = weighted_reconstruction_loss(torch.tensor(U_hat), torch.tensor(U), torch.tensor(W), 2)
    assert float(loss) == pytest.approx(0.1275, abs=1e-12)


def test_padding_groups_points_by_instance_with_rank_weights(space6, make_frame):
    frame = make_frame(space6, 3, 5, seed=0)
    frame = frame[~((frame.instance == 2) & (frame["rank"] >= 3))]  # instance 2 has fewer points
    pts = point_set(frame, space6)
    U, W = padded_instances(pts, lam=0.5, min_weight=0.2)  # keeps ranks 0, 1, 2 (0.25 >= 0.2)
    assert U.shape == (3, 3, 6)
    np.testing.assert_allclose(W, [[1, 0.5, 0.25]] * 3)
    np.testing.assert_allclose(U[1, 0], space6.to_unit(frame[(frame.instance == 1) & (frame["rank"] == 0)].iloc[0, 1:7].to_numpy(float)))
    assert rank_weights(np.array([0, 1, 2]), 0.0).tolist() == [1.0, 0.0, 0.0]


def test_failed_rows_are_ignored_and_bad_input_named(space6, curved_frame):
    frame = curved_frame.copy()
    frame.loc[frame.index[:5], "ok"] = False
    frame.loc[frame.index[:5], "x.v0"] = np.nan
    assert len(point_set(frame, space6).U) == len(curved_frame) - 5
    with pytest.raises(DataError, match="lacks column"):
        point_set(frame.drop(columns=["x.v3"]), space6)
    bad = curved_frame.copy()
    bad.loc[0, "x.v0"] = 7.0
    with pytest.raises(DataError, match="outside the x box"):
        point_set(bad, space6)


# --- settings ---------------------------------------------------------------------------------
def test_settings_reject_unknown_keys_and_bad_values():
    with pytest.raises(ConfigError, match="did you mean 'epochs'"):
        AutoencoderSettings.from_dict({"epoch": 3})
    with pytest.raises(ConfigError, match="lam"):
        AutoencoderSettings(lam=1.5)
    with pytest.raises(ConfigError, match="lr_final"):
        AutoencoderSettings(lr=1e-3, lr_final=1e-2)
    with pytest.raises(ConfigError, match="unknown setting .epochs. for PCASettings"):
        PCASettings.from_dict({"epochs": 3})
    assert AutoencoderSettings.from_dict(AutoencoderSettings(hidden=(8, 4)).to_dict()) == AutoencoderSettings(hidden=(8, 4))


# --- maps -------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_decode_stays_in_the_box(fitted, space6, kind):
    emb = fitted[kind]
    rng = np.random.default_rng(0)
    Z = np.vstack([rng.random((200, 2)), rng.uniform(-20, 20, (200, 2))])
    X = emb.decode(Z)
    assert X.shape == (400, 6)
    assert np.all(space6.contains(X))
    assert emb.decode(Z[0]).shape == (6,)
    z = emb.encode(X)
    assert z.shape == (400, 2) and np.all((z >= 0) & (z <= 1))
    with pytest.raises(ConfigError, match="expected"):
        emb.decode(np.zeros((3, 5)))


def test_autoencoder_recovers_a_curved_manifold(fitted, curved_frame, space6):
    X = curved_frame[[f"x.{n}" for n in space6.names]].to_numpy()
    rank0 = curved_frame["rank"].to_numpy() == 0
    ae = embedding_summary(fitted["autoencoder"], X[rank0])
    pca = embedding_summary(fitted["pca"], X[rank0])
    # The surface is 2-D but curved: the nonlinear decoder follows it, a 2-D plane cannot.
    assert ae["rms_normalised"] < 0.03
    assert pca["rms_normalised"] > 2 * ae["rms_normalised"]
    assert ae["rmse"].shape == (6,) and np.allclose(ae["rmse_normalised"], ae["rmse"] / (space6.upper - space6.lower))


@pytest.mark.parametrize("kind", ["linear", "pca"])
def test_linear_kinds_recover_a_plane(flat_frame, space6, kind):
    emb = fit_embedding(flat_frame, space6, kind, AutoencoderSettings(**FAST))
    # Training instances only: held-out points may score beyond the PCA range and be clipped.
    train = flat_frame[flat_frame.instance.isin(emb.train_instances_)]
    X = train[[f"x.{n}" for n in space6.names]].to_numpy()
    s = embedding_summary(emb, X, weights=rank_weights(train["rank"].to_numpy(), 0.9))
    assert s["rms_normalised"] < (0.01 if kind == "linear" else 1e-8)


def test_pca_explained_variance_on_known_structure(space6, make_frame):
    # Points on a 2-D plane of the 6-D box plus noise of std 1e-3 (box units).
    rng = np.random.default_rng(5)
    frame = make_frame(space6, 80, 10, seed=4, curved=False, spread=0.05)
    cols = [f"x.{n}" for n in space6.names]
    U = space6.to_unit(frame[cols].to_numpy()) + 1e-3 * rng.standard_normal((len(frame), 6))
    frame[cols] = space6.from_unit(np.clip(U, 0, 1))
    emb = PCAEmbedding(PCASettings(latent_dim=3, lam=1.0, val_fraction=0.0)).fit(frame, space6)
    ratio = emb.explained_variance_ratio_
    assert ratio[:2].sum() > 0.999
    assert ratio[2] < 1e-4
    # The first two components span the plane the data was built on (directions in box units).
    plane = np.zeros((6, 2))
    plane[0, 0] = plane[1, 1] = 1.0
    for j in range(2, 6):
        plane[j] = [0.3 * (j % 2), 0.4 * ((j + 1) % 2)]
    q, _ = np.linalg.qr(plane)
    cosines = np.linalg.svd(q.T @ emb.components_[:, :2], compute_uv=False)
    assert cosines.min() > 0.999
    np.testing.assert_allclose(np.linalg.norm(emb.normalised_decoder_matrix(), axis=0), 1.0)


def test_linear_decoder_matrix(fitted, space6):
    emb = fitted["linear"]
    A = emb.normalised_decoder_matrix()
    assert A.shape == (6, 2)
    np.testing.assert_allclose(np.linalg.norm(A, axis=0), 1.0)
    A_x, b_x = emb.decoder_matrix()
    z = np.array([[0.3, 0.7]])
    np.testing.assert_allclose(emb.decode(z)[0], space6.clip(A_x @ z[0] + b_x), rtol=1e-5, atol=1e-5)
    with pytest.raises(ConfigError, match="only linear kinds"):
        fitted["autoencoder"].normalised_decoder_matrix()


# --- persistence ------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_save_load_round_trip(fitted, tmp_path, kind):
    emb = fitted[kind]
    emb.save(tmp_path / kind)
    back = load_embedding(tmp_path / kind)
    assert type(back) is type(emb) and back.kind == kind and back.latent_dim == 2
    assert back.x_space == emb.x_space and back.settings == emb.settings
    Z = np.random.default_rng(1).random((50, 2))
    np.testing.assert_array_equal(back.decode(Z), emb.decode(Z))
    manifest = json.loads((tmp_path / kind / "manifest.json").read_text())
    assert manifest["kind"] == "model" and manifest["settings"]["kind"] == kind


def test_loading_rejects_tampered_or_unknown_files(fitted, tmp_path):
    d = fitted["autoencoder"].save(tmp_path / "m")
    weights, meta_path = d / "weights.pt", d / "model.json"
    good = weights.read_bytes()
    weights.write_bytes(good[:-10] + b"0123456789")
    with pytest.raises(DataError, match="checksum"):
        load_embedding(d)

    # A pickle that would run code when unpickled, with a matching checksum: still refused.
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    weights.write_bytes(pickle.dumps({"encoder.0.weight": Evil()}, protocol=2))
    meta = json.loads(meta_path.read_text())
    import hashlib

    meta["weights"]["sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DataError, match="not a plain tensor state_dict"):
        load_embedding(d)

    meta["kind"] = "transformer"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DataError, match="unknown embedding kind"):
        load_embedding(d)
    meta_path.write_text("{not json")
    with pytest.raises(DataError, match="not valid JSON"):
        load_embedding(d)
    with pytest.raises(DataError, match="missing"):
        load_embedding(tmp_path / "nowhere")

    p = fitted["pca"].save(tmp_path / "p")
    meta = json.loads((p / "model.json").read_text())
    meta["arrays"]["components"] = [[1.0]]
    (p / "model.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match="components"):
        load_embedding(p)


# --- determinism ------------------------------------------------------------------------------
def test_equal_seeds_give_equal_models(curved_frame, space6):
    settings = AutoencoderSettings(**{**FAST, "epochs": 40, "batch_instances": 16, "restarts": 3, "restart_epochs": 5})
    a = Autoencoder(settings).fit(curved_frame, space6)
    b = Autoencoder(settings).fit(curved_frame, space6)
    c = Autoencoder(settings.replace(seed=4)).fit(curved_frame, space6)
    for k, v in a.net_.state_dict().items():
        assert torch.equal(v, b.net_.state_dict()[k])
    assert a.history_ == b.history_ and a.restart_losses_ == b.restart_losses_
    # The start that trains on is the one with the lowest loss after the warm-up epochs.
    assert len(a.restart_losses_) == 3 and a.restart_losses_[a.start_] == min(a.restart_losses_)
    assert not torch.equal(a.net_.state_dict()["encoder.0.weight"], c.net_.state_dict()["encoder.0.weight"])
    # Fitting leaves the global torch RNG alone.
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    Autoencoder(settings).fit(curved_frame, space6)
    assert torch.equal(torch.rand(1), before)


def test_split_is_by_instance_and_early_stopping_restores_best(fitted, curved_frame, space6):
    emb = fitted["autoencoder"]
    assert set(emb.train_instances_).isdisjoint(emb.val_instances_)
    assert len(emb.val_instances_) == 12
    assert emb.best_val_loss_ == min(emb.history_["val"])
    assert emb.history_["val"][emb.best_epoch_ - 1] == emb.best_val_loss_
    # The restored weights are those of the best epoch.
    import torch

    val = curved_frame[curved_frame.instance.isin(emb.val_instances_)]
    U, W = padded_instances(point_set(val, space6), 0.9, 1e-4)
    U = torch.as_tensor(U, dtype=torch.float32)
    with torch.no_grad():
        loss = weighted_reconstruction_loss(emb.net_(U), U, torch.as_tensor(W, dtype=torch.float32), len(U))
    assert float(loss) == pytest.approx(emb.best_val_loss_, rel=1e-5)


def test_early_stopping_stops_on_a_plateau(curved_frame, space6):
    emb = Autoencoder(AutoencoderSettings(**{**FAST, "lr": 1e-6, "lr_final": 1e-6, "patience": 5, "min_delta": 0.5})).fit(curved_frame, space6)
    assert emb.stopped_early_ and len(emb.history_["train"]) == 6
