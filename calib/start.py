"""How Meta-GLIS starts on a model's plants: from the stored optima, or with the latent search.

No fixed start wins on every family (bench/staged_ablation.py, 30 held-out plants, budgets 5 to
100). Where the training optima are converged (Rosenbrock, DE with 100,000 experiments) the
exact stored optima of the nearest plants are within 0.1 % of the optimum, the decoder's
reconstruction costs five times that, and the stored optima followed by a local search in x
(``stored+local``) is never worse than any alternative. Where they are not (20,000 experiments)
the decoder's denoised points are seven times better than the stored ones, and the latent
search alone (``latent``) is best at every budget. A single plant cannot tell the two apart: its
first stored point beats the first latent point on 60 % of the plants in both cases.

So the model decides, once, before it is used: :func:`choose_start` runs both candidates on a
few fresh plants drawn from p(theta) with a seed no sweep or validation uses (a selection set,
not the plants any result is reported on), at the model's budget, and keeps the one that is
lower at more (plant, budget) checkpoints; a tie keeps ``stored+local``, which costs nothing
when the stored optima are good. The selection stops once its first plants settle the choice,
when the lead is larger than all the checkpoints of the plants left (:func:`settled`): the
choice is the one all the plants would give, for less (on the medium cart-pole the first 6 of
8 plants settle it, on converged Rosenbrock the first 4). ``calib train`` runs it and stores the choice in the model's
Meta-GLIS settings, with the evidence in ``start.json``. Measured with 8 selection plants
(bench/staged_ablation.py): it chooses ``stored+local`` on converged Rosenbrock (lower at 48 of
48 checkpoints) and on the curved family (32 of 48), ``latent`` on short-trained Rosenbrock (48
of 48); on 30 held-out plants of each the default is then never worse than the stored optima,
calib's latent Meta-GLIS, the paper's Meta-GLIS or GLIS in x at any budget from 5 to 100.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from calib.calibrate import START_FILE, fit_digest
from calib.errors import ConfigError
from calib.manifest import write_json
from calib.space import fingerprint

CANDIDATES = ("stored+local", "latent")
"""The starts :func:`choose_start` decides between (``MetaGLISSettings.stages``)."""

SELECTION_SEED = 7919
"""Seed of the selection plants' theta draw (sweeps use 0, validations 1000 and up)."""


START_PARTS = ".start-parts"
"""Folder of a model directory holding each finished selection plant until the choice is made,
so an interrupted selection (an hour on the medium cart-pole) resumes plant by plant."""


@dataclass(frozen=True)
class StartChoice:
    """What :func:`choose_start` found."""

    stages: str
    """The chosen start (one of :data:`CANDIDATES`)."""
    plants: int
    budget: int
    checkpoints: tuple[int, ...]
    wins: dict[str, int]
    """Per candidate: (plant, checkpoint) pairs where it was strictly lower than the other."""
    best: dict[str, list[list[float]]]
    """Per candidate: best value per plant (rows) and checkpoint (columns); inf where none succeeded."""
    planned: int | None = None
    """Selection plants asked for (more than ``plants`` after an early stop or a crashed plant)."""
    stopped_early: bool = False
    """The first ``plants`` settled the choice: the plants left could not change it."""

    def summary(self) -> str:
        other = next(c for c in CANDIDATES if c != self.stages)
        total = self.plants * len(self.checkpoints)
        plants = f"{self.plants} selection plant" + ("s" if self.plants != 1 else "")
        line = (f"Meta-GLIS starts with {self.stages!r}: lower than {other!r} at {self.wins[self.stages]} and higher "
                f"at {self.wins[other]} of {total} (plant, budget) checkpoints on {plants}")
        return line + (f" of {self.planned} planned (the rest could not change the choice)" if self.stopped_early else "")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "StartChoice":
        best = {k: [[np.inf if v is None else v for v in row] for row in rows] for k, rows in d["best"].items()}
        return cls(stages=d["stages"], plants=int(d["plants"]), budget=int(d["budget"]),
                   checkpoints=tuple(d["checkpoints"]), wins=dict(d["wins"]), best=best, planned=d.get("planned"),
                   stopped_early=bool(d.get("stopped_early", False)))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["checkpoints"] = list(self.checkpoints)
        d["best"] = {k: [[v if np.isfinite(v) else None for v in row] for row in rows] for k, rows in self.best.items()}
        return d


