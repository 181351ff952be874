"""Calibration sessions for experiments that calib cannot run itself: ask, run it, tell.

A session is Meta-GLIS on a plant that only the user can run (the physical machine, or a
simulator calib does not drive). ``ask()`` proposes the next hyperparameters, the user runs the
experiment, ``tell()`` records its cost J, a measured trajectory (J computed with the family's
own cost) or a failure. Optuna's ``optuna ask``/``optuna tell`` is the model: every step goes
through the run directory, so the CLI and a notebook continue each other's session, and a
process may die between any two steps.

Layout of a session directory::

    RUN/manifest.json             kind "session": model, family, theta, settings, initial design
    RUN/journal.jsonl             one line per ask and per tell, appended and fsynced
    RUN/ask.json                  the point waiting for its result (gone once it is told)
    RUN/history.parquet           every told experiment, as ``calib calibrate`` writes it
    RUN/result.json               best so far
    RUN/training_optima.parquet   each training plant's best point (the report's reference)
    RUN/trajectories/trial-NNN.csv  measured trajectories told with --trajectory

A session runs the model's Meta-GLIS (its stages: the start ``calib train`` chose, as ``calib
calibrate`` runs it). The optimiser is never stored: it is rebuilt by replaying the journal.
Meta-GLIS is a seeded ask/tell object, so asking it again with the same told values proposes the
same points; each replayed point is checked against the journal, so a changed model or calib is
refused instead of silently continuing another search. The stored optima of stage 1 and the
initial latent design are computed once, when the session starts, and stored, so a later change
of the training dataset cannot change them.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd

from calib.calibrate import MetaGLISSettings, latent_design
from calib.errors import ConfigError, DataError
from calib.manifest import MANIFEST, read_manifest, write_json, write_manifest
from calib.measured import closed_loop, read_trajectory, trajectory_evaluation
from calib.problems.base import BaseFamily, Evaluation, Setting, settings_by_name
from calib.staged import StagedMetaGLIS, parse_stages, stage_one_points

KIND = "session"
ASK_FILE = "ask.json"
HISTORY = "history.parquet"
RESULT = "result.json"
TRAINING = "training_optima.parquet"
TRAJECTORIES = "trajectories"
METHOD = "meta-glis"
LOCK_WAIT = 10.0
"""Seconds an ask or tell waits for another process's ask or tell on the same session."""


@dataclass(frozen=True)
class Asked:
    """A point the session proposed: its trial number, x (optimiser units) and latent z."""

    trial: int
    x: np.ndarray
    z: np.ndarray | None
    stage: int | None = None
    """The staged Meta-GLIS's stage (1 stored, 2 latent, 3 local; None in older journals)."""


@dataclass(frozen=True)
class Told:
    """The result of one trial, as the session recorded it."""

    trial: int
    value: float
    """What Meta-GLIS was told: J, or the family's failure value for a failed experiment."""
    ok: bool
    reason: str
    source: str
    """How it was told: 'cost', 'trajectory' or 'failed'."""
    info: dict[str, Any]
    """Cost breakdown of a told trajectory (J_perf, J_calc, J_stop, stop_time, ...)."""
    trajectory: str | None = None
    """The session's copy of the measured trajectory, relative to the session directory."""


@dataclass(frozen=True)
class SessionStatus:
    """What ``calib status`` prints."""

    run_dir: Path
    told: list[Told]
    asked: list[Asked]
    pending: Asked | None
    budget: int
    best: Told | None
    guarantee: str


