"""The autoencoder of the Meta-GLIS paper and its two linear-decoder variants (REFERENCE.md 6).

Encoder n_x - 128 - 64 - n_z with ReLU and a sigmoid latent in [0, 1]^n_z. The decoder is one
of three kinds:

- ``autoencoder``: the mirrored MLP n_z - 64 - 128 - n_x whose output is lb + (ub - lb) sigmoid(.);
- ``linear``: the affine x = A z + b the paper states, clipped to the box when decoding (training
  uses the unclipped map so gradients reach points on the boundary);
- ``linear-sigmoid``: the authors' code, lb + (ub - lb) sigmoid(A z + b).

The network works in box coordinates u = (x - lb) / (ub - lb), so the squared error of u is the
paper's error with each coordinate divided by its range. The encoder sees u standardised by the
training points' weighted mean and spread (``standardise``, default) or 2u - 1. The loss is the paper's

    L = (1 / N_batch) sum_i sum_k lambda^rank_ik || u_hat_ik - u_ik ||^2,

summed over the points k of each instance i and averaged over the instances of the batch.

Speed: the authors trained 20,000 epochs of batches of 64 instances with lr 1e-4 (about 20
minutes on a GPU). Here: points whose weight lambda^rank is below ``min_weight`` are dropped
(with lambda = 0.9 that keeps ranks 0-87, which carry all but 1e-4 of the weight), the encoder
sees standardised inputs, the decoder starts at the data mean (a linear decoder at the PCA of
the data), and Adam runs at lr 5e-3 with
cosine decay to 1e-5 over at most 1500 epochs, with early stopping on the validation loss
(patience 150 epochs). A sigmoid bottleneck often
stalls in a poor basin depending on the seed, so ``restarts`` starts are trained briefly and
the best continues. The authors' schedule is ``batch_instances=64, lr=1e-4, lr_final=1e-6,
epochs=20000, restarts=1, standardise=False``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator, Mapping

import numpy as np

from calib.embed.base import Embedding
from calib.manifest import sha256_file
from calib.embed.data import PointSet, point_set, split_instances
from calib.settings import check_float, check_int, settings_dict, settings_from_mapping
from calib.errors import ConfigError, DataError
from calib.space import Space

WEIGHTS = "weights.pt"
DECODERS = ("autoencoder", "linear", "linear-sigmoid")

EpochCallback = Callable[[int, int, float, float], None]
"""Called after each epoch with (epochs done, most epochs, train_loss, val_loss); the counts
include the warm-up epochs of every restart."""


@dataclass(frozen=True)
class AutoencoderSettings:
    """How an autoencoder (or linear-decoder autoencoder) is built and trained."""

    latent_dim: int = 3
    """Dimension n_z of the latent box [0, 1]^n_z (paper: 3)."""
    hidden: tuple[int, ...] = (128, 64)
    """Widths of the encoder's hidden layers; the nonlinear decoder mirrors them (paper: 128, 64)."""
    lam: float = 0.9
    """Weight base lambda in [0, 1]: a point of rank r weighs lambda^r (paper: 0.9 Rosenbrock, 0.5 MPC)."""
    min_weight: float = 1e-4
    """Points whose weight lambda^rank is below this are left out (they carry a negligible share of the loss)."""
    epochs: int = 1500
    """Most passes over the training instances; the cosine schedule spans this many."""
    batch_instances: int = 64
    """Instances per optimiser step; 0 puts all training instances in one batch (authors: 64)."""
    lr: float = 5e-3
    """Initial Adam learning rate (authors: 1e-4)."""
    lr_final: float = 1e-5
    """Learning rate at the end of the cosine decay (authors: 1e-6)."""
    weight_decay: float = 0.0
    """Adam L2 penalty on the weights."""
    val_fraction: float = 0.2
    """Share of the instances held out for validation and early stopping (0 monitors the training loss)."""
    patience: int = 150
    """Stop after this many epochs without a relative improvement of min_delta in the monitored loss
    (validation loss, or training loss when nothing is held out); the best weights are kept."""
    min_delta: float = 1e-3
    """Relative decrease of the monitored loss that counts as an improvement."""
    restarts: int = 4
    """Independent starts (weights and batch order) trained for restart_epochs each; the one with
    the lowest monitored loss is trained on (1 trains a single start)."""
    restart_epochs: int = 40
    """Epochs of each start before the best one is chosen; they count towards epochs."""
    seed: int = 0
    """Seed of the weight initialisation, the instance split and the batch order."""
    standardise: bool = True
    """Feed the encoder box coordinates standardised by the weighted mean and spread of the
    training points, instead of 2u - 1. An affine change the first layer could absorb, so the
    model is the same; it only conditions training (good points often fill a sliver of the box)."""
    threads: int = 1
    """Torch CPU threads while training (0 keeps torch's current setting). One is fastest here:
    batches of a few thousand rows gain nothing from a second thread, and on a shared 2-core
    machine extra threads spin (paper-size Rosenbrock: 80 s CPU with 1 thread, 450 s with 2)."""

    def __post_init__(self) -> None:
        check_int("latent_dim", self.latent_dim, 1)
        hidden = tuple(self.hidden)
        for h in hidden:
            check_int("hidden width", h, 1)
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        check_float("lam", self.lam, 0.0, 1.0)
        check_float("min_weight", self.min_weight, 0.0, 1.0)
        check_int("epochs", self.epochs, 1)
        check_int("batch_instances", self.batch_instances, 0)
        check_float("lr", self.lr, 0.0, 10.0, open_low=True)
        check_float("lr_final", self.lr_final, 0.0, self.lr)
        check_float("weight_decay", self.weight_decay, 0.0, math.inf)
        check_float("val_fraction", self.val_fraction, 0.0, 0.9)
        check_int("patience", self.patience, 1)
        check_float("min_delta", self.min_delta, 0.0, 1.0)
        check_int("seed", self.seed, 0)
        check_int("restarts", self.restarts, 1)
        check_int("restart_epochs", self.restart_epochs, 1)
        check_int("threads", self.threads, 0)
        if not isinstance(self.standardise, bool):
            raise ConfigError(f"standardise must be true or false, got {self.standardise!r}")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> "AutoencoderSettings":
        return settings_from_mapping(cls, values)

    def to_dict(self) -> dict[str, Any]:
        return settings_dict(self)

    def replace(self, **changes: Any) -> "AutoencoderSettings":
        return settings_from_mapping(type(self), {**dataclasses.asdict(self), **changes})


