"""Validation over m new plants: latent calibration against full-space optimisation.

For each of m plants drawn from p(theta) with a seed the training never used, every method runs
on the same plant with the same experiment seed: the reference optimiser in x (differential
evolution with a large budget), GLIS in x, Meta-GLIS in the latent space and any baseline asked
for. The gaps Psi of each latent method against each other method give the empirical CDF and
the bound of Theorem 1 (:mod:`calib.bounds`).

Results are written per plant as atomic Parquet parts, so an interrupted validation continues
where it stopped when run again with the same settings.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from calib.calibrate import MetaGLISSettings, covered, fit_digest, meta_glis, model_settings, record_validation
from calib.bounds import gap_bound, minimum_validation_size, order_statistic_index, performance_gap
from calib.dataset.executors import Crash, run_tasks
from calib.dataset.plan import plant_seeds
from calib.errors import BoundError, ConfigError, DataError
from calib.history import ExperimentLog, frame as history_frame
from calib.dataset.store import INFLIGHT, RunStore
from calib.manifest import read_manifest, temp_file, write_json, write_manifest
from calib.problems import cached_family
from calib.problems.base import BaseFamily, Family
from calib.space import Space, fingerprint
from calib.stored import StoredOptima, load_stored

LATENT_PREFIX = "meta-glis"


@dataclass(frozen=True)
class ValidationSettings:
    """What a validation run does. Frozen; serialised into the manifest."""

    plants: int = 200
    """m, the number of validation plants drawn from p(theta) (the bound at alpha 0.1 and delta 0.05
    needs m >= 185)."""
    seed: int = 1000
    """Seed of the validation plants' theta draw; must differ from the training sweep's seed."""
    alpha: float = 0.1
    """1 - alpha is the probability level of the guarantee."""
    delta: float = 0.05
    """Confidence: the guarantee holds with probability at least 1 - delta over the validation set."""
    budget: int | None = None
    """Experiments per plant for latent methods (Meta-GLIS) and the meta-learning baselines
    (None: the model's Meta-GLIS budget)."""
    glis_budget: int | None = None
    """Experiments per plant for GLIS in x (None: ``budget``)."""
    reference: str = "de"
    """Name of the reference optimiser in x."""
    reference_budget: int = 4000
    """Experiments per plant for the reference optimiser (large: it stands in for the optimum)."""
    methods: tuple[str, ...] = ("meta-glis", "glis")
    """Methods besides the reference; see :data:`METHODS`."""
    n_initial: int | None = None
    """Initial latent points of Meta-GLIS (None: the model's)."""
    initial: str | None = None
    """Meta-GLIS's initial design: 'data', 'nearest' or 'lhs' (see MetaGLISSettings.initial; None:
    the model's); the method 'meta-glis-lhs' is the paper's Meta-GLIS (Latin hypercube, untransformed f)."""
    transform: str | None = None
    """What every GLIS here (in x and in z) interpolates: 'log' or 'none' (None: the model's)."""
    glis_n_initial: int | None = None
    """Initial design of GLIS in x, warm start included (None: GLIS's default 2 n)."""
    delta_glis: float | None = None
    """GLIS exploration weight delta, for GLIS in x and in z (None: the model's)."""
    rbf_epsilon: float | None = None
    """GLIS RBF shape parameter, in x and in z (None: the model's)."""
    stages: str | None = None
    """Stages of Meta-GLIS (see MetaGLISSettings.stages; None: the model's). The methods
    'meta-glis:STAGES' run other stages side by side (the ablation)."""
    extra_models: tuple[str, ...] = ()
    """Further model directories searched in their latent spaces (``[how=]DIR``; method name ``how[DIR name]``)."""
    floor_budget: int = 20000
    """Experiments of differential evolution in a latent space for its floor (``floor=MODEL``)."""
    require_bound: bool = True
    """Refuse to start when m is too small for the bound at this alpha and delta."""
    outside: float = 0.0
    """If > 0, draw the plants outside the training box but within this fraction of each range
    beyond it (a generalisation check); 0 draws them from p(theta)."""
    meta_glis: dict | None = None
    """The Meta-GLIS settings this class has no field for (stage 1's length and patience, the local
    search's step...): the model's, filled in by :meth:`with_calibration` (None: the defaults)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", tuple(self.methods))
        object.__setattr__(self, "extra_models", tuple(str(e) for e in self.extra_models))
        if self.plants < 1:
            raise ConfigError(f"plants must be >= 1, got {self.plants}")
        unknown = [m for m in self.methods if m not in METHODS and not _staged_variant(m)]
        if unknown:
            raise ConfigError(f"unknown method(s) {unknown}; choose from {sorted(METHODS)}")
        if self.reference in self.methods:
            raise ConfigError(f"{self.reference!r} is the reference already; do not list it among the methods")
        extra_searches(self.extra_models)
        for name in ("budget", "glis_budget", "reference_budget"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.resolved:
            self.calibration()  # checks initial, transform, n_initial against budget

    @property
    def resolved(self) -> bool:
        """Whether every Meta-GLIS setting is given (else they come from the model)."""
        return None not in (self.budget, self.n_initial, self.initial, self.transform, self.delta_glis, self.rbf_epsilon,
                            self.stages)

    def with_calibration(self, model: MetaGLISSettings) -> "ValidationSettings":
        """These settings with the ones left None taken from the model's Meta-GLIS settings."""
        pick = lambda mine, theirs: theirs if mine is None else mine  # noqa: E731
        budget = pick(self.budget, model.budget)
        return replace(self, budget=budget, glis_budget=pick(self.glis_budget, budget),
                       n_initial=pick(self.n_initial, model.n_initial), initial=pick(self.initial, model.initial),
                       transform=pick(self.transform, model.transform), delta_glis=pick(self.delta_glis, model.delta),
                       rbf_epsilon=pick(self.rbf_epsilon, model.rbf_epsilon), stages=pick(self.stages, model.stages),
                       meta_glis=pick(self.meta_glis, _other_settings(model)))

    def calibration(self, seed: int = 0) -> MetaGLISSettings:
        """The Meta-GLIS settings this validation runs (the ones its bound covers)."""
        other = dict(self.meta_glis or {})
        if self.meta_glis is not None:
            other.setdefault("transfer_check", False)  # a validation started before the check had none
            other.setdefault("local_method", "cmaes")  # ... and one before local_method refined by CMA-ES
        return MetaGLISSettings(**other, budget=self.budget, n_initial=min(self.n_initial, self.budget),
                                initial=self.initial, transform=self.transform, delta=self.delta_glis,
                                rbf_epsilon=self.rbf_epsilon, seed=seed, stages=self.stages)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["methods"] = list(self.methods)
        d["extra_models"] = list(self.extra_models)
        if d["meta_glis"] is None:
            del d["meta_glis"]  # validations before the field existed keep their fingerprint
        return d


_OWN_SETTINGS = ("budget", "n_initial", "initial", "transform", "delta", "rbf_epsilon", "seed", "stages")
"""MetaGLISSettings fields a ValidationSettings has under its own name (delta: delta_glis)."""


def _other_settings(model: MetaGLISSettings) -> dict[str, Any]:
    return {k: v for k, v in asdict(model).items() if k not in _OWN_SETTINGS}


# --- methods ----------------------------------------------------------------------------------
@dataclass
class Context:
    """What a method may use for one plant."""

    family: Family
    theta: np.ndarray
    settings: ValidationSettings
    seed: int
    embedding: Any
    stored: StoredOptima
    extra: dict[str, Any] = field(default_factory=dict)


def _glis_x(ctx: Context, x0: np.ndarray | None = None):
    from calib.optim import make_optimizer

    sp = ctx.family.x_space
    n0 = ctx.settings.glis_n_initial
    if n0 is not None:
        n0 = min(n0, ctx.settings.glis_budget)
    return make_optimizer(
        "glis", sp.lower, sp.upper, seed=ctx.seed, x0=x0, n_initial=n0, delta=ctx.settings.delta_glis,
        eps=ctx.settings.rbf_epsilon, transform=ctx.settings.transform,
    )


def _meta_glis(ctx: Context, embedding: Any, paper: bool = False, stages: str | None = None):
    """Meta-GLIS with the validation's settings (``stages``: other stages, see calib.staged), or
    (``paper``) exactly as the paper has it: GLIS in the latent space from a Latin hypercube, on f."""
    settings = ctx.settings.calibration(ctx.seed)
    if paper:
        # The paper's GLIS keeps its fixed RBF width: calib's leave-one-out width is not theirs.
        settings = replace(settings, initial="lhs", transform="none", stages="latent")
        return meta_glis(embedding, settings, ctx.stored, ctx.theta, eps_selection="fixed")
    if stages is not None:
        settings = replace(settings, stages=stages)
    return meta_glis(embedding, settings, ctx.stored, ctx.theta)


STAGED_PREFIX = "meta-glis:"
"""Method 'meta-glis:STAGES' is Meta-GLIS with those stages (e.g. 'meta-glis:latent', calib's
Meta-GLIS before the stages; 'meta-glis:stored+latent'), for the ablation."""


def _staged_variant(name: str) -> str | None:
    """The stages of method ``name`` if it is 'meta-glis:STAGES' (checked), else None."""
    if not name.startswith(STAGED_PREFIX):
        return None
    from calib.staged import parse_stages

    return "+".join(parse_stages(name[len(STAGED_PREFIX):]))


def _stored(ctx: Context, nearest_only: bool = False):
    from calib.optim import make_optimizer

    points = ctx.stored.ordered_for(ctx.theta)
    if nearest_only:
        points = points[:1]
    sp = ctx.family.x_space
    return make_optimizer("stored", sp.lower, sp.upper, seed=ctx.seed, points=points)


def _cmaes(ctx: Context):
    from calib.optim import make_optimizer

    sp = ctx.family.x_space
    return make_optimizer("cmaes", sp.lower, sp.upper, seed=ctx.seed, x0=ctx.stored.mean())


def _glis_warm(ctx: Context):
    warm = ctx.family.warm_start
    if warm is None:
        raise ConfigError(f"problem {ctx.family.name!r} has no warm_start point for glis-warm")
    return _glis_x(ctx, x0=np.asarray(warm, dtype=float))


METHODS: dict[str, tuple[Callable[[Context], Any], str]] = {
    "meta-glis": (lambda ctx: _meta_glis(ctx, ctx.embedding), "budget"),
    "meta-glis-lhs": (lambda ctx: _meta_glis(ctx, ctx.embedding, paper=True), "budget"),
    "glis": (_glis_x, "glis_budget"),
    "glis-warm": (_glis_warm, "glis_budget"),
    "stored": (_stored, "budget"),
    "nearest": (lambda ctx: _stored(ctx, nearest_only=True), "one"),
    "cmaes": (_cmaes, "budget"),
}
"""Method name -> (builder of an ask/tell optimiser for one plant, which budget it uses)."""


# --- one plant --------------------------------------------------------------------------------
@lru_cache(maxsize=4)
def _load_embedding(model_dir: str):
    from calib.embed import load_embedding

    return load_embedding(model_dir)


class LatentFamily(BaseFamily):
    """The family seen through a decoder: x_space is [0, 1]^n_z and f(z) = f(D(z); theta).

    Lets any optimiser of x (including vectorised differential evolution) search a latent space.
    """

    def __init__(self, family: Family, embedding: Any):
        self.family, self.embedding = family, embedding
        nz = int(embedding.latent_dim)
        self.name = f"{family.name} in z"
        self.x_space = Space.box([f"z{i}" for i in range(nz)], np.zeros(nz), np.ones(nz))
        self.theta_space = family.theta_space
        self.failure_value = family.failure_value
        self.vectorised = family.vectorised

    def values(self, Z: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return self.family.values(self.embedding.decode(np.atleast_2d(Z)), theta)

    def evaluate(self, z: np.ndarray, theta: np.ndarray, seed: int = 0):
        return self.family.evaluate(self.embedding.decode(np.asarray(z, dtype=float)[None, :])[0], theta, seed)


def run_plant(task: Mapping[str, Any]) -> pd.DataFrame:
    """Run every method on one plant; returns the history rows of all methods."""
    raw = dict(task["settings"])
    settings = ValidationSettings(**{**raw, "methods": tuple(raw["methods"]), "extra_models": tuple(raw["extra_models"])})
    family = cached_family(task["spec"])
    theta = np.asarray(task["theta"], dtype=float)
    seed = plant_seeds(settings.seed, task["plant"])[0]
    if task.get("dataset_dir"):
        stored = load_stored(task["dataset_dir"], task["spec"])
    else:
        stored = StoredOptima.empty(family.theta_space.dim, family.x_space.dim)
    ctx = Context(family, theta, settings, seed, _load_embedding(task["model_dir"]), stored)
    beat = _Experiments(task.get("progress_file", ""))
    done = _FinishedMethods(task.get("inflight_dir", ""), beat)
    if settings.reference == "glis":
        # GLIS in x as the reference gets the same settings as the "glis" method would.
        frames = [done(lambda log: _run(lambda: _glis_x(ctx), family, theta, settings.reference_budget, seed, "glis",
                                        beat, log))]
    else:
        frames = [done(lambda log: _run(lambda: _optimizer(settings.reference, family.x_space, seed), family, theta,
                                        settings.reference_budget, seed, settings.reference, beat, log))]
    for name in settings.methods:
        variant = _staged_variant(name)
        builder, which = METHODS[name] if variant is None else (
            lambda ctx, v=variant: _meta_glis(ctx, ctx.embedding, stages=v), "budget")
        budget = 1 if which == "one" else getattr(settings, which)
        if name in ("stored", "nearest", "cmaes") and len(stored) == 0:
            raise DataError(f"method {name!r} needs the training dataset, which the model does not name")
        if name == "stored" or variant == "stored":
            budget = min(budget, len(stored))
        frames.append(done(lambda log: _run(lambda: builder(ctx), family, theta, budget, seed, name, beat, log)))
    for how, path, label in extra_searches(settings.extra_models):
        emb = _load_embedding(path)
        if how == LATENT_PREFIX:
            # Another latent space is compared by its search alone (the stages add the same
            # stored optima and local search to any of them).
            frames.append(done(lambda log: _run(lambda: _meta_glis(ctx, emb, stages="latent"), family, theta,
                                                settings.budget, seed, label, beat, log)))
            continue
        frames.append(done(lambda log: _latent_search(how, emb, family, theta, settings, seed, label, beat, log)))
    for frame in frames:
        frame.insert(0, "plant", int(task["plant"]))
    history = pd.concat(frames, ignore_index=True)
    if family.closed_loop:
        history.attrs["trajectories"] = best_trajectories(family, theta, seed, history, int(task["plant"]))
    return history


LATENT_SEARCHES = ("meta-glis", "floor", "nelder-mead", "de", "cmaes", "random")
"""How an extra model's latent space is searched (``how=MODEL_DIR``; ``floor``: DE with a large budget)."""


def extra_searches(entries: tuple[str, ...]) -> list[tuple[str, str, str]]:
    """(how, model directory, method label) of each extra model entry ``[how=]DIR``. A label names
    the model by its directory, so two models of one kind never share a label (nor a history)."""
    out = []
    for entry in entries:
        how, _, path = entry.rpartition("=")
        how = how or LATENT_PREFIX
        if how not in LATENT_SEARCHES:
            raise ConfigError(f"unknown latent search {how!r} in extra model {entry!r}; use one of {LATENT_SEARCHES}")
        out.append((how, path, f"{how}[{Path(path).name}]"))
    labels = [label for _, _, label in out]
    dupes = sorted({label for label in labels if labels.count(label) > 1})
    if dupes:
        raise ConfigError(f"extra models {dupes} would share a label: give the model directories distinct names")
    return out


TRAJECTORY_POINTS = 800
"""Most samples kept per stored trajectory (report plots; keeps pages small)."""


def best_trajectories(family: Any, theta: np.ndarray, seed: int, history: pd.DataFrame, plant: int) -> pd.DataFrame:
    """Re-run each method's best x on the plant (same experiment seed) and keep the trajectories.

    The re-runs go through the driver's classification too: one that fails leaves its method
    without a trajectory (the experiment itself is already in the history), a configuration
    error stops the validation."""
    from calib.optim.base import experiment

    names = [f"x.{n}" for n in family.x_space.names]
    frames = []
    for method, h in history.groupby("method", sort=True):
        ok = h[h["ok"]]
        best = (ok if len(ok) else h).sort_values("f", kind="stable").iloc[0]
        runs: list[Any] = []
        experiment(lambda: runs.append(family.experiment(best[names].to_numpy(float), theta, seed)) or 0.0)
        if not runs:
            continue
        res = runs[0]
        cols = res.columns(family.output_names, family.input_names)
        n = len(cols["t"])
        keep = np.unique(np.linspace(0, n - 1, min(n, TRAJECTORY_POINTS)).round().astype(int)) if n else np.arange(0)
        signals = ["t", *family.output_names, *(f"{y}_ref" for y in family.output_names), *family.input_names]
        frame = pd.DataFrame({k: np.asarray(cols[k])[keep] for k in signals})
        frame.insert(0, "method", method)
        frame.insert(0, "plant", plant)
        frame["ok"] = not res.cost.get("stop_reason")
        frame["J"] = res.J
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _optimizer(name: str, space: Space, seed: int):
    from calib.optim import make_optimizer

    return make_optimizer(name, space.lower, space.upper, seed=seed)


class _Experiments:
    """Experiments a plant has run over all its methods, written to its heartbeat file as the
    sweep's plants do (live progress only: the driver reads the files about once a second)."""

    def __init__(self, path: str):
        from calib.dataset.task import Heartbeat

        self.before, self._beat = 0, Heartbeat(path)
        self._beat(0)

    def __call__(self, n: int) -> None:
        """``n`` experiments of the method running now."""
        self._beat(self.before + n)

    def finished(self, n: int) -> None:
        self.before += n
        self._beat(self.before)


class _FinishedMethods:
    """The methods a validation plant has finished, and the experiments of the one it is running,
    kept in ``inflight_dir`` (``RUN_DIR/.inflight/plant-N-KEY``) until the plant's part is written: a
    validation interrupted in the middle of a plant resumes it from there (each method is seeded
    by the plant alone, so a method's result does not depend on the ones run before it)."""

    def __init__(self, directory: str, beat: _Experiments):
        self.dir, self.beat, self.k = (Path(directory) if directory else None), beat, 0

    def __call__(self, compute: Callable[[ExperimentLog], pd.DataFrame]) -> pd.DataFrame:
        k, self.k = self.k, self.k + 1
        if self.dir is None:
            return compute(ExperimentLog(None))
        part = self.dir / f"method-{k:02d}.parquet"
        if part.is_file():
            try:
                frame = pd.read_parquet(part)
            except (OSError, ValueError):  # unreadable (a damaged disk): the method runs again
                part.unlink(missing_ok=True)
            else:
                self.beat.finished(int(frame["eval"].max()) + 1 if len(frame) else 0)
                return frame
        log = ExperimentLog(self.dir / f"method-{k:02d}.jsonl", {"inflight": self.dir.name, "method": k})
        frame = compute(log)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            tmp = temp_file(self.dir, part.name)
            frame.to_parquet(tmp, index=False)
            os.replace(tmp, part)
            log.discard()
        except OSError:
            self.dir = None  # a worker that cannot reach the run directory keeps nothing in flight
        return frame


def _latent_search(how: str, emb: Any, family: Family, theta: np.ndarray, settings: ValidationSettings, seed: int,
                   label: str, beat: _Experiments, log: ExperimentLog) -> pd.DataFrame:
    """An extra model's latent space searched by an optimiser of x (``how``), as history rows in x and z."""
    budget = settings.floor_budget if how == "floor" else settings.budget
    latent = LatentFamily(family, emb)
    frame = _run(lambda: _optimizer("de" if how == "floor" else how, latent.x_space, seed), latent, theta, budget,
                 seed, label, beat, log)
    Z = frame[[c for c in frame.columns if c.startswith("x.")]].to_numpy(float)
    X = emb.decode(Z)
    frame = frame.drop(columns=[c for c in frame.columns if c.startswith("x.")])
    for j, z in enumerate(Z.T):
        frame[f"z.{j}"] = z
    for j, n in enumerate(family.x_space.names):
        frame[f"x.{n}"] = X[:, j]
    return frame


def planned_experiments(settings: ValidationSettings, stored: int) -> int:
    """Experiments one plant runs over the reference, the methods and the extra searches, when
    none stops early; ``stored`` is the number of training plants' stored optima."""
    total = int(settings.reference_budget)
    for name in settings.methods:
        variant = _staged_variant(name)
        which = "budget" if variant is not None else METHODS[name][1]
        budget = 1 if which == "one" else int(getattr(settings, which))
        if name == "stored" or variant == "stored":
            budget = min(budget, stored)
        total += budget
    for how, _, _ in extra_searches(settings.extra_models):
        total += int(settings.floor_budget if how == "floor" else settings.budget)
    return total


def _run(build: Callable[[], Any], family: Family, theta: np.ndarray, budget: int, seed: int, label: str,
         beat: _Experiments | None = None, log: ExperimentLog | None = None) -> pd.DataFrame:
    """One method (the optimiser ``build()`` returns) on one plant through the evaluation driver,
    as history rows; resumed from and recorded in ``log``."""
    t0 = time.perf_counter()
    log = ExperimentLog(None) if log is None else log
    result = log.drive(build, family, theta, budget, seed=seed, progress=beat)
    if beat:
        beat.finished(len(result.F))
    frame = history_frame(result, family.x_space.names, label)
    # A resumed method ran its replayed experiments in an earlier session: count their time.
    frame["method_seconds"] = time.perf_counter() - t0 + log.replayed_seconds
    if len(frame) > KEEP_ALL_ROWS:
        # A reference run of 200,000 experiments would store 30 MB per plant: keep the experiments
        # that improved the best value, the failures and the last one.
        improved = np.r_[True, np.diff(frame["best_so_far"].to_numpy()) < 0]
        keep = improved | ~frame["ok"].to_numpy()
        keep[-1] = True
        frame = frame[keep].reset_index(drop=True)
    return frame


KEEP_ALL_ROWS = 5000
"""Driven runs longer than this store only their improving (and failed) experiments."""


# --- the whole validation ---------------------------------------------------------------------
def validate(
    model_dir: str | Path,
    out_dir: str | Path,
    settings: ValidationSettings = ValidationSettings(),
    *,
    problem: Mapping[str, Any] | None = None,
    dataset_dir: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    thetas: np.ndarray | None = None,
) -> dict[str, Any]:
    """Run (or resume) a validation and write it to ``out_dir``; returns the bounds.

    ``progress(done, total)`` counts experiments over all plants and methods (finished plants and
    those in flight), called as plants finish and about once a second while they run.

    Plants run on ``workers`` local processes, or on a Dask cluster (``scheduler`` address or
    ``dask_workers`` local workers; the model and dataset directories must be readable there).
    A plant whose worker process dies on every attempt is reported after the others are saved
    (DataError); rerunning the same command retries it.
    """
    if settings.require_bound and "meta-glis" not in settings.methods:
        raise ConfigError(f"the bound is about meta-glis, which the methods {list(settings.methods)} leave out; add it, "
                          "or --no-bound (require_bound=False) to compare those methods without a bound")
    if settings.require_bound and order_statistic_index(settings.plants, settings.alpha, settings.delta) > settings.plants:
        need = minimum_validation_size(settings.alpha, settings.delta)
        raise BoundError(
            f"m = {settings.plants} validation plants cannot give the bound at alpha = {settings.alpha}, "
            f"delta = {settings.delta}: k* would exceed m; use at least m = {need} plants (or a larger alpha), "
            "or --no-bound (require_bound=False) to compare the methods without a bound"
        )
    store = RunStore(out_dir, "validation")
    store.lock()
    try:
        return _validate(store, model_dir, settings, problem, dataset_dir, workers, scheduler, dask_workers, progress,
                         thetas)
    finally:
        store.unlock()


def _validate(store, model_dir, settings, problem, dataset_dir, workers, scheduler, dask_workers, progress, thetas):
    model_dir = Path(model_dir)
    model_manifest = read_manifest(model_dir, "model")
    # The bound is about the settings calibrate runs: by default the ones stored with the model.
    settings = settings.with_calibration(model_settings(model_dir))
    spec = dict(problem or model_manifest.spec)
    if not spec:
        raise DataError(f"{model_dir} does not record its problem; pass --problem")
    family = cached_family(spec)
    if dataset_dir is None:
        dataset_dir = model_manifest.dataset_dir
    if dataset_dir is not None and not Path(dataset_dir).is_dir():
        dataset_dir = None
    if dataset_dir is not None:
        ds_manifest = read_manifest(dataset_dir, "dataset")
        seeds = ds_manifest.seeds
        train_seed = seeds.get("sweep", seeds.get("seed"))
        if train_seed is not None and int(train_seed) == settings.seed and thetas is None:
            raise ConfigError(
                f"validation seed {settings.seed} equals the training sweep's seed: the validation plants "
                "would be the training plants; choose another --seed"
            )
    # Methods the family or the model cannot serve are refused before any experiment runs.
    if "glis-warm" in settings.methods and family.warm_start is None:
        raise ConfigError(f"problem {family.name!r} has no warm_start point for glis-warm")
    needs_data = sorted({"stored", "nearest", "cmaes"} & set(settings.methods))
    staged = [settings.stages] + [v for v in map(_staged_variant, settings.methods) if v is not None]
    if any("stored" in v.split("+") for v in staged) and dataset_dir is None:
        needs_data.append("Meta-GLIS with the stored-optima stage")
    elif settings.initial != "lhs" and dataset_dir is None:
        needs_data.append(f"Meta-GLIS with initial design {settings.initial!r}")
    if needs_data and dataset_dir is None:
        raise DataError(f"method(s) {needs_data} need the training dataset, which the model does not name; pass it")
    if thetas is None and settings.outside > 0:
        thetas = sample_outside(family.theta_space, settings.plants, settings.seed, settings.outside)
    elif thetas is None:
        thetas = family.sample_theta(settings.plants, settings.seed)
    thetas = family.theta_space.check(np.atleast_2d(thetas), "theta", outside="allow")
    if len(thetas) != settings.plants:
        raise ConfigError(f"{len(thetas)} theta rows given for {settings.plants} plants")

    out = store.run_dir
    parts = store.parts
    from calib.problems.contained import identity

    key = fingerprint({"settings": settings.to_dict(), "spec": identity(spec), "model": str(model_dir.resolve()), "thetas": thetas.tolist()})
    model_sha = _model_sha256(model_dir)
    manifest_path = out / "manifest.json"
    if manifest_path.is_file():
        old = read_manifest(out, "validation")
        if old.get("fingerprint") != key:
            diffs = [k for k in settings.to_dict() if old.get("settings", {}).get(k) != settings.to_dict()[k]]
            what = f"settings differ in {diffs}" if diffs else "the problem, model or plants differ"
            raise ConfigError(f"{out} holds another validation ({what}); use a new --out directory")
        started_with = old.get("inputs", {}).get("model_sha256")
        if started_with is not None and started_with != model_sha:
            raise ConfigError(
                f"{out} holds a validation of another fit of the model in {model_dir} (the model was refitted "
                f"since, its files changed): use a new --out directory, or remove {out} to validate the new fit"
            )
    store.ensure_writable()
    write_manifest(
        out,
        "validation",
        settings=settings.to_dict(),
        seeds={"plants": settings.seed},
        problem=family.describe(),
        inputs={"model_dir": str(model_dir), "dataset_dir": None if dataset_dir is None else str(dataset_dir),
                "model_sha256": model_sha},
        extra={"fingerprint": key, "reference": settings.reference, "covers": covered(settings.calibration())},
    )
    plants = pd.DataFrame({"plant": np.arange(settings.plants)})
    for j, name in enumerate(family.theta_space.names):
        plants[f"theta.{name}"] = thetas[:, j]
    plants.to_parquet(out / "plants.parquet", index=False)

    todo = [i for i in range(settings.plants) if not (parts / f"plant-{i:05d}.parquet").is_file()]
    # A plant's methods in flight are kept under the validation's key and the model's files: the
    # directory of another validation (a worker's own disk, say) is never taken for this one.
    inflight = fingerprint({"validation": key, "model_sha256": model_sha})
    for stale in (out / INFLIGHT).glob("plant-*"):
        if not stale.name.endswith(f"-{inflight}"):
            shutil.rmtree(stale, ignore_errors=True)
    live = store.progress_dir()
    tasks = [
        {"plant": i, "theta": thetas[i].tolist(), "spec": spec, "settings": settings.to_dict(), "model_dir": str(model_dir),
         "dataset_dir": None if dataset_dir is None else str(dataset_dir), "progress_file": str(live / f"plant-{i}"),
         "inflight_dir": str(out / INFLIGHT / f"plant-{i:05d}-{inflight}")}
        for i in todo
    ]
    # Progress counts experiments (a plant of a cart-pole validation runs for minutes): finished
    # plants count their planned experiments, plants in flight what their heartbeat file says.
    caps = any(m == "stored" or _staged_variant(m) == "stored" for m in settings.methods)
    per_plant = planned_experiments(settings, len(load_stored(dataset_dir, spec)) if caps and dataset_dir else 0)
    total = settings.plants * per_plant
    done = settings.plants - len(todo)

    def report() -> None:
        if progress:
            from calib.dataset.sweep import _running

            progress(min(done * per_plant + _running(live), total), total)

    report()
    crashed: dict[int, str] = {}
    for task, frame in run_tasks(tasks, run_plant, _plant_number, workers=workers, scheduler=scheduler,
                                 dask_workers=dask_workers, on_tick=report):
        plant = int(task["plant"])
        Path(task["progress_file"]).unlink(missing_ok=True)
        if isinstance(frame, Crash):
            crashed[plant] = frame.reason
            store.append({"event": "crashed", "instance": plant, "reason": frame.reason})
            continue
        traj = frame.attrs.pop("trajectories", None)
        if traj is not None and len(traj):
            store.write_part(plant, traj, f"traj-{plant:05d}.parquet")
        # The part is the record of a finished plant (validations of calib 0.1 have no journal).
        store.write_part(plant, frame, f"plant-{plant:05d}.parquet")
        store.append({"event": "plant", "instance": plant, "rows": int(len(frame)),
                      "failed_evaluations": int((~frame["ok"].astype(bool)).sum())})
        shutil.rmtree(task["inflight_dir"], ignore_errors=True)
        done += 1
        report()
    if crashed:
        first = min(crashed)
        raise DataError(
            f"validation plant(s) {sorted(crashed)} crashed their worker process (plant {first}: {crashed[first]}); "
            f"the other plants are saved in {out}: rerun the same command to retry"
        )
    return summarise(out)


def sample_outside(space: Space, n: int, seed: int, fraction: float) -> np.ndarray:
    """Uniform draws from the box widened by ``fraction`` on each side, minus the box itself."""
    wide = space.widened(fraction)
    rng = np.random.default_rng(seed)
    out = np.empty((0, space.dim))
    while len(out) < n:
        cand = wide.sample(4 * n + 16, rng)
        out = np.vstack([out, cand[~space.contains(cand)]])
    return out[:n]


def _model_sha256(model_dir: Path) -> str:
    """Checksum of a model's fitted content (model.json, weights, its Meta-GLIS settings; not its
    manifest nor the list of its validations)."""
    from calib.calibrate import VALIDATIONS
    from calib.manifest import files_sha256

    return files_sha256(model_dir, exclude=("manifest.json", VALIDATIONS))


def _plant_number(task: Mapping[str, Any]) -> int:
    return int(task["plant"])


def load_history(run_dir: str | Path) -> pd.DataFrame:
    parts = sorted((Path(run_dir) / "parts").glob("plant-*.parquet"))
    if not parts:
        raise DataError(f"{run_dir} has no finished validation plants yet")
    return pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)


def summarise(run_dir: str | Path) -> dict[str, Any]:
    """Write history.parquet, final.parquet and bounds.json from the finished parts."""
    out = Path(run_dir)
    manifest = read_manifest(out, "validation")
    s = manifest.settings
    history = load_history(out)
    history.to_parquet(out / "history.parquet", index=False)
    traj_parts = sorted((out / "parts").glob("traj-*.parquet"))
    if traj_parts:
        pd.concat([pd.read_parquet(p) for p in traj_parts], ignore_index=True).to_parquet(out / "trajectories.parquet", index=False)
    final = (
        history.groupby(["plant", "method"], sort=True)
        .agg(best_f=("best_so_far", "min"), evals=("eval", lambda v: int(v.max()) + 1), failures=("ok", lambda v: int((~v).sum())),
             seconds=("method_seconds", "first"))
        .reset_index()
    )
    final.to_parquet(out / "final.parquet", index=False)
    wide = final.pivot(index="plant", columns="method", values="best_f")
    latent = [m for m in wide.columns if str(m).startswith(LATENT_PREFIX)]
    others = [m for m in wide.columns if m not in latent]
    bounds: dict[str, Any] = {}
    for lm in latent:
        for om in others:
            pair = wide[[lm, om]].dropna()
            psi = performance_gap(pair[lm].to_numpy(), pair[om].to_numpy())
            entry: dict[str, Any] = {"latent": lm, "against": om, "psi": psi.tolist(), "plants": pair.index.tolist()}
            try:
                entry["bound"] = gap_bound(psi, s["alpha"], s["delta"]).to_dict()
                entry["error"] = None
            except BoundError as exc:
                entry["bound"] = None
                entry["error"] = str(exc)
            bounds[f"{lm} vs {om}"] = entry
    write_json(out / "bounds.json", bounds)
    model_dir = manifest.model_dir
    if model_dir and Path(model_dir).is_dir() and manifest.get("covers") is not None:
        record_validation(model_dir, {
            "validation": str(out.resolve()), "covers": manifest["covers"], "m": int(len(wide)),
            "fit": fit_digest(model_dir),
            "alpha": s["alpha"], "delta": s["delta"], "model_sha256": manifest.inputs.get("model_sha256"),
            "bounds": {name: (e["bound"] or {}).get("bound") for name, e in bounds.items()},
        })
    return bounds


REPORT_BUDGETS = (5, 10, 20, 30, 50, 100)
"""Budgets at which :func:`results` reads each method's best value (those within its budget)."""


def report_budgets(longest: int) -> list[int]:
    """:data:`REPORT_BUDGETS` below ``longest``, and ``longest`` itself (none for 0)."""
    return sorted({b for b in REPORT_BUDGETS if b < longest} | ({int(longest)} if longest else set()))


def reference_is_baseline(history: pd.DataFrame, settings: Mapping[str, Any], short: int = 0) -> bool:
    """Whether the validation's reference run is compared like any other method: when it is no
    longer than the methods' own budgets (the demo's GLIS in x at 30). A far longer reference
    stands in for the optimum and is no baseline. ``short``: a further budget the methods ran."""
    ref = history[history["method"] == settings["reference"]]
    if ref.empty:
        return False
    longest = max(int(settings.get("budget") or 0), int(settings.get("glis_budget") or 0), int(short))
    return int(ref["eval"].max()) + 1 <= longest


def results(run_dir: str | Path, method: str = "meta-glis", seed: int = 0) -> tuple[pd.DataFrame, list[Any]]:
    """(mean best value per method (rows) and budget (columns), ``method`` against the best other
    method at each budget: :func:`calib.compare.against_best_baseline`, paired over plants).

    A reference far longer than the methods (standing in for the optimum) is a column of its
    own, read at its final value, and never the baseline; one of the methods' own budget is a
    method like the others (:func:`reference_is_baseline`)."""
    from calib.compare import against_best_baseline, best_at

    out = Path(run_dir)
    settings = read_manifest(out, "validation")["settings"]
    reference = settings["reference"]
    history = load_history(out)
    peer = reference_is_baseline(history, settings)
    runs = history if peer else history[history["method"] != reference]
    # The methods' budgets (a latent floor's long search is read at them too).
    longest = max(int(settings.get("budget") or 0), int(settings.get("glis_budget") or 0))
    budgets = report_budgets(longest)
    table = pd.DataFrame({b: best_at(runs, b).mean() for b in budgets})
    table.columns = [str(b) for b in budgets]
    ref = history[history["method"] == reference]
    if len(ref) and not peer:
        table.loc[reference] = np.nan
        table.loc[reference, str(budgets[-1]) if budgets else "final"] = ref.groupby("plant")["best_so_far"].min().mean()
    comparisons = against_best_baseline(runs, method, budgets, seed=seed) if method in set(runs["method"]) else []
    return table, comparisons
