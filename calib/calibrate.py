"""Meta-GLIS: GLIS over the latent box [0, 1]^n_z through a decoder, for one new plant.

The default Meta-GLIS runs in stages (calib.staged: stored optima, this latent search, a local
search in x); :class:`MetaGLIS` is the latent search alone. Meta-GLIS is itself an ask/tell optimiser over x: ``ask()`` asks the inner GLIS for a latent
point z and returns x = D(z); ``tell(x, f)`` tells GLIS the value at that z. Any other
embedding with ``decode`` (the linear decoders, PCA) plugs in the same way.
"""

from __future__ import annotations

import json
import os
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from calib.errors import ConfigError, DataError
from calib.history import best_row, drive, entry_outcome, frame, outcome_entry
from calib.optim.base import AskTellOptimizer, Outcome
from calib.manifest import DirLock, temp_file, write_json, write_manifest
from calib.problems.base import Family
from calib.space import Space
from calib.staged import StagedMetaGLIS, latent_design, parse_stages
from calib.stored import StoredOptima

__all__ = ["MetaGLIS", "MetaGLISSettings", "calibrate", "latent_design", "meta_glis", "needs_stored"]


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
    stages: str = "auto"
    """What Meta-GLIS runs, in order (calib.staged): 'stored' the exact best points of training
    plants (their encodings then being the latent GLIS's initial design), 'latent' GLIS in the
    latent space, 'local' a search in x from the best point (``local_method``), '+'-joined;
    'latent' alone is calib's Meta-GLIS before the stages (initial design from ``initial``,
    decoded). 'auto' (the default): the start ``calib train`` chose for the model on selection
    plants, 'stored+local' or 'latent' (calib.start); a model without that choice runs 'latent'."""
    stored_points: str = "nearest"
    """Which stored optima stage 1 evaluates: 'nearest' (training plants nearest in theta) or
    'data' (k-means representatives of all plants, as the 'data' initial design)."""
    n_stored: int = 20
    """Most stage-1 experiments: exact stored optima evaluated first (calib.staged)."""
    stored_patience: int | None = 7
    """With stages 'stored+local': after this many stored points in a row without a gain, the
    local search starts, the rest of the stored list coming in between with a doubling wait
    (calib.staged; None: the whole list first). Where the stored optima are converged any of the
    nearest may be the best (Rosenbrock: the best of the first 5 is spread evenly over them); on
    the curved family the first is best on 22 of 30 plants and the list never improves on it."""
    transfer_check: bool = True
    """With stages 'stored+local': when no experiment of stage 1 completed (each failed or stopped
    early: the plant is unlike the neighbours whose optima were tried), the latent search
    (stage 2) runs next, from the latent design and told the tried points' encodings, before the
    local search (calib.staged). False: the local search starts from the best stored point
    whatever it is."""
    patience: int = 10
    """Stage 2 ends after this many latent experiments in a row without a gain (calib.staged)."""
    min_gain: float = 0.01
    """A gain: the best value fell by more than this fraction of (median - best) of the values seen."""
    latent_share: float = 0.5
    """Stage 2 ends at the latest after this fraction of the experiments left after stage 1."""
    interleave: bool = True
    """Alternate the stored points with the latent design points at the start (else all stored
    points first)."""
    local_patience: int = 12
    """Stage 3 hands back to the latent search after this many local experiments in a row without
    a gain (while the latent search has budget left)."""
    tell_stored: bool = True
    """Tell the latent GLIS the encodings of the stage-1 points with the values the exact points got."""
    local_step: float = 0.05
    """Largest initial CMA-ES step of stage 3, a fraction of each variable's range."""
    local_scale: float = 0.2
    """Initial CMA-ES step of stage 3: this times the distance from the best point to the nearest
    other evaluated point (calib.staged.local_step)."""
    local_popsize: int | None = 4
    """CMA-ES population of stage 3 (None: cma's default 4 + 3 ln n)."""
    local_method: str = "auto"
    """Stage 3's search in x after the recombined point: 'cmaes' (from the best point, with the
    small step above), 'glis' (GLIS over the whole box, told every experiment so far), or
    'auto': 'glis' for at most two hyperparameters (calib.staged.LOCAL_GLIS_MAX_DIM), else
    'cmaes'."""
    recombine: int = 5
    """Stage 3's first experiment: the rank-weighted mean of the best ``recombine`` points found
    (CMA-ES's weights), before CMA-ES starts at the best point (0 or 1: none; calib.staged).
    Measured on fresh plants, against none: Rosenbrock (40 plants) median Psi at 20 experiments
    0.0645 % -> 0.0483 %, paired better at 15 and 20; the curved family (30 plants) paired
    better at 10 to 50 on 28 or more of 30 plants from 20 on."""

    def __post_init__(self) -> None:
        if self.budget < 1:
            raise ConfigError(f"budget must be >= 1, got {self.budget}")
        if not 1 <= self.n_initial <= self.budget:
            raise ConfigError(f"n_initial must lie in [1, budget={self.budget}], got {self.n_initial}")
        if self.initial not in INITIAL_DESIGNS:
            raise ConfigError(f"initial must be one of {list(INITIAL_DESIGNS)}, got {self.initial!r}")
        from calib.settings import check_float, check_int

        parse_stages(self.stages)
        if self.stored_points not in ("nearest", "data"):
            raise ConfigError(f"stored_points must be 'nearest' or 'data', got {self.stored_points!r}")
        check_int("patience", self.patience, 1)
        check_int("n_stored", self.n_stored, 1)
        if self.stored_patience is not None:
            check_int("stored_patience", self.stored_patience, 1)
        check_int("local_patience", self.local_patience, 1)
        check_float("min_gain", self.min_gain, 0.0, 1.0)
        check_float("latent_share", self.latent_share, 0.0, 1.0, open_low=True)
        check_float("local_step", self.local_step, 0.0, 1.0, open_low=True)
        check_float("local_scale", self.local_scale, 0.0, 10.0, open_low=True)
        if self.local_popsize is not None:
            check_int("local_popsize", self.local_popsize, 2)
        check_int("recombine", self.recombine, 0)
        if self.local_method not in LOCAL_METHODS:
            raise ConfigError(f"local_method must be one of {list(LOCAL_METHODS)}, got {self.local_method!r}")