def rank_weights(rank: np.ndarray, lam: float) -> np.ndarray:
    """lambda^rank, with 0^0 = 1 so that lambda = 0 keeps only the best point of each instance."""
    rank = np.asarray(rank)
    if lam == 0.0:
        return (rank == 0).astype(float)
    return np.power(float(lam), rank.astype(float))


def weighted_reconstruction_loss(U_hat, U, W, n_instances: int):
    """sum_ik W_ik ||U_hat_ik - U_ik||^2 / n_instances (torch tensors, last axis = coordinates)."""
    return (W * ((U_hat - U) ** 2).sum(-1)).sum() / n_instances


def padded_instances(points: PointSet, lam: float, min_weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Group points by instance: U (n_instances, K, n_x) and weights W (n_instances, K).

    Instances with fewer kept points than the largest are padded with zero-weight rows, so a
    batch is a slice of instances and costs no Python loop.
    """
    w = rank_weights(points.rank, lam)
    keep = (w >= min_weight) & (w > 0)
    U, w, inst, rank = points.U[keep], w[keep], points.instance[keep], points.rank[keep]
    order = np.lexsort((rank, inst))
    U, w, inst = U[order], w[order], inst[order]
    ids, starts, counts = np.unique(inst, return_index=True, return_counts=True)
    n_x = points.U.shape[1]
    K = int(counts.max()) if len(counts) else 0
    U_pad = np.zeros((len(ids), K, n_x))
    W_pad = np.zeros((len(ids), K))
    row = np.repeat(np.arange(len(ids)), counts)
    pos = np.arange(len(inst)) - np.repeat(starts, counts)
    U_pad[row, pos] = U
    W_pad[row, pos] = w
    return U_pad, W_pad


def _build_net(n_x: int, n_z: int, hidden: tuple[int, ...], decoder: str):
    import torch
    from torch import nn

    class Net(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            layers: list[nn.Module] = []
            width = n_x
            for h in hidden:
                layers += [nn.Linear(width, h), nn.ReLU()]
                width = h
            layers += [nn.Linear(width, n_z), nn.Sigmoid()]
            self.encoder = nn.Sequential(*layers)
            if decoder == "autoencoder":
                layers, width = [], n_z
                for h in reversed(hidden):
                    layers += [nn.Linear(width, h), nn.ReLU()]
                    width = h
                layers += [nn.Linear(width, n_x), nn.Sigmoid()]
            elif decoder == "linear":
                layers = [nn.Linear(n_z, n_x)]
            else:
                layers = [nn.Linear(n_z, n_x), nn.Sigmoid()]
            self.decoder = nn.Sequential(*layers)
            # Encoder inputs are (u - shift) / scale: 2u - 1 by default, or standardised.
            self.register_buffer("in_shift", torch.full((n_x,), 0.5))
            self.register_buffer("in_scale", torch.full((n_x,), 0.5))

        def encode(self, u: torch.Tensor) -> torch.Tensor:
            return self.encoder((u - self.in_shift) / self.in_scale)

        def forward(self, u: torch.Tensor) -> torch.Tensor:
            return self.decoder(self.encode(u))

    return Net()


def _input_standardisation(U: np.ndarray, W: np.ndarray, floor: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and standard deviation per coordinate (floored, for constant coordinates)."""
    w = W.reshape(-1)
    flat = U.reshape(-1, U.shape[-1])
    w = w / w.sum()
    mean = w @ flat
    std = np.sqrt(w @ (flat - mean) ** 2)
    return mean.astype(np.float32), np.maximum(std, floor).astype(np.float32)


def _pca_decoder_init(U: np.ndarray, W: np.ndarray, n_z: int, logit: bool) -> tuple[np.ndarray, np.ndarray]:
    """A, b such that A z + b, z in [0, 1]^n_z, spans the weighted PCA range of the targets."""
    w = W.reshape(-1)
    keep = w > 0
    T = U.reshape(-1, U.shape[-1])[keep]
    if logit:
        T = np.clip(T, 1e-3, 1 - 1e-3)
        T = np.log(T / (1 - T))
    w = w[keep] / w[keep].sum()
    mean = w @ T
    C = (T - mean).T @ ((T - mean) * w[:, None])
    _, vec = np.linalg.eigh(C)
    V = vec[:, ::-1][:, :n_z]
    scores = (T - mean) @ V
    lo, hi = scores.min(axis=0), scores.max(axis=0)
    return (V * (hi - lo)).astype(np.float32), (mean + V @ lo).astype(np.float32)


@contextlib.contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    import torch

    before = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class _Tensors:
    """Training and validation tensors (float32), shared by every start."""

    def __init__(self, U_tr, W_tr, U_va, W_va) -> None:
        import torch

        self.U_tr_np, self.W_tr_np = U_tr, W_tr
        self.U_tr = torch.as_tensor(U_tr, dtype=torch.float32)
        self.W_tr = torch.as_tensor(W_tr, dtype=torch.float32)
        self.has_val = U_va is not None
        if self.has_val:
            self.U_va = torch.as_tensor(U_va, dtype=torch.float32)
            self.W_va = torch.as_tensor(W_va, dtype=torch.float32)


class _Run:
    """One start: network, Adam, cosine schedule, batch order and early-stopping state.

    ``advance(n)`` trains up to n more epochs (fewer if patience runs out), so a run can be
    warmed up, compared with other starts and continued where it stopped.
    """

    def __init__(self, kind: str, s: AutoencoderSettings, data: _Tensors, start: int) -> None:
        import torch

        seed = int(np.random.SeedSequence([s.seed, start]).generate_state(1)[0]) if start else s.seed
        torch.manual_seed(seed)
        self.s, self.data, self.start = s, data, start
        n_x = data.U_tr.shape[-1]
        self.net = _build_net(n_x, s.latent_dim, s.hidden, kind)
        shift, scale = _input_standardisation(data.U_tr_np, data.W_tr_np)
        with torch.no_grad():
            if s.standardise:
                self.net.in_shift.copy_(torch.as_tensor(shift))
                self.net.in_scale.copy_(torch.as_tensor(scale))
            last = [m for m in self.net.decoder if isinstance(m, torch.nn.Linear)][-1]
            if kind == "autoencoder":
                # Start the decoder's output at the data mean instead of the box centre.
                mean = np.clip(shift.astype(float), 1e-3, 1 - 1e-3)
                last.bias.copy_(torch.as_tensor(np.log(mean / (1 - mean))))
            else:
                # Start a linear decoder at the weighted PCA of its targets (u, or logit u for
                # the sigmoid form): the encoder then only has to learn the scores.
                A, b = _pca_decoder_init(data.U_tr_np, data.W_tr_np, s.latent_dim, logit=kind != "linear")
                last.weight.copy_(torch.as_tensor(A))
                last.bias.copy_(torch.as_tensor(b))
        self.gen = torch.Generator().manual_seed(seed)
        self.n_inst = data.U_tr.shape[0]
        self.batch = self.n_inst if s.batch_instances == 0 else min(s.batch_instances, self.n_inst)
        steps_per_epoch = math.ceil(self.n_inst / self.batch)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=s.lr, weight_decay=s.weight_decay)
        self.sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            self.opt, T_max=s.epochs * steps_per_epoch, eta_min=s.lr_final)
        self.train_curve: list[float] = []
        self.val_curve: list[float] = []
        self.epoch = 0
        self.best, self.best_epoch, self.best_state = math.inf, 0, None
        self.reference, self.improved_epoch = math.inf, 0
        self.stopped = False

    def advance(self, n_epochs: int, callback: EpochCallback | None) -> None:
        import torch

        s, d = self.s, self.data
        for _ in range(n_epochs):
            if self.stopped:
                return
            self.epoch += 1
            self.net.train()
            if self.batch == self.n_inst:
                batches = [None]
            else:
                perm = torch.randperm(self.n_inst, generator=self.gen)
                batches = [perm[i:i + self.batch] for i in range(0, self.n_inst, self.batch)]
            total = 0.0
            for idx in batches:
                U, W = (d.U_tr, d.W_tr) if idx is None else (d.U_tr[idx], d.W_tr[idx])
                loss = weighted_reconstruction_loss(self.net(U), U, W, U.shape[0])
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                self.sched.step()
                total += float(loss.detach()) * U.shape[0]
            train_loss = total / self.n_inst
            self.net.eval()
            if d.has_val:
                with torch.no_grad():
                    val_loss = float(weighted_reconstruction_loss(self.net(d.U_va), d.U_va, d.W_va, d.U_va.shape[0]))
            else:
                val_loss = math.nan
            self.train_curve.append(train_loss)
            self.val_curve.append(val_loss)
            monitored = val_loss if d.has_val else train_loss
            if not math.isfinite(monitored):
                raise DataError(f"training diverged at epoch {self.epoch} (loss {monitored}); lower lr")
            # The best weights are kept; patience restarts only on a relative gain of min_delta.
            if monitored < self.best or self.best_state is None:
                if monitored < self.reference * (1.0 - s.min_delta):
                    self.reference, self.improved_epoch = monitored, self.epoch
                self.best, self.best_epoch = monitored, self.epoch
                self.best_state = {k: v.detach().clone() for k, v in self.net.state_dict().items()}
            if callback is not None:
                callback(self.epoch, s.epochs, train_loss, val_loss)
            if self.epoch - self.improved_epoch >= s.patience:
                self.stopped = True

    def restore_best(self) -> None:
        self.net.load_state_dict(self.best_state)