def checkpoints(budget: int) -> tuple[int, ...]:
    """Budgets at which the candidates are compared: a validation's report budgets up to ``budget``."""
    from calib.validate import report_budgets

    return tuple(report_budgets(budget))


def decide(best: Mapping[str, np.ndarray]) -> tuple[str, dict[str, int]]:
    """The candidate lower at more (plant, checkpoint) pairs (ties: the first candidate)."""
    a, b = (np.asarray(best[c], dtype=float) for c in CANDIDATES)
    wins = {CANDIDATES[0]: int((a < b).sum()), CANDIDATES[1]: int((b < a).sum())}
    return (CANDIDATES[1] if wins[CANDIDATES[1]] > wins[CANDIDATES[0]] else CANDIDATES[0]), wins


def settled(best: Mapping[str, np.ndarray], remaining: int) -> bool:
    """Whether :func:`decide` chooses the same whatever the ``remaining`` (plant, checkpoint)
    pairs give: the leader is ahead by more than all of them (a tie keeps the first candidate)."""
    _, wins = decide(best)
    first, second = (wins[c] for c in CANDIDATES)
    return second > first + remaining or first >= second + remaining


def check_selection(dataset_dir: str | Path, spec: Mapping[str, Any]) -> None:
    """Refuse, in one line, a dataset or family the selection cannot run on."""
    from calib.dataset import load_dataset
    from calib.errors import DataError
    from calib.problems import cached_family

    family = cached_family(dict(spec))
    columns = set(load_dataset(dataset_dir).columns)
    missing = [n for n in family.theta_space.names if f"theta.{n}" not in columns]
    if missing:
        raise DataError(f"{dataset_dir} has no theta columns for {missing[:3]}, so no start can be chosen on its "
                        "stored optima; train with --start-plants 0 (the latent search)")


def choose_start(model_dir: str | Path, dataset_dir: str | Path, spec: Mapping[str, Any], settings: Any, *,
                 plants: int = 8, seed: int = SELECTION_SEED, workers: int | None = None,
                 progress: Callable[[int, int], None] | None = None) -> StartChoice:
    """Run both :data:`CANDIDATES` of ``settings`` (the model's MetaGLISSettings) on ``plants``
    plants drawn from p(theta) with ``seed``, and choose (module docstring). A failed experiment
    counts as no value; a plant whose worker crashed is left out (all crashed: an error)."""
    from calib.dataset.executors import Crash, run_tasks
    from calib.problems import cached_family
    from calib.staged import AUTO

    if plants < 1:
        raise ConfigError(f"the start needs at least one selection plant, got {plants}")
    family = cached_family(dict(spec))
    thetas = family.sample_theta(plants, seed)
    points = checkpoints(int(settings.budget))
    # Each plant runs both candidates whatever the model's current stages are.
    neutral = asdict(replace(settings, stages=AUTO))
    tasks = [{"plant": i, "theta": thetas[i].tolist(), "seed": seed, "spec": dict(spec), "settings": neutral,
              "model_dir": str(model_dir), "dataset_dir": str(dataset_dir), "checkpoints": list(points)}
             for i in range(plants)]
    parts = Path(model_dir) / START_PARTS
    fit = fit_digest(model_dir)
    rows = {i: kept for i, kept in ((t["plant"], _kept_part(parts, t, fit)) for t in tasks) if kept is not None}
    per_plant = len(CANDIDATES) * int(settings.budget)
    total, done = plants * per_plant, len(rows) * per_plant
    if progress:
        progress(done, total)
    finished = set(rows)

    def decided() -> int | None:
        """The fewest first plants that settle the choice (None: not yet), whatever order the
        workers finished them in: the evidence is the same on every run."""
        kept: list[int] = []
        for k in range(plants):
            if k not in finished:
                return None
            if k in rows:  # a crashed plant is finished but no evidence
                kept.append(k)
            if kept and settled({c: np.array([rows[i][c] for i in kept]) for c in CANDIDATES},
                                (plants - k - 1) * len(points)):
                return k + 1
        return None

    todo = [{**t, "log": str(_log_stem(parts, t, fit))} for t in tasks if t["plant"] not in rows]
    if todo and decided() is None:
        for task, out in run_tasks(todo, run_selection_plant, lambda t: int(t["plant"]), workers=workers):
            done += per_plant
            finished.add(int(task["plant"]))
            if not isinstance(out, Crash):
                rows[int(task["plant"])] = out
                write_json(parts / f"plant-{int(task['plant'])}.json", {"task": _part_key(task, fit), "best": out})
            for log in Path(task["log"]).parent.glob(f"{Path(task['log']).name}-*.jsonl"):
                log.unlink(missing_ok=True)  # the part holds the plant now (or it crashed: start it afresh)
            if decided() is not None:
                total = done  # the plants left could not change the choice: leaving stops their workers
                break
            if progress:
                progress(done, total)
    if progress:
        progress(done, total)
    first = decided()
    order = [i for i in sorted(rows) if i < (first or plants)]
    if not order:
        raise ConfigError("every selection plant of the start crashed its worker; train with --start-plants 0 "
                          "to keep the latent search without a selection")
    best = {c: np.array([rows[i][c] for i in order], dtype=float) for c in CANDIDATES}
    stages, wins = decide(best)
    return StartChoice(stages=stages, plants=len(order), budget=int(settings.budget), checkpoints=points, wins=wins,
                       best={c: best[c].tolist() for c in CANDIDATES}, planned=plants,
                       stopped_early=first is not None and first < plants)