INITIAL_DESIGNS = ("lhs", "data", "nearest")
LOCAL_METHODS = ("auto", "cmaes", "glis")

MODEL_SETTINGS = "metaglis.json"
"""File of a model directory holding the Meta-GLIS settings calibrate runs with by default."""
VALIDATIONS = "validations.jsonl"
"""File of a model directory listing the validations of the model: one line per bound computed."""


def save_model_settings(model_dir: str | Path, settings: MetaGLISSettings) -> None:
    """Store the Meta-GLIS settings that travel with the model (written at train time)."""
    write_json(Path(model_dir) / MODEL_SETTINGS, asdict(settings))


def model_settings(model_dir: str | Path) -> MetaGLISSettings:
    """The model's Meta-GLIS settings; a model trained before they were stored gets the defaults."""
    from calib.settings import settings_from_mapping

    path = Path(model_dir) / MODEL_SETTINGS
    if not path.is_file():
        return MetaGLISSettings()
    stored = json.loads(path.read_text())
    # A model written before stage 1 had a patience ran its whole stored list, one written
    # before the transfer check refined whatever stage 1 found, and one written before
    # local_method refined by CMA-ES.
    stored.setdefault("stored_patience", None)
    stored.setdefault("transfer_check", False)
    stored.setdefault("local_method", "cmaes")
    return settings_from_mapping(MetaGLISSettings, stored, owner="meta-glis")


def changed_settings(base: MetaGLISSettings, changes: Mapping[str, Any]) -> MetaGLISSettings:
    """``base`` (a model's settings) with ``changes``. A budget below the model's n_initial, given
    without an n_initial, takes n_initial down to the budget, as a validation at that budget runs."""
    from calib.settings import settings_from_mapping

    merged = {**asdict(base), **dict(changes)}
    budget = changes.get("budget")
    if "n_initial" not in changes and isinstance(budget, int) and not isinstance(budget, bool) and budget >= 1:
        merged["n_initial"] = min(base.n_initial, budget)
    return settings_from_mapping(MetaGLISSettings, merged, owner="meta-glis")