class Autoencoder(Embedding):
    """Autoencoder embedding; ``kind`` picks the decoder (autoencoder, linear, linear-sigmoid)."""

    kind: ClassVar[str] = "autoencoder"

    def __init__(self, settings: AutoencoderSettings | None = None, kind: str = "autoencoder"):
        if kind not in DECODERS:
            raise ConfigError(f"unknown autoencoder kind {kind!r}; use one of {list(DECODERS)}")
        self.settings = settings if settings is not None else AutoencoderSettings()
        self.kind = kind  # type: ignore[misc]

    # --- fitting ------------------------------------------------------------------------------
    def fit(self, frame, x_space: Space, callback: EpochCallback | None = None) -> "Autoencoder":
        """Train on the ok rows of a meta-dataset frame; returns self."""
        import torch

        s = self.settings
        if not isinstance(x_space, Space):
            raise ConfigError(f"x_space must be a calib.space.Space, got {type(x_space).__name__}")
        points = point_set(frame, x_space)
        if s.latent_dim >= x_space.dim:
            raise ConfigError(f"latent_dim {s.latent_dim} must be below the number of x variables {x_space.dim}")
        train_ids, val_ids = split_instances(points.instances, s.val_fraction, s.seed)
        U_tr, W_tr = padded_instances(points.subset(train_ids), s.lam, s.min_weight)
        U_va, W_va = (padded_instances(points.subset(val_ids), s.lam, s.min_weight)
                      if len(val_ids) else (None, None))
        t0 = time.perf_counter()
        with _torch_threads(s.threads), torch.random.fork_rng(devices=[]):
            data = _Tensors(U_tr, W_tr, U_va, W_va)
            # Autoencoders with a sigmoid bottleneck often stall in a poor basin; a few short
            # starts, ranked by their monitored loss, pick a good one before the long run.
            warm = min(s.restart_epochs, s.epochs) if s.restarts > 1 else 0
            runs = [_Run(self.kind, s, data, start) for start in range(s.restarts)]
            # Progress counts every epoch trained, warm-ups included.
            grand_total = (s.restarts - 1) * warm + s.epochs
            done = [0]

            def progress(epoch: int, total: int, train_loss: float, val_loss: float) -> None:
                done[0] += 1
                if callback is not None:
                    callback(done[0], grand_total, train_loss, val_loss)

            for run in runs if warm else []:
                run.advance(warm, callback=progress)
            chosen = min(runs, key=lambda r: r.best) if warm else runs[0]
            restart_losses = [r.best for r in runs] if warm else []
            chosen.advance(s.epochs - chosen.epoch, callback=progress)
            chosen.restore_best()
        self.net_ = chosen.net.eval()
        self.x_space_ = x_space
        self.history_ = {"train": chosen.train_curve, "val": chosen.val_curve}
        self.best_epoch_ = chosen.best_epoch
        self.best_val_loss_ = chosen.best if data.has_val else math.nan
        self.stopped_early_ = chosen.epoch < s.epochs
        self.start_ = chosen.start
        self.restart_losses_ = restart_losses
        self.train_instances_ = train_ids
        self.val_instances_ = val_ids
        self.fit_seconds_ = time.perf_counter() - t0
        return self

    # --- maps ---------------------------------------------------------------------------------
    def _decode_unit(self, Z: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            # float32 conversion copies, so read-only inputs (Parquet-backed arrays) are fine.
            return self.net_.decoder(torch.from_numpy(np.asarray(Z, dtype=np.float32).copy())).double().numpy()

    def _encode_unit(self, U: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            return self.net_.encode(torch.as_tensor(U, dtype=torch.float32)).double().numpy()

    # --- linear decoders ----------------------------------------------------------------------
    def decoder_matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) of a linear decoder in x units: x = A z + b (before clipping or the sigmoid
        squashing, which for ``linear-sigmoid`` acts on the box coordinates)."""
        A_u, b_u = self._linear_unit()
        width, lower = self.x_space.upper - self.x_space.lower, self.x_space.lower
        if self.kind == "linear":
            return width[:, None] * A_u, lower + width * b_u
        return A_u, b_u

    def normalised_decoder_matrix(self) -> np.ndarray:
        """A in box coordinates with each column scaled to unit length, shape (n_x, n_z).

        Entry (j, l) says how much latent coordinate l moves variable j relative to its range:
        the paper's heat map of |A^T|.
        """
        A_u, _ = self._linear_unit()
        norms = np.linalg.norm(A_u, axis=0)
        return A_u / np.where(norms > 0, norms, 1.0)

    def _linear_unit(self) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        if self.kind not in ("linear", "linear-sigmoid"):
            raise ConfigError(f"a {self.kind!r} embedding has no decoder matrix; only linear kinds do")
        layer = self.net_.decoder[0]
        return layer.weight.detach().double().numpy(), layer.bias.detach().double().numpy()

    # --- persistence --------------------------------------------------------------------------
    def _state(self, directory: Path) -> dict[str, Any]:
        import torch

        path = directory / WEIGHTS
        torch.save({k: v.detach().clone() for k, v in self.net_.state_dict().items()}, path)
        return {
            "weights": {"file": WEIGHTS, "sha256": sha256_file(path)},
            "history": self.history_,
            "fit": {
                "best_epoch": self.best_epoch_,
                "best_val_loss": self.best_val_loss_ if math.isfinite(self.best_val_loss_) else None,
                "epochs_run": len(self.history_["train"]),
                "stopped_early": self.stopped_early_,
                "start": self.start_,
                "restart_losses": self.restart_losses_,
                "seconds": self.fit_seconds_,
                "train_instances": self.train_instances_.tolist(),
                "val_instances": self.val_instances_.tolist(),
            },
        }

    @classmethod
    def _from_state(cls, meta: Mapping[str, Any], directory: Path) -> "Autoencoder":
        import pickle

        import torch

        settings = AutoencoderSettings.from_dict(meta["settings"])
        space = Space.from_dicts(meta["x_space"])
        weights = meta["weights"]
        if weights.get("file") != WEIGHTS:
            raise DataError(f"model.json names weights file {weights.get('file')!r}, expected {WEIGHTS!r}")
        path = directory / WEIGHTS
        if not path.is_file():
            raise DataError(f"{directory} lacks {WEIGHTS}")
        if sha256_file(path) != weights.get("sha256"):
            raise DataError(f"{path} does not match the checksum in model.json (modified or corrupt)")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as exc:
            raise DataError(f"{path} is not a plain tensor state_dict: {str(exc).splitlines()[0]}") from None
        if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise DataError(f"{path} is not a state_dict of tensors")
        emb = cls(settings, kind=meta["kind"])
        net = _build_net(space.dim, settings.latent_dim, settings.hidden, emb.kind)
        try:
            net.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            raise DataError(f"{path} does not fit the architecture in model.json: {str(exc).splitlines()[0]}") from None
        fit = meta.get("fit", {})
        emb.net_ = net.eval()
        emb.x_space_ = space
        emb.history_ = meta.get("history", {"train": [], "val": []})
        emb.best_epoch_ = fit.get("best_epoch", 0)
        emb.best_val_loss_ = fit.get("best_val_loss") if fit.get("best_val_loss") is not None else math.nan
        emb.stopped_early_ = fit.get("stopped_early", False)
        emb.start_ = fit.get("start", 0)
        emb.restart_losses_ = fit.get("restart_losses", [])
        emb.fit_seconds_ = fit.get("seconds", math.nan)
        emb.train_instances_ = np.asarray(fit.get("train_instances", []), dtype=np.int64)
        emb.val_instances_ = np.asarray(fit.get("val_instances", []), dtype=np.int64)
        return emb
