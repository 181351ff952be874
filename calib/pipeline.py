"""The pipeline as functions: ``calib.sweep``, ``calib.train``, ``calib.calibrate_plant``,
``calib.validate_model``, ``calib.render_report``.

One convention for every stage: inputs are run directories (a path, or the result object of the
stage that wrote it), settings are the stage's settings object or a mapping of its fields
(unknown keys rejected), and each returns a result object whose ``path`` is the run directory
it wrote. The CLI commands call these functions.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from calib.calibrate import (
    CalibrationResult,
    MetaGLISSettings,
    changed_settings,
    guarantee_lines,
    model_settings,
    needs_stored,
    save_model_settings,
)
from calib.errors import ConfigError, DataError
from calib.manifest import read_manifest
from calib.settings import settings_from_mapping

def run_path(run: Any) -> Path:
    """The directory of a path or of a result object."""
    return Path(run) if isinstance(run, (str, os.PathLike)) else Path(run.path)


def _settings(cls: type, value: Any, owner: str) -> Any:
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        return settings_from_mapping(cls, value, owner=owner)
    raise ConfigError(f"{owner} settings must be a {cls.__name__} or a mapping, got {type(value).__name__}")


def sweep(problem: Any, out: str | os.PathLike, *, plants: int | None = None, settings: Any = None,
          **options: Any):
    """Build (or resume) a meta-dataset: ``settings`` is a :class:`calib.dataset.SweepSettings` or
    a mapping of its fields; ``options`` go to :func:`calib.dataset.run_sweep` (plan, seed,
    problem_options, workers, ...). Returns its :class:`~calib.dataset.SweepSummary`."""
    from calib.dataset import SweepSettings, run_sweep

    return run_sweep(problem, out, n=plants, settings=_settings(SweepSettings, settings, "sweep"), **options)


@dataclass(frozen=True)
class Model:
    """A trained model directory."""

    path: Path
    embedding: Any
    report: dict[str, Any]
    """Final losses and reconstruction errors (also in model.json)."""
    calibration: MetaGLISSettings
    """The Meta-GLIS settings stored with the model: calibrate's defaults, validate's subject."""


def train(dataset: Any, out: str | os.PathLike, *, kind: str = "autoencoder", settings: Any = None,
          calibration: Any = None, callback: Any = None, start_plants: int = 8, workers: int | None = None,
          start_progress: Any = None) -> Model:
    """Fit an embedding of ``kind`` on a meta-dataset and save the model directory, with the
    Meta-GLIS settings (``calibration``: MetaGLISSettings or mapping) that travel with it.

    With stages 'auto' (the default) the model then chooses how Meta-GLIS starts: both starts
    run on ``start_plants`` selection plants of the dataset's family (calib.start; ``workers``
    processes, ``start_progress(done, total)`` counts their experiments) and the winner is
    stored in the model's settings. ``start_plants=0`` skips that: the model runs 'latent'."""
    from calib.embed.fit import train_model
    from calib.staged import AUTO

    cal = _settings(MetaGLISSettings, calibration, "meta-glis")
    if start_plants < 0:
        raise ConfigError(f"start_plants must be >= 0, got {start_plants}")
    dataset_dir = run_path(dataset)
    spec = read_manifest(dataset_dir, "dataset").spec if cal.stages == AUTO and start_plants else None
    if spec is not None:  # a family or dataset the start cannot use is an error before the fit, not after
        from calib.start import check_selection

        check_selection(dataset_dir, spec)
    emb, report = train_model(dataset_dir, out, kind=kind, settings=settings, callback=callback)
    from calib.start import START_FILE

    # A choice of an earlier fit is not this one's. Its finished selection plants stay: they are
    # keyed by the fit, so a rerun after an interruption (the same seeded fit) resumes from them.
    (Path(out) / START_FILE).unlink(missing_ok=True)
    save_model_settings(out, cal)
    if spec is not None:
        cal = replace(cal, stages=choose_model_start(out, dataset_dir, plants=start_plants, workers=workers,
                                                     progress=start_progress).stages)
    return Model(Path(out), emb, report, cal)


def finish_model_start(model: Any, dataset: Any = None, *, plants: int = 8, workers: int | None = None,
                       progress: Any = None) -> None:
    """Choose the start of a model left at stages 'auto' (trained without a choice, or
    interrupted while choosing it); nothing for a model that has one or ``plants=0``."""
    from calib.staged import AUTO

    if plants and model_settings(run_path(model)).stages == AUTO:
        choose_model_start(model, dataset, plants=plants, workers=workers, progress=progress)


def choose_model_start(model: Any, dataset: Any = None, *, plants: int = 8, workers: int | None = None,
                       progress: Any = None):
    """Choose how the model's Meta-GLIS starts (calib.start) and store it in the model's settings
    (the evidence in ``start.json``); ``dataset``: the model's by default. Returns the StartChoice."""
    from calib.manifest import write_json
    from calib.start import START_FILE, START_PARTS, choose_start

    model_dir = run_path(model)
    dataset_dir = run_path(dataset) if dataset is not None else read_manifest(model_dir, "model").dataset_dir
    if dataset_dir is None or not Path(dataset_dir).is_dir():
        raise DataError(f"choosing the start of {model_dir} needs its training dataset ({dataset_dir or 'none named'})")
    spec = read_manifest(dataset_dir, "dataset").spec
    cal = model_settings(model_dir)
    choice = choose_start(model_dir, dataset_dir, spec, cal, plants=plants, workers=workers, progress=progress)
    write_json(Path(model_dir) / START_FILE, choice.to_dict())
    save_model_settings(model_dir, replace(cal, stages=choice.stages))
    shutil.rmtree(Path(model_dir) / START_PARTS, ignore_errors=True)  # start.json holds them now
    return choice