# --- the session --------------------------------------------------------------------------------
class Calibration:
    """A Meta-GLIS calibration session on a plant calib does not run, stored in ``out``.

    ``Calibration(model_dir, out=RUN, theta=...)`` starts a session, or continues the one in
    ``RUN`` if it was started with the same model and settings; ``Calibration.open(RUN)``
    continues whatever session ``RUN`` holds. Then::

        x = s.ask()                 # the same x until it is told
        s.tell(x, J)                # or s.tell(x, trajectory="measured.csv") / failed="reason"

    theta is optional: with it (known or estimated) the session runs the model's own Meta-GLIS
    settings, as ``calib calibrate`` does, and a theta outside the training distribution warns;
    without it whatever needs theta ('nearest' stored optima or initial design) takes all the
    training plants instead ('data').
    """

    def __init__(
        self,
        model_dir: str | Path,
        out: str | Path,
        *,
        theta: Sequence[float] | Mapping[str, float] | None = None,
        settings: MetaGLISSettings | None = None,
        problem: str | Mapping[str, Any] | None = None,
        problem_options: Mapping[str, Any] | None = None,
        dataset: str | Path | None = None,
        lock_wait: float = LOCK_WAIT,
    ):
        self.run_dir = Path(out)
        self.lock_wait = float(lock_wait)
        self.warning: str | None = None
        with self._locked():
            if (self.run_dir / MANIFEST).is_file():
                self._load()
                self._check_same(model_dir, theta, settings, problem, problem_options)
            else:
                self._start(model_dir, theta, settings, problem, problem_options, dataset)

    @classmethod
    def open(cls, run_dir: str | Path, *, lock_wait: float = LOCK_WAIT) -> "Calibration":
        """Continue the session stored in ``run_dir``."""
        self = cls.__new__(cls)
        self.run_dir = Path(run_dir)
        self.lock_wait = float(lock_wait)
        self.warning = None
        if not (self.run_dir / MANIFEST).is_file():
            raise DataError(f"{run_dir} holds no calibration session; start one with "
                            f"`calib calibrate MODEL -o {run_dir} --external`")
        self._load()
        return self

    # --- starting and loading ----------------------------------------------------------------
    def _start(self, model_dir, theta, settings, problem, problem_options, dataset) -> None:
        from calib.embed import load_embedding
        from calib.problems import resolve_family
        from calib.stored import load_stored

        if self.run_dir.exists() and any(p.name != ".lock" for p in self.run_dir.iterdir()):
            raise DataError(f"{self.run_dir} exists, is not empty and holds no session; use another -o directory")
        model_dir = Path(model_dir)
        model = read_manifest(model_dir, "model")
        spec = _family_spec(model, problem, problem_options)
        family = resolve_family(spec)
        embedding = load_embedding(model_dir)
        if list(embedding.x_space.names) != family.x_space.names:
            raise ConfigError(f"the model was trained on variables {embedding.x_space.names[:4]}... but the problem "
                              f"has {family.x_space.names[:4]}...")
        train_space = model.get("problem", {}).get("theta_space")
        th = None if theta is None else _theta_vector(family, theta)
        if settings is None:
            settings = session_settings(model_dir, {}, theta_known=th is not None)
        stages = parse_stages(settings.stages)
        if settings.initial == "nearest" and th is None:
            raise ConfigError("initial design 'nearest' needs the plant's theta; pass theta or use initial 'data'")
        if "stored" in stages and settings.stored_points == "nearest" and th is None:
            raise ConfigError("stored_points 'nearest' needs the plant's theta; pass theta or use stored_points 'data'")
        if th is not None:
            self.warning = outside_training(train_space, th)
            if self.warning:
                warnings.warn(self.warning, stacklevel=3)
        dataset = dataset or model.dataset_dir
        stored = None
        if dataset and Path(dataset).is_dir():
            stored = load_stored(dataset, family.spec)
        elif settings.initial != "lhs" or "stored" in stages:
            what = f"stages {settings.stages!r}" if "stored" in stages else f"initial design {settings.initial!r}"
            raise ConfigError(f"{what} needs the training dataset, and {dataset or 'none'} is not a directory; "
                              "pass dataset= (--dataset)")
        z0 = points = None
        if stored is not None:
            z0 = latent_design(embedding, stored, settings.n_initial, settings.initial, settings.seed, th)
            if "stored" in stages:
                points = stage_one_points(embedding, stored, settings, th)
        from calib.validate import _model_sha256

        self.run_dir.mkdir(parents=True, exist_ok=True)
        if stored is not None and stored.plants:
            frame = pd.DataFrame(stored.best_x[0], columns=[f"x.{n}" for n in family.x_space.names])
            frame.insert(0, "plant", np.arange(stored.plants))
            for j, name in enumerate(family.theta_space.names):
                frame[f"theta.{name}"] = stored.thetas[:, j]
            _write_parquet(frame, self.run_dir / TRAINING)
        describe = family.describe() if hasattr(family, "describe") else {"spec": family.spec}
        write_manifest(
            self.run_dir, KIND,
            settings=asdict(settings),
            seeds={"glis": settings.seed},
            problem=describe,
            inputs={"model_dir": str(model_dir.resolve()), "model_sha256": _model_sha256(model_dir),
                    "dataset_dir": None if not dataset else str(Path(dataset).resolve())},
            extra={"theta": None if th is None else th.tolist(), "warning": self.warning,
                   "initial_design": None if z0 is None else np.asarray(z0).tolist(),
                   "stored_points": None if points is None else np.asarray(points).tolist(),
                   "signals": _signals(family), "training_theta_space": train_space},
        )
        self._load()

    def _load(self) -> None:
        from calib.problems import resolve_family

        m = read_manifest(self.run_dir)
        if m.get("kind") != KIND:
            raise DataError(f"{self.run_dir} holds a {m.get('kind')!r} run, not a calibration session")
        self.manifest = m
        # A session started before the transfer check replays without it, and one started before
        # local_method refines by CMA-ES.
        self.settings = MetaGLISSettings(**{"transfer_check": False, "local_method": "cmaes", **m["settings"]})
        self.model_dir = Path(m["inputs"]["model_dir"])
        self.theta = None if m.get("theta") is None else np.asarray(m["theta"], dtype=float)
        self.family = resolve_family(m["problem"]["spec"])
        self.names = self.family.x_space.names
        self.warning = self.warning or m.get("warning")
        self._opt: StagedMetaGLIS | None = None
        self._opt_told = 0
        self._opt_pending = False

    def _check_same(self, model_dir, theta, settings, problem, problem_options) -> None:
        """A second start with the same arguments continues the session; others are refused."""
        same_model = Path(model_dir).resolve() == self.model_dir.resolve()
        th = None if theta is None else _theta_vector(self.family, theta)
        same_theta = (th is None and self.theta is None) or (
            th is not None and self.theta is not None and np.array_equal(th, self.theta))
        same_settings = settings is None or asdict(settings) == asdict(self.settings)
        same_problem = problem is None and not problem_options
        if not (same_model and same_theta and same_settings and same_problem):
            what = [w for w, ok in (("model", same_model), ("theta", same_theta), ("settings", same_settings),
                                    ("problem", same_problem)) if not ok]
            raise DataError(f"{self.run_dir} holds a session with another {', '.join(what)}; continue it with "
                            f"`calib ask {self.run_dir}` or use another -o directory")

    # --- the store ---------------------------------------------------------------------------
    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        """Hold the session's lock for one step. An flock on RUN/.lock, as a sweep's RunStore
        holds its directory: the kernel releases it when the process dies, so a killed step never
        leaves a stale lock. A second process waits up to ``lock_wait`` seconds, then is refused."""
        import fcntl
        import os

        from calib.dataset.store import LOCK, RunStore

        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.run_dir / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise DataError(f"session directory {self.run_dir} is not writable: {exc.strerror or exc}") from None
        try:
            deadline = time.monotonic() + self.lock_wait
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                        raise DataError(f"another process ({holder}) is using the session in {self.run_dir} (an ask "
                                        "or tell is running); wait for it to finish and try again") from None
                    time.sleep(0.05)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self._store = RunStore(self.run_dir)  # its journal: append-only, fsynced, torn lines skipped
            yield
        finally:
            os.close(fd)  # closing the descriptor releases the flock

    def _events(self) -> tuple[list[Asked], list[Told]]:
        asked: list[Asked] = []
        told: list[Told] = []
        for e in self._store.entries():
            if e.get("event") == "ask":
                asked.append(Asked(int(e["trial"]), np.asarray(e["x"], dtype=float),
                                   None if e.get("z") is None else np.asarray(e["z"], dtype=float),
                                   None if e.get("stage") is None else int(e["stage"])))
            elif e.get("event") == "tell":
                told.append(Told(int(e["trial"]), _float(e["value"]), bool(e["ok"]), str(e.get("reason", "")),
                                 str(e["source"]), dict(e.get("info") or {}), e.get("trajectory")))
        for k, t in enumerate(told):
            if t.trial != k or k >= len(asked) or asked[k].trial != k:
                raise DataError(f"{self._store.journal} is inconsistent at trial {k}; it was edited by hand")
        return asked, told

    def _read(self) -> tuple[list[Asked], list[Told]]:
        with self._locked():
            return self._events()

    # --- ask -----------------------------------------------------------------------------------
    def ask(self) -> np.ndarray:
        """The next point to try (x in optimiser units); the same point until it is told."""
        return self.ask_trial().x.copy()

    def ask_trial(self) -> Asked:
        with self._locked():
            asked, told = self._events()
            if told:  # a process killed between a tell's journal line and its history left it behind
                self._write_history(asked, told)
            if len(asked) > len(told):
                pending = asked[len(told)]
            else:
                if len(told) >= self.settings.budget:
                    best = _best(told)
                    raise ConfigError(
                        f"the session's budget of {self.settings.budget} experiments is spent"
                        + (f"; the best is trial {best.trial} with J = {best.value:.6g}" if best else "")
                        + "; see `calib status`")
                try:
                    pending = self._propose(asked, told)
                    self._store.append({"event": "ask", "trial": pending.trial, "x": pending.x.tolist(),
                                        "z": None if pending.z is None else pending.z.tolist(),
                                        "stage": pending.stage,
                                        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
                except BaseException:
                    self._opt = None  # its ask is not in the journal: rebuild it from the journal next time
                    raise
            write_json(self.run_dir / ASK_FILE, self.ask_record(pending))
            return pending

    def _propose(self, asked: list[Asked], told: list[Told]) -> Asked:
        opt = self._replayed(asked, told)
        x = self.family.x_space.clip(np.asarray(opt.ask(), dtype=float))
        self._opt_pending = True
        return Asked(len(told), x, opt.pending_z, opt.pending_stage)

    def _replayed(self, asked: list[Asked], told: list[Told]) -> StagedMetaGLIS:
        """Meta-GLIS after every told trial: rebuilt from the journal, or brought up to date
        when this object already holds it (another process may have told trials since)."""
        if self._opt is None or self._opt_told > len(told):
            self._opt, self._opt_told, self._opt_pending = self._fresh_optimizer(), 0, False
        opt = self._opt
        for k in range(self._opt_told, len(told)):
            if not self._opt_pending:
                x = self.family.x_space.clip(np.asarray(opt.ask(), dtype=float))
                if not np.array_equal(x, asked[k].x):
                    raise DataError(
                        f"replaying {self.run_dir} gives another point at trial {k} than the one asked: the model in "
                        f"{self.model_dir} or calib changed since the session started; start a new session")
            t = told[k]
            opt.tell(asked[k].x, Evaluation(t.value, t.ok, t.reason))  # as the driver tells an Outcome
            self._opt_told, self._opt_pending = k + 1, False
        return opt

    def _fresh_optimizer(self) -> StagedMetaGLIS:
        from calib.embed import load_embedding
        from calib.validate import _model_sha256

        recorded = self.manifest["inputs"].get("model_sha256")
        if recorded is not None and _model_sha256(self.model_dir) != recorded:
            raise DataError(f"the model in {self.model_dir} was refitted since this session started (its files "
                            "changed); its search cannot continue: start a new session")
        embedding = load_embedding(self.model_dir)
        z0, points = self.manifest.get("initial_design"), self.manifest.get("stored_points")
        # The stage-1 list and the latent design were fixed when the session started: a changed
        # training dataset cannot change the search.
        opt = StagedMetaGLIS(embedding, self.settings, None, self.theta,
                             points=None if points is None else np.asarray(points, dtype=float),
                             design=None if z0 is None else np.asarray(z0, dtype=float))
        opt.set_failure_value(self.family.failure_value)  # what calib.optim.base.run sets
        return opt

    def ask_record(self, asked: Asked) -> dict[str, Any]:
        """What ``ask.json`` holds: the trial, the controller settings and x by name.

        ``calib simulate --x-file RUN/ask.json`` reads its ``x``.
        """
        settings = controller_settings(self.family, asked.x)
        return {
            "trial": asked.trial,
            "session": str(self.run_dir),
            "settings": {s.name: s.value for s in settings},
            "units": {s.name: s.unit for s in settings if s.unit},
            "x": dict(zip(self.names, asked.x.tolist())),
        }

    def pending(self) -> Asked | None:
        asked, told = self._read()
        return asked[len(told)] if len(asked) > len(told) else None

    # --- tell ----------------------------------------------------------------------------------
    def tell(
        self,
        x: Sequence[float] | np.ndarray | None = None,
        value: float | None = None,
        *,
        trajectory: str | Path | None = None,
        failed: str | None = None,
        trial: int | None = None,
    ) -> Told:
        """Record the result of the asked point: its cost J, a measured trajectory or a failure.

        ``x`` (or ``trial``), when given, must be the point that is waiting; a point that was
        never asked is refused.
        """
        given = [name for name, v in (("value", value), ("trajectory", trajectory), ("failed", failed)) if v is not None]
        if len(given) != 1:
            raise ConfigError(f"tell needs exactly one of a cost, a trajectory or a failure reason, got {given or 'none'}")
        with self._locked():
            asked, told = self._events()
            if len(asked) == len(told):
                raise ConfigError(f"no point of {self.run_dir} is waiting for a result: run `calib ask {self.run_dir}` "
                                  "first (a tell answers the last ask)")
            pending = asked[len(told)]
            if trial is not None and int(trial) != pending.trial:
                raise ConfigError(f"trial {trial} is not the one waiting for a result (trial {pending.trial} is)")
            if x is not None:
                xv = np.asarray(x, dtype=float).reshape(-1)
                if xv.shape != pending.x.shape or not np.allclose(xv, pending.x, rtol=1e-12, atol=0.0):
                    raise ConfigError(f"this x was never asked: the point waiting for a result is trial {pending.trial}")
            if value is not None:
                v = float(value)
                if not math.isfinite(v):
                    raise ConfigError(f"cost J must be a finite number, got {value!r}; tell a failed experiment with "
                                      "--failed REASON")
                result = Told(pending.trial, v, True, "", "cost", {})
            elif failed is not None:
                reason = str(failed).strip() or "failed"
                # The family's failure value when it has one (the cart-pole's crash cost), else NaN:
                # Meta-GLIS then penalises it above the worst value told (calib.optim.base).
                fv = float(self.family.failure_value)
                result = Told(pending.trial, fv if math.isfinite(fv) else math.nan, False, reason, "failed", {})
            else:
                result = self._tell_trajectory(pending, Path(trajectory))
            self._store.append({"event": "tell", "trial": result.trial, "value": _jsonable_float(result.value),
                                "ok": result.ok, "reason": result.reason, "source": result.source,
                                "info": result.info, "trajectory": result.trajectory,
                                "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
            (self.run_dir / ASK_FILE).unlink(missing_ok=True)
            told.append(result)
            self._write_history(asked, told)
            return result

    def _tell_trajectory(self, pending: Asked, path: Path) -> Told:
        closed_loop(self.family)
        if not path.is_file():
            raise ConfigError(f"trajectory file {path} does not exist")
        _check_simulated_x(path, pending, self.names)
        table = read_trajectory(path)
        ev = trajectory_evaluation(self.family, table, str(path), x=pending.x)
        folder = self.run_dir / TRAJECTORIES
        folder.mkdir(exist_ok=True)
        copy = folder / f"trial-{pending.trial:03d}{path.suffix.lower()}"
        shutil.copyfile(path, copy)
        info = {k: v for k, v in ev.info.items() if isinstance(v, (int, float, str, bool))}
        return Told(pending.trial, float(ev.value), bool(ev.ok), ev.reason, "trajectory", info,
                    copy.relative_to(self.run_dir).as_posix())

    def _write_history(self, asked: list[Asked], told: list[Told]) -> None:
        frame = history_frame(self.names, asked, told)
        _write_parquet(frame, self.run_dir / HISTORY)
        best = _best(told)
        write_json(self.run_dir / RESULT, {
            "best_x": None if best is None else asked[best.trial].x.tolist(),
            "best_f": None if best is None else best.value,
            "best_trial": None if best is None else best.trial,
            "best_settings": None if best is None else {
                s.name: s.value for s in controller_settings(self.family, asked[best.trial].x)},
            "evaluations": len(told), "failures": sum(not t.ok for t in told), "x_names": self.names,
            "theta": None if self.theta is None else self.theta.tolist(),
            "guarantee": guarantee_note(self.model_dir, self.settings),
        })

    # --- reading -------------------------------------------------------------------------------
    def status(self) -> SessionStatus:
        asked, told = self._read()
        pending = asked[len(told)] if len(asked) > len(told) else None
        return SessionStatus(self.run_dir, told, asked, pending, self.settings.budget, _best(told),
                             guarantee_note(self.model_dir, self.settings))

    def history(self) -> pd.DataFrame:
        asked, told = self._read()
        return history_frame(self.names, asked, told)

    def best(self) -> tuple[np.ndarray, float] | None:
        """The best told point and its J (failures excluded), or None."""
        asked, told = self._read()
        best = _best(told)
        return None if best is None else (asked[best.trial].x.copy(), best.value)


# --- pieces ---------------------------------------------------------------------------------------
def session_settings(model_dir: str | Path, changes: Mapping[str, Any], *, theta_known: bool) -> MetaGLISSettings:
    """The model's Meta-GLIS settings (those its validations cover, and ``calib calibrate`` runs)
    with ``changes``; without theta, the parts that need it use all training plants instead."""
    from calib.calibrate import changed_settings, model_settings

    base = model_settings(model_dir)
    changes = dict(changes)
    if not theta_known:
        changes.setdefault("stored_points", "data")
        if base.initial == "nearest":
            changes.setdefault("initial", "data")
    # The model's stages (the start it chose, calib.start), as ``calib calibrate`` runs them.
    settings = changed_settings(base, changes)
    parse_stages(settings.stages)  # a bad --stages is one line here, before the session starts
    return settings


def _family_spec(model: Mapping[str, Any], problem, options) -> dict[str, Any]:
    if problem is None:
        spec = model.get("problem", {}).get("spec")
        if not spec:
            raise ConfigError("the model does not record its problem; pass problem=")
    elif isinstance(problem, Mapping):
        spec = dict(problem)
    else:
        spec = {"name": str(problem), "options": {}}
    return {"name": spec["name"], "options": {**dict(spec.get("options", {})), **dict(options or {})}}


def _theta_vector(family, theta) -> np.ndarray:
    space = family.theta_space
    if isinstance(theta, Mapping):
        vec = (space.lower + space.upper) / 2
        for name, v in theta.items():
            vec[space.index(name)] = float(v)
        return vec
    return space.check(np.asarray(theta, dtype=float).reshape(-1), "theta", outside="allow")  # warned below


def outside_training(theta_space: Sequence[Mapping[str, Any]] | None, theta: np.ndarray) -> str | None:
    """The warning for a theta outside the box the model's training plants came from (None inside)."""
    if not theta_space:
        return None
    from calib.space import Space

    space = Space.from_dicts(theta_space)
    outside = [f"{v.name}={t:g} not in [{v.lower:g}, {v.upper:g}]"
               for v, t in zip(space.variables, theta) if not v.lower <= t <= v.upper]
    return ("theta lies outside the training distribution: " + "; ".join(outside)) if outside else None


def _signals(family) -> dict[str, list[str]] | None:
    outputs = getattr(family, "output_names", None)
    inputs = getattr(family, "input_names", None)
    if not outputs:
        return None
    return {"outputs": list(outputs), "inputs": list(inputs or ())}


def controller_settings(family, x: np.ndarray) -> list[Setting]:
    """The hyperparameters in the units the controller uses (the family's own decoding)."""
    x = np.asarray(x, dtype=float)
    if isinstance(family, BaseFamily):
        return list(family.controller_settings(x))
    return settings_by_name(family.x_space, x)


def _best(told: Sequence[Told]) -> Told | None:
    ok = [t for t in told if t.ok]
    return min(ok, key=lambda t: (t.value, t.trial)) if ok else None


def history_frame(names: Sequence[str], asked: Sequence[Asked], told: Sequence[Told]) -> pd.DataFrame:
    """Told trials in the columns ``calib calibrate`` writes (eval, stage, z.i, x.name, f, ok, reason, best_so_far)."""
    rows = []
    best = math.inf
    for t in told:
        a = asked[t.trial]
        if t.ok:
            best = min(best, t.value)
        row: dict[str, Any] = {"eval": t.trial, "method": METHOD}
        if a.stage is not None:
            row["stage"] = a.stage
        if a.z is not None:
            row.update({f"z.{i}": float(v) for i, v in enumerate(a.z)})
        row.update({f"x.{n}": float(v) for n, v in zip(names, a.x)})
        row.update({"f": t.value, "ok": t.ok, "reason": t.reason, "best_so_far": best, "source": t.source,
                    "trajectory": t.trajectory or ""})
        row.update({f"info.{k}": v for k, v in t.info.items()})
        rows.append(row)
    return pd.DataFrame(rows)


def _write_parquet(frame: pd.DataFrame, path: Path) -> None:
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    mask = os.umask(0)
    os.umask(mask)
    os.fchmod(fd, 0o666 & ~mask)  # mkstemp makes 0600 files; others on a shared path must read them
    os.close(fd)
    try:
        frame.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _float(v: Any) -> float:
    return float(v)  # 'inf' and 'nan' are stored as strings, which float() reads


def _jsonable_float(v: float) -> float | str:
    return v if math.isfinite(v) else str(v)


def _check_simulated_x(path: Path, pending: Asked, names: Sequence[str]) -> None:
    """A trajectory written by ``calib simulate`` names its x: refuse one of another point."""
    manifest = path.parent / MANIFEST
    if not manifest.is_file():
        return
    try:
        m = json.loads(manifest.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return
    x = m.get("settings", {}).get("x") if m.get("kind") == "simulation" else None
    if not isinstance(x, Mapping):
        return
    ran = np.array([float(x.get(n, np.nan)) for n in names])
    if not np.allclose(ran, pending.x, rtol=1e-12, atol=0.0):
        differ = [n for n, a, b in zip(names, ran, pending.x) if not np.isclose(a, b, rtol=1e-12, atol=0.0)]
        raise ConfigError(f"{path} was simulated with other hyperparameters than trial {pending.trial} "
                          f"({', '.join(differ[:3])} differ); run the asked point (ask.json)")


# --- the guarantee ----------------------------------------------------------------------------------
def guarantee_note(model_dir: Path, settings: MetaGLISSettings) -> str:
    """Whether a validation's guarantee (Theorem 1) covers this session's settings, in one line."""
    from calib.calibrate import guarantee_lines

    return "; ".join(guarantee_lines(model_dir, settings))


def format_settings(record: Mapping[str, Any], fmt: str) -> str:
    """``ask.json``'s content as json, toml or an aligned table."""
    if fmt == "json":
        return json.dumps(record, indent=2)
    if fmt == "toml":
        import tomli_w

        return tomli_w.dumps({k: v for k, v in record.items() if v is not None and v != {}})
    if fmt == "table":
        units = record.get("units", {})
        rows = [(name, _num(value), units.get(name, "")) for name, value in record["settings"].items()]
        w = max(len(r[0]) for r in rows)
        wv = max(len(r[1]) for r in rows)
        lines = [f"trial {record['trial']} of {record['session']}"]
        lines += [f"  {n:<{w}}  {v:>{wv}}  {u}".rstrip() for n, v, u in rows]
        return "\n".join(lines)
    raise ConfigError(f"format must be json, toml or table, got {fmt!r}")


def _num(v: Any) -> str:
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return f"{float(v):.6g}"


__all__ = ["Asked", "Calibration", "SessionStatus", "Told", "controller_settings", "format_settings",
           "guarantee_note", "history_frame"]
