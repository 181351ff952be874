"""A meta-dataset sweep: one optimiser run per plant of a plan, stored and resumable.

:func:`run_sweep` opens (or resumes) the run directory, skips finished plants, runs the others
on an executor and stores each plant as soon as it finishes. The same loop drives the local
process pool and Dask; a progress callback sees plants done, failed and experiments per second.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from calib.dataset.executors import Crash, make_executor
from calib.dataset.plan import PLAN_KINDS, SweepPlan, make_plan
from calib.dataset.store import RunStore, logged_experiments, plant_log
from calib.dataset.task import PlantResult, PlantTask, failed_plant_rows
from calib.optim.registry import OPTIMIZERS
from calib.errors import ConfigError


@dataclass(frozen=True)
class SweepSettings:
    """What each plant runs. These (with the plan and problem) identify a sweep for resuming."""

    optimizer: str | None = None
    """Optimiser over x per plant: de (scipy differential evolution), glis, cmaes or random.
    Default: de for families with a vectorised formula (Rosenbrock, as the authors), glis for
    simulation families (cart-pole, as the authors)."""
    budget: int | None = None
    """Evaluations (experiments) per plant. Default: 10 * dim(x) * keep for DE (``keep``
    generations of a population of 10 per dimension, as the authors), ``keep`` otherwise."""
    keep: int = 1000
    """Best distinct ok points stored per plant (K)."""
    keep_failures: int | None = None
    """Most distinct failed experiments stored per plant, after the ok points. Default: keep."""
    decimals: int = 6
    """Points whose unit-box coordinates agree to this many decimals count as one."""
    retries: int = 2
    """Reruns of a plant whose worker process died, before it is recorded as failed."""
    optimizer_options: Mapping[str, Any] = field(default_factory=dict)
    """Extra settings for the optimiser (e.g. DE ``popsize``)."""

    def __post_init__(self) -> None:
        if self.optimizer is not None and (self.optimizer not in OPTIMIZERS or self.optimizer == "stored"):
            raise ConfigError(f"unknown optimizer {self.optimizer!r}; use one of "
                              f"{', '.join(o for o in OPTIMIZERS if o != 'stored')}")
        if self.keep < 1:
            raise ConfigError(f"keep must be >= 1, got {self.keep}")
        if self.budget is not None and self.budget < 1:
            raise ConfigError(f"budget must be >= 1, got {self.budget}")
        if self.keep_failures is not None and self.keep_failures < 0:
            raise ConfigError(f"keep_failures must be >= 0, got {self.keep_failures}")
        if not 0 <= self.decimals <= 15:
            raise ConfigError(f"decimals must be in [0, 15], got {self.decimals}")
        if self.retries < 0:
            raise ConfigError(f"retries must be >= 0, got {self.retries}")

    def resolved(self, family: Any) -> "SweepSettings":
        """The same settings with the defaults that depend on the family filled in."""
        optimizer = self.optimizer
        if optimizer is None:
            optimizer = "de" if family.vectorised else "glis"
        budget = self.budget
        if budget is None:
            budget = 10 * family.x_space.dim * self.keep if optimizer == "de" else self.keep
        keep_failures = self.keep if self.keep_failures is None else self.keep_failures
        return SweepSettings(optimizer, budget, self.keep, keep_failures, self.decimals, self.retries,
                             dict(self.optimizer_options))

    def optimizer_settings(self) -> dict[str, Any]:
        """Every setting of the (resolved) optimiser, defaults included, as the manifest records
        them: a resumed sweep is compared on these, so a default changed by a newer calib is
        refused by name instead of silently mixing two optimisers in one dataset."""
        from calib.settings import settings_dict, settings_from_mapping
        from calib.optim.registry import settings_class

        name = str(self.optimizer)
        return settings_dict(settings_from_mapping(settings_class(name), self.optimizer_options, owner=name))


@dataclass
class SweepProgress:
    """What a progress display needs, passed after every finished plant."""

    total: int
    done: int
    failed: int
    resumed: int
    """Plants already finished by earlier sessions (included in ``done``)."""
    evaluations: int
    """Experiments run in this session by finished plants."""
    running: int = 0
    """Experiments run so far in this session by plants still in flight (where workers can report it)."""
    logged: int = 0
    """Experiments of plants still in flight that an earlier session ran and logged (replayed, not run again)."""
    budget: int = 1
    """Experiments per plant."""
    elapsed: float = 0.0
    """Seconds since this session started."""
    last: PlantResult | None = None

    @property
    def rate(self) -> float:
        """Experiments per second in this session."""
        return (self.evaluations + self.running) / self.elapsed if self.elapsed > 0 else 0.0

    @property
    def completed(self) -> float:
        """Plants done plus the finished fraction of the ones in flight (for a smooth bar and ETA)."""
        return self.done + min((self.running + self.logged) / max(self.budget, 1), self.total - self.done)

    @property
    def experiments(self) -> int:
        """Experiments done: the budget of every finished plant plus those of plants in flight,
        logged by an earlier session or run in this one."""
        return self.done * self.budget + min(self.running + self.logged, (self.total - self.done) * self.budget)

    @property
    def experiments_total(self) -> int:
        return self.total * self.budget


@dataclass
class SweepSummary:
    run_dir: Path
    total: int
    done: int
    failed: int
    resumed: int
    evaluations: int
    seconds: float
    failed_plants: dict[int, str]
    failed_evaluations: int = 0
    """Failed experiments (stored as rows with their reason) of the plants run in this session."""
    worker_deaths: int = 0
    """Worker processes that died in this session (their plants were rerun or recorded as failed)."""
    replayed: int = 0
    """Experiments of plants an earlier session left in flight, taken from their logs (not in ``evaluations``)."""

    @property
    def rate(self) -> float:
        return self.evaluations / self.seconds if self.seconds > 0 else 0.0

    @property
    def path(self) -> Path:
        return self.run_dir


def run_sweep(
    problem: str | Mapping[str, Any] | Any,
    out: str | Path,
    *,
    n: int | None = None,
    plan: str = "random",
    plan_file: str | Path | None = None,
    levels: Mapping[str, int] | None = None,
    seed: int = 0,
    settings: SweepSettings = SweepSettings(),
    problem_options: Mapping[str, Any] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    resume: bool = True,
    retry_failed: bool = False,
    progress: Callable[[SweepProgress], None] | None = None,
) -> SweepSummary:
    """Run (or resume) a sweep of ``n`` plants of ``problem`` into run directory ``out``.

    ``problem`` is a spec (``"rosenbrock"``, ``{"name": ..., "options": ...}``, a TOML path,
    ``"package.module:factory"``) or a family object whose ``spec`` workers can resolve.
    Plants already finished in ``out`` are skipped; with ``retry_failed`` the plants recorded as
    failed run again (after the cause is fixed) and their new part replaces the old one.
    ``progress`` is called after every plant and about once a second while plants run.

    Worker processes start from a fork server (local pool) or are spawned (Dask), so a script
    calling this must guard its top level with ``if __name__ == "__main__":``, as any
    multiprocessing or Dask program must.
    """
    from calib.problems import family_from

    if plan not in PLAN_KINDS:
        raise ConfigError(f"unknown plan {plan!r}; use one of {', '.join(PLAN_KINDS)}")
    family = family_from(problem, problem_options)
    settings = settings.resolved(family)
    executor = make_executor(workers=workers, scheduler=scheduler, dask_workers=dask_workers, retries=settings.retries)
    sweep_plan: SweepPlan = make_plan(family, plan, n, seed, table=plan_file, levels=levels)
    store = RunStore(out)
    try:
        resumed = store.open(
            problem=family.describe(),
            settings={**asdict(settings), "optimizer_settings": settings.optimizer_settings()},
            plan=sweep_plan,
            seeds={"sweep": int(seed), "plants": "numpy SeedSequence(sweep, spawn_key=(instance,)), 2 words: optimiser, evaluations"},
            extra={"executor": executor.describe()},
            resume=resume,
        )
        finished = store.finished()
        if retry_failed:
            finished = {i: e for i, e in finished.items() if e.get("status") == "ok"}
        spec = dict(family.spec)
        interrupted = sorted(int(p.name.split("-")[1]) for p in (store.run_dir / ".progress").glob("plant-*")
                             if p.suffix != ".tmp" and p.name.split("-")[1].isdigit()) if (store.run_dir / ".progress").is_dir() else []
        live = store.progress_dir()
        tasks = [
            PlantTask(int(i), tuple(float(v) for v in theta), spec, settings.optimizer, int(settings.budget),
                      settings.keep, int(settings.keep_failures), settings.decimals, int(seed),
                      dict(settings.optimizer_options), str(live / f"plant-{int(i)}"),
                      str(plant_log(store.run_dir, i)))
            for i, theta in zip(sweep_plan.instances, sweep_plan.theta)
            if int(i) not in finished
        ]
        columns = 4 + family.theta_space.dim + family.x_space.dim + 4
        rows_per_plant = settings.keep + settings.keep_failures
        # Parquet of doubles is rarely larger than 8 bytes a cell plus a margin for metadata.
        store.check_space(int(len(tasks) * (rows_per_plant * columns * 8 * 1.5 + 64_000)))

        started = time.perf_counter()
        state = SweepProgress(
            total=sweep_plan.n,
            done=len(finished),
            failed=sum(1 for e in finished.values() if e.get("status") != "ok"),
            resumed=len(finished),
            evaluations=0,
            budget=int(settings.budget),
        )
        failed_plants = {i: e.get("reason", "") for i, e in finished.items() if e.get("status") != "ok"}
        failed_evaluations = replayed = 0
        # What earlier sessions logged of the plants they left in flight counts as done from the
        # start, and never towards this session's rate.
        logged = logged_experiments(store.run_dir, [t.instance for t in tasks])
        state.logged = sum(logged.values())
        if progress:
            progress(state)
        # A session is journaled when it starts, so one killed with the run still counts; plants a
        # killed session left in flight are journaled as interrupted.
        store.append({"event": "session", "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                      "executor": executor.describe(), "pending": len(tasks), "resumed": bool(resumed)})
        for instance in interrupted:
            store.append({"event": "interrupted", "instance": instance})
        deaths: list[dict[str, Any]] = []

        def died(in_flight: list[PlantTask], reason: str) -> None:
            entry = {"event": "worker_died", "instances": sorted(t.instance for t in in_flight), "reason": reason}
            deaths.append(entry)
            store.append(entry)

        runner = executor.run(tasks, on_death=died)
        try:
            for item in runner:
                state.elapsed = time.perf_counter() - started
                if item is None:  # a tick: refresh the experiments of plants in flight
                    state.running = _running(live)
                    if progress:
                        progress(state)
                    continue
                task, outcome, attempts = item
                Path(task.progress_file).unlink(missing_ok=True)
                if isinstance(outcome, Crash):
                    outcome = PlantResult(task.instance, failed_plant_rows(family, task, outcome.reason), "failed",
                                          outcome.reason, failure_reasons={outcome.reason: 1})
                store.record_plant(outcome, attempts)
                Path(task.log_file).unlink(missing_ok=True)  # the part holds the plant now
                state.done += 1
                logged.pop(task.instance, None)
                state.logged = sum(logged.values())
                state.evaluations += outcome.evaluations - outcome.replayed
                replayed += outcome.replayed
                failed_evaluations += outcome.failed_evaluations  # as `dataset info` counts them
                if outcome.status != "ok":
                    state.failed += 1
                    failed_plants[task.instance] = outcome.reason
                state.running = _running(live)
                state.last = outcome
                if progress:
                    progress(state)
        finally:
            runner.close()  # stops the workers now if we leave early (error, Ctrl-C), not at garbage collection
            store.append({"event": "session_end", "seconds": round(time.perf_counter() - started, 3),
                          "plants": state.done - state.resumed, "evaluations": state.evaluations})
        return SweepSummary(Path(out), sweep_plan.n, state.done, state.failed, state.resumed, state.evaluations,
                            time.perf_counter() - started, failed_plants, failed_evaluations, len(deaths), replayed)
    finally:
        store.unlock()  # the run directory is free for the next session


def _running(live: Path) -> int:
    total = 0
    for path in live.glob("plant-*"):
        if path.suffix == ".tmp":
            continue
        try:
            total += int(path.read_text() or 0)
        except (OSError, ValueError):  # replaced or removed while we read it: next tick
            continue
    return total


def sweep_section(path: str | Path) -> dict[str, Any]:
    """The ``[sweep]`` table of a problem TOML file: defaults for a sweep over that family."""
    import tomllib

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from None
    section = data.get("sweep", {})
    allowed = {"plants", "plan", "plan_file", "levels", "seed", "optimizer", "budget", "keep", "keep_failures",
               "decimals", "retries", "optimizer_options"}
    unknown = sorted(set(section) - allowed)
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in [sweep] of {path}; allowed: {sorted(allowed)}")
    if "plan_file" in section:
        plan_file = Path(section["plan_file"])
        section["plan_file"] = str(plan_file if plan_file.is_absolute() else path.parent / plan_file)
    return dict(section)