@dataclass(frozen=True)
class Calibration:
    """A calibration run directory and what it found."""

    path: Path | None
    result: CalibrationResult
    theta: np.ndarray
    settings: MetaGLISSettings
    guarantee: list[str]
    """What the model's validations guarantee for these settings (or that none covers them)."""
    warning: str | None = None
    """Why the result deserves caution (theta outside the training distribution)."""

    @property
    def best_x(self) -> np.ndarray:
        return self.result.best_x

    @property
    def best_f(self) -> float:
        return self.result.best_f


def calibrate_plant(model: Any, theta: Mapping[str, float] | Sequence[float] | None = None,
                    out: str | os.PathLike | None = None, *, settings: Any = None, problem: Any = None,
                    problem_options: Mapping[str, Any] | None = None, dataset: Any = None,
                    experiment_seed: int = 0, progress: Any = None) -> Calibration:
    """Meta-GLIS on one plant of the model's family.

    ``theta``: the plant, a mapping name -> value (the others at the centre of the box) or the
    whole vector. ``settings``: changes to the model's Meta-GLIS settings (a mapping), or a whole
    MetaGLISSettings; the guarantee of a validation applies only to the settings it validated.
    ``out``: a new directory for the history, result and manifest (an existing calibration is
    never overwritten); each experiment is journaled there as it ends, and the same call after
    an interruption resumes from the journal. ``progress(n)`` after each experiment.
    """
    from calib.calibrate import CalibrationJournal, calibrate, fit_digest, save_calibration, theta_from_options
    from calib.manifest import DirLock
    from calib.embed import load_embedding
    from calib.problems import family_from
    from calib.stored import load_stored

    model_dir = run_path(model)
    manifest = read_manifest(model_dir, "model")
    if out is not None and (Path(out) / "manifest.json").is_file():
        raise DataError(f"{out} already holds a run (calibrations are never overwritten: their experiments "
                        "are real); use a new --out directory")
    base = model_settings(model_dir)
    cal = settings if isinstance(settings, MetaGLISSettings) else changed_settings(base, settings or {})
    spec = problem if problem is not None else manifest.spec
    if not spec:
        raise DataError(f"{model_dir} does not record its problem; pass a problem")
    family = family_from(spec, problem_options)
    if isinstance(theta, Mapping) or theta is None:
        th = theta_from_options(family, theta, None)
    else:
        th = theta_from_options(family, None, list(theta))
    stored = None
    if needs_stored(cal):
        dataset = run_path(dataset) if dataset is not None else manifest.dataset_dir
        if dataset is None or not Path(dataset).is_dir():
            what = "the stored-optima stage" if "stored" in cal.stages.split("+") else f"the initial design {cal.initial!r}"
            raise ConfigError(f"{what} needs the training dataset, and {dataset or 'none'} is not a directory; pass "
                              "the dataset, or use stages 'latent' with initial 'lhs'")
        stored = load_stored(dataset, family.spec)
    embedding = load_embedding(model_dir)
    lock = DirLock(out, "calibration") if out is not None else contextlib.nullcontext()
    with lock, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        journal = None if out is None else CalibrationJournal(out, {
            "model": fit_digest(model_dir), "settings": asdict(cal), "theta": th.tolist(),
            "experiment_seed": experiment_seed, "problem": family.spec})
        result = calibrate(family, th, embedding, cal, experiment_seed=experiment_seed, stored=stored,
                           training_theta=manifest.space("theta"), progress=progress, journal=journal)
    warning = next((str(w.message) for w in caught if "outside the box" in str(w.message)), None)
    for w in caught:
        warnings.warn(w.message, stacklevel=2)
    lines = guarantee_lines(model_dir, cal)
    if out is not None:
        save_calibration(out, result, family=family, theta=th, settings=cal, model_dir=model_dir,
                         experiment_seed=experiment_seed, warning=warning, guarantee=lines)
        journal.close()
    return Calibration(None if out is None else Path(out), result, th, cal, lines, warning)


@dataclass(frozen=True)
class Validation:
    """A validation run directory and its bounds."""

    path: Path
    bounds: dict[str, Any]
    covers: dict[str, Any]
    """The Meta-GLIS settings the bounds are about."""


def validate_model(model: Any, out: str | os.PathLike, settings: Any = None, **options: Any) -> Validation:
    """Validate a model on new plants (``settings``: ValidationSettings or a mapping of its
    fields; Meta-GLIS settings left out are the model's). ``options`` go to
    :func:`calib.validate.validate` (dataset_dir, workers, scheduler, progress, ...)."""
    from calib.validate import ValidationSettings, validate

    bounds = validate(run_path(model), out, _settings(ValidationSettings, settings, "validation"), **options)
    return Validation(Path(out), bounds, read_manifest(out, "validation")["covers"])


def render_report(run: Any, output: str | os.PathLike, title: str | None = None):
    """Render every run at or below ``run`` into one offline HTML page (stored results only)."""
    from calib.report import render_report as render

    return render(run_path(run), output, title=title)