def _part_key(task: Mapping[str, Any], fit: str) -> dict[str, Any]:
    # Everything the plant's result depends on: a part of another fit, dataset, theta draw or
    # settings is not reused.
    key = {k: v for k, v in task.items() if k not in ("model_dir", "log")}
    return json.loads(json.dumps({**key, "fit": fit}, sort_keys=True, default=str))


def _log_stem(parts: Path, task: Mapping[str, Any], fit: str) -> Path:
    """Where a selection plant in flight logs each candidate's experiments (``STEM-CANDIDATE.jsonl``),
    named by the plant's key so that a log of another fit or settings is never replayed."""
    return parts / ".inflight" / f"plant-{int(task['plant'])}-{fingerprint(_part_key(task, fit))[:16]}"


def _kept_part(parts: Path, task: Mapping[str, Any], fit: str) -> dict[str, list[float]] | None:
    path = parts / f"plant-{int(task['plant'])}.json"
    try:
        part = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return part["best"] if part.get("task") == _part_key(task, fit) else None


def run_selection_plant(task: Mapping[str, Any]) -> dict[str, list[float]]:
    """Both candidates on one selection plant: best value at each checkpoint (a worker task)."""
    from calib.calibrate import MetaGLISSettings, meta_glis
    from calib.dataset.plan import plant_seeds
    from calib.embed import load_embedding
    from calib.history import ExperimentLog
    from calib.problems import cached_family
    from calib.stored import load_stored

    family = cached_family(task["spec"])
    embedding = load_embedding(task["model_dir"])
    stored = load_stored(task["dataset_dir"], task["spec"])
    theta = np.asarray(task["theta"], dtype=float)
    seed = plant_seeds(int(task["seed"]), int(task["plant"]))[0]
    base = replace(MetaGLISSettings(**task["settings"]), seed=seed)
    out = {}
    for stages in CANDIDATES:
        log = ExperimentLog(f"{task['log']}-{stages}.jsonl" if task.get("log") else None,
                            {"log": Path(task.get("log", "")).name, "stages": stages})
        result = log.drive(lambda: meta_glis(embedding, replace(base, stages=stages), stored, theta), family, theta,
                           base.budget, seed=seed)
        best = np.asarray(result.best_so_far, dtype=float)
        out[stages] = [float(best[min(b, len(best)) - 1]) if len(best) else float("inf") for b in task["checkpoints"]]
    return out


def start_line(model_dir: str | Path) -> str:
    """One line on how the model's Meta-GLIS starts, and why."""
    from calib.calibrate import model_settings

    path = Path(model_dir) / START_FILE
    if path.is_file():
        return StartChoice.from_dict(json.loads(path.read_text())).summary()
    stages = model_settings(model_dir).stages
    return f"Meta-GLIS runs stages {stages!r}" + (" (no start chosen: the latent search)" if stages == "auto" else "")