def covered(settings: MetaGLISSettings) -> dict[str, Any]:
    """The part of the settings a validation's bound is about (its seeds vary per plant). A
    stored_patience of None, a transfer_check of False and a local_method of 'cmaes' are how every
    validation before those settings ran, so they are left out and their bounds still cover the
    same settings."""
    before = {"stored_patience": None, "transfer_check": False, "local_method": "cmaes"}
    return {k: v for k, v in asdict(settings).items()
            if k != "seed" and not (k in before and v == before[k] and type(v) is type(before[k]))}


START_FILE = "start.json"
"""File of a model directory with the evidence of its start (calib.start)."""


def fit_digest(model_dir: str | Path) -> str:
    """Checksum of a model's fitted embedding: its files except its Meta-GLIS settings, start,
    validations and manifest, and except the fit's duration, so that the same seeded fit run
    again has the same digest."""
    import hashlib

    from calib.manifest import files_sha256

    folder = Path(model_dir)
    h = hashlib.sha256(files_sha256(folder, exclude=("manifest.json", VALIDATIONS, MODEL_SETTINGS, START_FILE,
                                                     "model.json")).encode())
    if (folder / "model.json").is_file():
        fitted = json.loads((folder / "model.json").read_text())
        if isinstance(fitted.get("fit"), dict):
            fitted["fit"].pop("seconds", None)
        h.update(json.dumps(fitted, sort_keys=True).encode())
    return h.hexdigest()


def record_validation(model_dir: str | Path, entry: Mapping[str, Any]) -> None:
    """Append one validation's bounds to the model's list (an O_APPEND line: never torn by a
    concurrent writer)."""
    line = (json.dumps(dict(entry), sort_keys=True, default=str) + "\n").encode()
    fd = os.open(Path(model_dir) / VALIDATIONS, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        os.write(fd, line)
    finally:
        os.close(fd)


def guarantees(model_dir: str | Path, settings: MetaGLISSettings) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(validations whose bound covers ``settings``, all validations of the model), latest first.

    Only validations of the model's current fit count: a model trained again into the same
    directory has not been validated, whatever its settings (the ``fit`` each entry records;
    entries of calib versions that did not record it are taken as they are)."""
    path = Path(model_dir) / VALIDATIONS
    entries = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                entries.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a torn line of a killed writer
    if any("fit" in e for e in entries):
        fit = fit_digest(model_dir)
        entries = [e for e in entries if e.get("fit", fit) == fit]
    entries.reverse()
    return [e for e in entries if e.get("covers") == covered(settings)], entries


def guarantee_lines(model_dir: str | Path, settings: MetaGLISSettings) -> list[str]:
    """What calibrate says about the guarantee its settings have."""
    matching, every = guarantees(model_dir, settings)
    if not every:
        from calib.bounds import minimum_validation_size

        need = minimum_validation_size(0.1, 0.05)
        return [f"no guarantee: this model has not been validated (calib validate MODEL_DIR -m {need} gives the bound "
                f"at alpha 0.1, delta 0.05; fewer plants need --no-bound and give no bound)"]
    if not matching:
        wanted = covered(settings)

        def differing(entry: Mapping[str, Any]) -> list[str]:
            other = entry.get("covers") or {}
            return [f"{k}={other.get(k)!r}" for k, v in wanted.items() if other.get(k) != v]

        # The validation nearest to these settings says what to change (the latest among equals).
        diff = ", ".join(min((differing(e) for e in every), key=len))
        return [f"no guarantee: the validations of this model do not cover these settings (the nearest was "
                f"validated with {diff})"]
    # The latest validation with a bound gives the guarantee; a later small one (--no-bound, a
    # few plants to compare methods) does not hide it.
    bounded = [e for e in matching if any(b is not None for b in (e.get("bounds") or {}).values())]
    tried = [e for e in matching if e.get("bounds")]
    if not tried:
        from calib.bounds import minimum_validation_size

        need = minimum_validation_size(0.1, 0.05)
        return [f"no guarantee: the validations covering these settings ({matching[0].get('validation', '?')}) "
                f"compared methods without Meta-GLIS's bound (calib validate MODEL_DIR -m {need} gives it)"]
    entry = (bounded or tried)[0]
    lines = []
    for name, bound in sorted(entry["bounds"].items()):
        if bound is None:
            if bounded:
                continue
            from calib.bounds import minimum_validation_size

            need = minimum_validation_size(entry["alpha"], entry["delta"])
            lines.append(f"{name}: validated on {entry['m']} plants in {entry['validation']}, too few "
                         f"for a bound at alpha {entry['alpha']}, delta {entry['delta']}: it needs m >= {need} "
                         f"(calib validate MODEL_DIR -m {need})")
        else:
            lines.append(
                f"guarantee ({entry['validation']}): with confidence {1 - entry['delta']:.0%}, on a fraction "
                f"{1 - entry['alpha']:.0%} of plants {name.split(' vs ')[0]} is within Psi <= {bound:.4g} of "
                f"{name.split(' vs ')[1]}")
    return lines


def needs_stored(settings: MetaGLISSettings) -> bool:
    """Whether Meta-GLIS with ``settings`` needs the training optima (the stored-optima stage, or
    a latent initial design taken from them)."""
    from calib.staged import parse_stages

    stages = parse_stages(settings.stages)
    return "stored" in stages or ("latent" in stages and settings.initial != "lhs")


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

    @property
    def pending_z(self) -> np.ndarray | None:
        """The latent point behind the last asked x that is not told yet (an external session
        records it when it asks)."""
        return self._pending[-1].copy() if self._pending else None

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


def meta_glis(embedding: Any, settings: MetaGLISSettings, stored: StoredOptima, theta: np.ndarray | None = None,
              **glis_options: Any) -> AskTellOptimizer:
    """The Meta-GLIS ``settings`` describe: the staged one (calib.staged) for any ``stages``
    (``'latent'`` alone is the unstaged search, identical to :class:`MetaGLIS`)."""
    return StagedMetaGLIS(embedding, settings, stored, theta, **glis_options)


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


def calibrate(
    family: Family,
    theta: np.ndarray,
    embedding: Any,
    settings: MetaGLISSettings = MetaGLISSettings(),
    *,
    experiment_seed: int = 0,
    method: str = "meta-glis",
    stored: StoredOptima | None = None,
    training_theta: Space | None = None,
    progress: Callable[[int], None] | None = None,
    journal: CalibrationJournal | None = None,
) -> CalibrationResult:
    """Run Meta-GLIS on plant ``theta`` of ``family`` and return the full history.

    ``stored``: the training optima, needed by the 'data' and 'nearest' initial designs.
    A theta outside the training box (``training_theta``, default the family's) is calibrated
    with a warning: the latent space was learned on other plants. ``progress(n)`` after each
    experiment; ``journal``: where each experiment is recorded as it ends, and from which an
    interrupted calibration resumes.
    """
    theta = (training_theta or family.theta_space).check(theta, "theta", outside="warn")
    if int(embedding.latent_dim) < 1:
        raise ConfigError("the embedding has no latent dimensions")
    names = list(embedding.x_space.names)
    if names != family.x_space.names:
        raise ConfigError(
            f"the model was trained on variables {names[:4]}... but the problem has {family.x_space.names[:4]}..."
        )
    if stored is None:
        stored = StoredOptima.empty(family.theta_space.dim, family.x_space.dim)
    replay, record = (journal.replay(), journal.record) if journal is not None else ((), None)
    result = drive(meta_glis(embedding, settings, stored, theta), family, theta, settings.budget, seed=experiment_seed,
                   progress=progress, replay=replay, record=record)
    history = frame(result, family.x_space.names, method)
    best = best_row(history)
    zcols = [c for c in history.columns if c.startswith("z.")]
    return CalibrationResult(
        history=history,
        best_x=best[[f"x.{n}" for n in family.x_space.names]].to_numpy(dtype=float),
        best_f=float(best["f"]),
        best_z=best[zcols].to_numpy(dtype=float) if zcols else None,
    )


class CalibrationJournal:
    """The experiments of a calibration in progress, one fsynced journal line each (the run
    store's journal), so that an interrupted ``calib calibrate`` loses at most the experiment
    it was running: run again into the same directory, it replays them (Meta-GLIS is seeded and
    asks the same points again) and goes on. The first line is the calibration's key (model fit,
    settings, plant, seeds, family); a directory holding another calibration's journal is refused."""

    EVENT = "experiment"

    def __init__(self, out_dir: str | Path, key: Mapping[str, Any]):
        from calib.dataset.store import RunStore, describe_difference

        self.store = RunStore(out_dir, "calibration")
        self.key = json.loads(json.dumps(dict(key), sort_keys=True, default=str))
        header = {"event": "calibration", "key": self.key}
        entries = self.store.entries()
        if not entries:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            self.store.append(header)
            entries = [header]
        head = entries[0]
        if head.get("event") != "calibration":
            raise DataError(f"{self.store.journal} is not the journal of a calibration; use a new --out directory")
        diff = describe_difference(head.get("key", {}), self.key)
        if diff and not any(e.get("event") == self.EVENT for e in entries):
            # Stopped before its first experiment ended (a bad option, say): nothing to keep.
            self.store.journal.unlink()
            self.store.append(header)
            entries, diff = [header], ""
        if diff:
            raise DataError(f"{out_dir} holds an interrupted calibration with other inputs ({diff}); rerun its own "
                            "command to resume it, or use a new --out directory")
        self._done = [e for e in entries[1:] if e.get("event") == self.EVENT]

    def replay(self) -> list[tuple[np.ndarray, Outcome]]:
        """(x, outcome) of every experiment recorded so far, in order."""
        return [entry_outcome(e) for e in self._done]

    def record(self, x: np.ndarray, outcome: Outcome) -> None:
        self.store.append({"event": self.EVENT, **outcome_entry(x, outcome)})

    def close(self) -> None:
        """Once the run is saved, its history holds every experiment: the journal goes."""
        self.store.journal.unlink(missing_ok=True)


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
    guarantee: list[str] | None = None,
) -> None:
    """Write a calibration run directory (history, result with theta and best x, manifest)."""
    out = Path(out_dir)
    with DirLock(out, "calibration"):
        if (out / "manifest.json").is_file():
            raise DataError(f"{out} already holds a run; calibrations are never overwritten, use a new directory")
        tmp = temp_file(out, "history.parquet")
        result.history.to_parquet(tmp, index=False)
        os.replace(tmp, out / "history.parquet")
        write_json(out / "result.json", {**result.to_dict(), "x_names": family.x_space.names,
                                         "theta": dict(zip(family.theta_space.names, np.asarray(theta).tolist())),
                                         "guarantee": list(guarantee or [])})
        write_manifest(
            out,
            "calibration",
            settings=asdict(settings),
            seeds={"glis": settings.seed, "experiment": experiment_seed},
            problem=family.describe(),
            inputs={"model_dir": str(model_dir)},
            extra={"theta": np.asarray(theta).tolist(), "warning": warning},
        )


def theta_from_options(family: Family, values: Mapping[str, float] | None, vector: list[float] | None) -> np.ndarray:
    """theta from ``name=value`` pairs (others at the box centre) or a full vector."""
    space = family.theta_space
    if vector:
        if len(vector) != space.dim:
            raise ConfigError(f"the theta vector has {len(vector)} values; the family's theta has {space.dim} "
                              f"({', '.join(space.names)})")
        return space.check(np.asarray(vector, dtype=float), "theta")
    theta = (space.lower + space.upper) / 2
    for name, value in (values or {}).items():
        theta[space.index(name)] = float(value)
    return theta
