"""Benchmark protocols: the paper's Rosenbrock study, the curved-manifold family, the MPC case.

Each protocol is dataset -> embeddings -> validation on held-out plants -> a results table, all
written under one run directory (``dataset/``, ``model-*/``, ``test/``, ``bound/``) with a
manifest, so ``calib report`` renders it. A protocol re-run in the same directory resumes: the
sweep and the validations skip finished plants.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np
import pandas as pd

from calib.bounds import performance_gap
from calib.errors import ConfigError
from calib.manifest import DirLock, write_json, write_manifest

if TYPE_CHECKING:
    from calib.calibrate import MetaGLISSettings
    from calib.validate import ValidationSettings


@dataclass(frozen=True)
class Protocol:
    """Sizes and settings of one benchmark run."""

    problem: Mapping[str, Any]
    """Family spec {"name", "options"}."""
    train_plants: int
    """N, training plants of the meta-dataset."""
    train_optimizer: str
    """Optimiser per training plant (de, glis, ...)."""
    train_budget: int
    """Experiments per training plant."""
    keep: int
    """K best distinct points stored per training plant."""
    latent_dim: int
    """n_z of every embedding."""
    lam: float
    """Rank weight lambda of the autoencoder loss."""
    epochs: int
    """Autoencoder epoch cap (early stopping usually ends sooner)."""
    test_plants: int
    """Held-out plants for the method comparison (never used for training or model selection)."""
    budget: int
    """Experiments per test plant for every method but the reference."""
    glis_budget: int
    """Experiments per test plant for GLIS in x."""
    reference: str
    """Reference optimiser in x."""
    reference_budget: int
    """Its experiments per plant."""
    methods: tuple[str, ...]
    """Baselines besides Meta-GLIS (see calib.validate.METHODS)."""
    latent_searches: tuple[str, ...]
    """Extra searches in the latent spaces: 'meta-glis=pca', 'nelder-mead=pca', 'floor=pca', 'floor=autoencoder'."""
    bound_plants: int
    """m, plants of the bound run (0: no separate bound run)."""
    delta_glis: float
    rbf_epsilon: float
    n_initial: int = 6
    initial: str = "data"
    """Meta-GLIS's initial latent design (see calib.calibrate.latent_design)."""
    transform: str = "log"
    """What every GLIS interpolates (see calib.optim.GLISSettings.transform)."""
    glis_n_initial: int | None = None
    """Initial design of GLIS in x (None: 2 n, as in GLIS); the warm start counts as one of them."""
    seed: int = 0
    """Seed of the training sweep; test and bound plants use seed + 1000 and seed + 2000."""
    alpha: float = 0.1
    delta: float = 0.05
    budgets: tuple[int, ...] = (20, 50, 100)
    """Budgets at which the results table reads best-so-far."""
    outside_plants: int = 0
    """Plants drawn up to 10 % beyond the training box (generalisation check; 0: none)."""
    train_options: Mapping[str, Any] = field(default_factory=dict)
    """Settings of the per-plant optimiser of the sweep (e.g. GLIS delta and eps)."""
    transfer: bool = False
    """Run the transfer pass on the meta-dataset (calib.dataset.transfer) before the embeddings."""
    start_plants: int = 8
    """Selection plants on which each model chooses how Meta-GLIS starts (calib.start; 0: none)."""
    transfer_nearest: int | None = None
    """Plants whose best points each plant tries in the transfer pass (None: every other plant)."""
    refine: int = 0
    """Experiments per training plant of the refine pass (calib.dataset.refine), run with the
    Meta-GLIS of a first autoencoder (``model-first``) before the embeddings; 0: none."""


ROSENBROCK_PAPER = Protocol(
    problem={"name": "rosenbrock", "options": {"n": 20}},
    train_plants=500, train_optimizer="de", train_budget=200_000, keep=1000,
    latent_dim=3, lam=0.9, epochs=3000,
    test_plants=100, budget=100, glis_budget=100, reference="de", reference_budget=200_000,
    methods=("meta-glis-lhs", "glis", "stored", "cmaes"), latent_searches=("nelder-mead=pca", "floor=pca", "floor=autoencoder"),
    bound_plants=1000, delta_glis=0.1, rbf_epsilon=1.0,
)

ROSENBROCK_QUICK = replace(
    ROSENBROCK_PAPER, train_plants=40, train_budget=20_000, keep=200, epochs=400,
    test_plants=12, budget=40, glis_budget=40, reference_budget=20_000, bound_plants=0, budgets=(10, 20, 40),
)

CURVED = Protocol(
    problem={"name": "curved", "options": {"n": 20, "d": 3}},
    train_plants=200, train_optimizer="de", train_budget=40_000, keep=200,
    latent_dim=3, lam=0.9, epochs=3000,
    test_plants=50, budget=100, glis_budget=100, reference="de", reference_budget=40_000,
    methods=("meta-glis-lhs", "glis", "stored", "cmaes"), latent_searches=("meta-glis=pca", "floor=pca", "floor=autoencoder"),
    bound_plants=0, delta_glis=0.1, rbf_epsilon=1.0,
)

CURVED_QUICK = replace(CURVED, train_plants=60, train_budget=10_000, keep=100, epochs=500, test_plants=10,
                       budget=40, glis_budget=40, reference_budget=10_000, budgets=(10, 20, 40))

ROSENBROCK_STAGED = replace(
    ROSENBROCK_PAPER, train_plants=120, train_budget=100_000, keep=200, epochs=400,
    test_plants=30, budget=100, glis_budget=100, reference_budget=100_000, bound_plants=0,
    methods=("meta-glis:latent", "meta-glis-lhs", "glis", "stored"), latent_searches=(),
    budgets=(5, 10, 20, 30, 50, 100),
)
"""The staged Meta-GLIS against every alternative at budgets 5 to 100 on 30 held-out plants, at
a size this shared 2-core machine finishes in minutes (bench/staged_ablation.py reads it)."""

ROSENBROCK_STAGED_SHORT = replace(ROSENBROCK_STAGED, train_plants=150, train_budget=20_000)
"""As ROSENBROCK_STAGED from training optima of 20,000 DE experiments (unconverged: the decoder's
points beat the stored ones there), the case where the latent stage must carry the search."""

CURVED_STAGED = replace(CURVED, train_plants=150, train_budget=10_000, keep=100, epochs=500, test_plants=30,
                        reference_budget=10_000, methods=("meta-glis:latent", "meta-glis-lhs", "glis", "stored"),
                        latent_searches=(), budgets=(5, 10, 20, 30, 50, 100))
"""As ROSENBROCK_STAGED on the curved family (150 training plants, as in issue 17's figures)."""

CARTPOLE_MEDIUM = Protocol(
    # Explicit timing-model constants (this machine's fit: c0 = 52 us, c_it = 31 ns) make J, and
    # so the whole study, reproducible bit for bit on any machine.
    problem={"name": "cartpole", "options": {"T_exp": 40.0, "c0": 5e-5, "c_it": 3e-8}},
    # The quality of the training optima decides the study. With 100 GLIS experiments per
    # training plant their mean best J was +0.07 and Meta-GLIS reached -0.075 at 30 (the stored
    # optima -0.119); with 300, -0.098 and -0.160 (stored -0.175). The transfer pass then found a
    # better point for 22 of the 24 plants among the others' optima (mean best -0.229, for 552
    # more experiments, 8 % of the sweep's), and Meta-GLIS reaches -0.219 (stored -0.181),
    # better than the stored optima on 10 of the 12 test plants.
    train_plants=24, train_optimizer="glis", train_budget=300, keep=100, transfer=True,
    # Then each training plant runs 30 experiments of a first model's Meta-GLIS (720 more, 10 %
    # of the sweep's): on Rosenbrock with unconverged training optima (DE 20,000, 150 plants)
    # that took the latent Meta-GLIS on 40 new plants from 2.43 % to 1.31 % at 20 experiments.
    # Here it lowered the best point of 22 of the 24 plants, mean best J -0.255 -> -0.286.
    refine=30,
    latent_dim=3, lam=0.5, epochs=3000,
    # 24 held-out plants (issue 17): the figures above are from 12. On the 24, with the refine
    # pass and the transfer check, Meta-GLIS (stored+local) reaches -0.263 at 30 (stored -0.252,
    # latent -0.248, paper's Meta-GLIS -0.243), paired better than every other method at 20 and
    # 30; at 5 and 10 it is the stored optima. Without the check, one plant whose stored points
    # all lose the pole ended at J 8.85 and the mean at +0.101.
    test_plants=24, budget=30, glis_budget=30, reference="glis", reference_budget=30,
    methods=("meta-glis-lhs", "glis-warm", "nearest", "stored", "cmaes"),
    latent_searches=("meta-glis=linear", "meta-glis=pca"),
    # With 30 experiments, GLIS's default design of 2 n = 28 points would leave it two proposals.
    bound_plants=0, delta_glis=0.5, rbf_epsilon=0.5, budgets=(5, 10, 20, 30), outside_plants=6, glis_n_initial=10,
    train_options={"delta": 0.5, "eps": 0.5},
)
"""The MPC case study at 24 training and 24 held-out plants: several hours on this 2-core machine.
Measured on it: the sweep 200-630 s a plant (24 plants, 2 workers), the transfer pass 19 min, the
refine pass (24 plants x 30 experiments) 40 min, the start selection (up to 8 plants x 2 x 30
experiments) 20 min when its first 6 plants settle it, about 6 CPU-s an experiment: near-optimal
controllers run the whole 40 s with long horizons. The test stage (24 plants x 9 methods x up to
30) is 5,784 such experiments: with both cores to itself it ran 518 of them in 40 min, so about
7.5 h in all."""

CARTPOLE_PAPER = replace(CARTPOLE_MEDIUM, train_plants=200, train_budget=500, keep=500, test_plants=100,
                         bound_plants=300, transfer_nearest=24)
"""The paper's size (200 training plants x 500 experiments, 100 test plants) plus the bound of
Theorem 1 against GLIS in x on m = 300 further plants (k* = 294 at alpha 0.1, delta 0.05; m = 185
would give k* = m, the worst plant): for a Dask cluster (``calib benchmark cartpole --size paper
--scheduler tcp://host:8786``; every stage's plants go to the cluster). Projected from the
medium run's 0.53 CPU-s per experiment: sweep 100,000 experiments (14.7 CPU-h), test stage
100 plants x 8 methods x 30 (3.3 CPU-h), bound 300 plants x 3 x 30 (3.8 CPU-h); the transfer
pass tries the best points of the 24 nearest plants (as the medium protocol's 23 others), 4,800
experiments of good controllers that run the whole 40 s (1.7 s each on a worker, 2.3 h), and the
refine pass 200 x 30 = 6,000 more (2.8 h): about 27 CPU-h, 14 h on this 2-core machine, 25 min
on 64 workers."""

CARTPOLE_QUICK = replace(CARTPOLE_MEDIUM, problem={"name": "cartpole", "options": {"T_exp": 10.0, "c0": 5e-5, "c_it": 3e-8}},
                         train_plants=8, train_budget=60, keep=60, refine=10, test_plants=4, epochs=800, outside_plants=2)

PROTOCOLS: dict[str, Protocol] = {
    "cartpole": CARTPOLE_MEDIUM,
    "cartpole-paper": CARTPOLE_PAPER,
    "cartpole-quick": CARTPOLE_QUICK,
    "rosenbrock": ROSENBROCK_PAPER,
    "rosenbrock-quick": ROSENBROCK_QUICK,
    "curved": CURVED,
    "curved-quick": CURVED_QUICK,
    "rosenbrock-staged": ROSENBROCK_STAGED,
    "rosenbrock-staged-short": ROSENBROCK_STAGED_SHORT,
    "curved-staged": CURVED_STAGED,
}


def _model(dataset: Path, out: Path, kind: str, p: Protocol, workers: int | None = None, progress: Any = None,
           start_plants: int | None = None) -> Path:
    from calib.embed.fit import model_is_current
    from calib.pipeline import finish_model_start, train

    # Only the autoencoder, the protocol's subject, chooses its start: the other latent spaces
    # are compared by their latent search alone, so their start selection (an hour on the
    # medium cart-pole) would be spent for nothing.
    if start_plants is None:
        start_plants = p.start_plants if kind == "autoencoder" else 0
    tick = _stage(progress, "start selection experiments") if start_plants else None
    # A model fitted before the dataset's transfer or refine pass is refitted (a validation of the old
    # model then refuses to resume).
    if model_is_current(out, dataset):
        finish_model_start(out, dataset, plants=start_plants, workers=workers, progress=tick)
        return out
    settings: dict[str, Any] = {"latent_dim": p.latent_dim, "lam": p.lam, "seed": p.seed}
    if kind != "pca":
        settings["epochs"] = p.epochs
    # The model carries the Meta-GLIS settings the protocol validates: calibrate's defaults.
    train(dataset, out, kind=kind, settings=settings, calibration=calibration_settings(p), start_plants=start_plants,
          workers=workers, start_progress=tick)
    return out


def _stage(progress: Any, label: str, total: int | None = None) -> Callable[..., None] | None:
    """The stage's tick of ``progress``, its line made at the first tick: a stage a resumed
    run has nothing left to do in (a start already chosen) shows none."""
    if progress is None:
        return None
    line: list[Callable[..., None]] = []

    def tick(done: Any, total_now: int | None = None) -> None:
        if not line:
            line.append(progress(label, total if total_now is None else total_now))
        line[0](done, total_now)
    return tick


def calibration_settings(p: Protocol) -> "MetaGLISSettings":
    """The Meta-GLIS settings of a protocol (stored with its models, covered by its bounds)."""
    from calib.calibrate import MetaGLISSettings

    return MetaGLISSettings(budget=p.budget, n_initial=min(p.n_initial, p.budget), initial=p.initial,
                            transform=p.transform, delta=p.delta_glis, rbf_epsilon=p.rbf_epsilon)


def comparison_settings(p: Protocol, extra_models: tuple[str, ...] = ()) -> "ValidationSettings":
    """Validation settings of the method comparison on the held-out test plants."""
    from calib.validate import ValidationSettings

    return ValidationSettings(
        plants=p.test_plants, seed=p.seed + 1000, alpha=p.alpha, delta=p.delta, budget=p.budget,
        glis_budget=p.glis_budget, reference=p.reference, reference_budget=p.reference_budget,
        methods=("meta-glis",) + tuple(p.methods), n_initial=p.n_initial, initial=p.initial, transform=p.transform,
        glis_n_initial=p.glis_n_initial, delta_glis=p.delta_glis, rbf_epsilon=p.rbf_epsilon,
        extra_models=extra_models, require_bound=False,
    )


def bound_settings(p: Protocol) -> "ValidationSettings":
    """Settings of the bound run: calib's and the paper's Meta-GLIS against the reference and
    GLIS in x (unless GLIS in x is the reference) on m = bound_plants further plants."""
    methods = tuple(m for m in ("meta-glis", "meta-glis-lhs", "glis") if m != p.reference)
    return replace(comparison_settings(p), plants=p.bound_plants, seed=p.seed + 2000, methods=methods, require_bound=True)


def run_protocol(
    protocol: Protocol,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    log: Callable[[str], None] = print,
    progress: Callable[[str, int | None], Callable[..., None]] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a whole benchmark protocol into ``out``; returns the results table.

    ``progress(label, total)``, if given, is called once per long stage (the sweep, the transfer
    pass, the start selection, each validation) and returns that stage's ``tick(done, total)``,
    which counts experiments (as ``calib demo``'s).

    ``scheduler``/``dask_workers`` send the meta-dataset sweep and the validations (every plant
    of every stage) to a Dask cluster; the embeddings train in this process. A second benchmark
    into the same directory is refused while this one runs.
    """
    out = Path(out)
    with DirLock(out, "benchmark"):
        return _run_protocol(protocol, out, workers, scheduler, dask_workers, log, progress)


def _run_protocol(p: Protocol, out: Path, workers: int | None, scheduler: str | None, dask_workers: int | None,
                  log: Callable[[str], None], progress: Any) -> dict[str, Any]:
    from calib.dataset import SweepSettings, run_sweep
    from calib.validate import validate

    write_manifest(out, "benchmark", settings=_jsonable(asdict(p)), seeds={"train": p.seed}, problem=dict(p.problem))
    log(f"[1/4] meta-dataset: {p.train_plants} plants x {p.train_budget} experiments ({p.train_optimizer}), keep {p.keep}")
    run_sweep(dict(p.problem), out / "dataset", n=p.train_plants, seed=p.seed, workers=workers,
              scheduler=scheduler, dask_workers=dask_workers,
              settings=SweepSettings(optimizer=p.train_optimizer, budget=p.train_budget, keep=p.keep,
                                     optimizer_options=dict(p.train_options)),
              progress=_stage(progress, "meta-dataset experiments", p.train_plants * p.train_budget))
    if p.transfer:
        from calib.dataset.transfer import transfer_optima

        others = "every other plant" if p.transfer_nearest is None else f"the {p.transfer_nearest} nearest plants"
        log(f"[1/4] transfer pass: each plant tries the best point of {others}")
        transfer_optima(out / "dataset", nearest=p.transfer_nearest, workers=workers, scheduler=scheduler,
                        dask_workers=dask_workers, progress=_stage(progress, "transfer experiments"))
    if p.refine:
        from calib.dataset.refine import refine_optima

        log(f"[1/4] refine pass: each plant runs a first model's Meta-GLIS for {p.refine} experiments")
        first = out / "model-first"
        # Fitted once: the pass records its fit, and a refit would not match it on a resume.
        if not (first / "model.json").is_file():
            _model(out / "dataset", first, "autoencoder", p, workers, start_plants=0)
        refine_optima(out / "dataset", first, budget=p.refine, workers=workers, scheduler=scheduler,
                      dask_workers=dask_workers, progress=_stage(progress, "refine experiments"))
    kinds = ["autoencoder"] + sorted({e.partition("=")[2] for e in p.latent_searches} - {"autoencoder"})
    log(f"[2/4] embeddings with n_z = {p.latent_dim}: {', '.join(kinds)}")
    models = {k: _model(out / "dataset", out / f"model-{k}", k, p, workers, progress) for k in kinds}
    ae = models["autoencoder"]
    from calib.start import start_line

    log(f"[2/4] {start_line(ae)}")
    extra = [f"{how}={models[kind]}" for how, _, kind in (e.partition("=") for e in p.latent_searches)]
    log(f"[3/4] methods on {p.test_plants} held-out test plants, budget {p.budget}")
    base = comparison_settings(p, tuple(extra))
    validate(ae, out / "test", base, workers=workers, scheduler=scheduler, dask_workers=dask_workers,
             progress=_stage(progress, "test-plant experiments"))
    table = results_table(out / "test", p.budgets)
    if p.bound_plants:
        log(f"[4/4] bound of Theorem 1 on m = {p.bound_plants} further plants")
        validate(ae, out / "bound", bound_settings(p), workers=workers, scheduler=scheduler, dask_workers=dask_workers,
                 progress=_stage(progress, "bound experiments"))
    if p.outside_plants:
        log(f"[4/4] generalisation: {p.outside_plants} plants up to 10 % outside the training box")
        outside = replace(base, plants=p.outside_plants, seed=p.seed + 3000, methods=("meta-glis",) + tuple(
            m for m in p.methods if m == "glis"), extra_models=(), outside=0.1)
        validate(ae, out / "outside", outside, workers=workers, scheduler=scheduler, dask_workers=dask_workers,
                 progress=_stage(progress, "outside-plant experiments"))
        table["outside"] = results_table(out / "outside", p.budgets)
    write_json(out / "results.json", table)
    return table


def results_table(validation_dir: str | Path, budgets: tuple[int, ...], seed: int = 0) -> dict[str, Any]:
    """Per method: median and mean relative error against the reference at each budget; and
    ``comparisons``: each method against the best other method at each budget, paired over
    plants (:func:`calib.compare.all_against_best_baseline`). The reference is a baseline when it
    ran the methods' own budget (GLIS in x at 30 on the cart-pole, a family's GLIS at its
    budget), not when it stands in for the optimum (DE 200,000)."""
    from calib.compare import all_against_best_baseline, comparisons_dict
    from calib.manifest import read_manifest
    from calib.validate import reference_is_baseline

    vdir = Path(validation_dir)
    settings = read_manifest(vdir, "validation")["settings"]
    reference = settings["reference"]
    history = pd.read_parquet(vdir / "history.parquet")
    ref_best = history[history["method"] == reference].groupby("plant")["best_so_far"].min()
    rows: dict[str, Any] = {}
    for method, h in history.groupby("method"):
        if method == reference:
            continue
        row: dict[str, Any] = {}
        for b in budgets:
            at = h[h["eval"] < b].groupby("plant")["best_so_far"].min()
            plants = at.index.intersection(ref_best.index)
            if len(at) == 0 or h["eval"].max() + 1 < min(b, 1):
                continue
            psi = performance_gap(at.loc[plants].to_numpy(), ref_best.loc[plants].to_numpy())
            row[f"median_rel_err@{b}"] = float(np.median(psi))
            row[f"mean_best@{b}"] = float(at.mean())
        final = h.groupby("plant")["best_so_far"].min()
        plants = final.index.intersection(ref_best.index)
        row["median_rel_err@final"] = float(np.median(performance_gap(final.loc[plants].to_numpy(), ref_best.loc[plants].to_numpy())))
        row["mean_best@final"] = float(final.mean())
        row["failures"] = int((~h["ok"]).sum())
        row["evals"] = int(h.groupby("plant")["eval"].size().median())
        row["seconds_per_plant"] = float(h.groupby("plant")["method_seconds"].first().mean())
        rows[str(method)] = row
    runs = history if reference_is_baseline(history, settings) else history[history["method"] != reference]
    comparisons = all_against_best_baseline(runs, budgets, methods=list(rows), seed=seed)
    return {"reference": reference, "reference_mean_best": float(ref_best.mean()), "methods": rows,
            "comparisons": comparisons_dict(comparisons)}


def format_table(table: Mapping[str, Any]) -> str:
    """The results table as aligned text, methods as rows."""
    methods = table["methods"]
    def order(c: str) -> tuple:
        head, _, at = c.partition("@")
        return (head, int(at) if at.isdigit() else 10**9)

    cols = sorted({c for r in methods.values() for c in r}, key=order)
    lines = ["method".ljust(24) + "".join(c.rjust(22) for c in cols)]
    for name, row in methods.items():
        cells = []
        for c in cols:
            v = row.get(c)
            cells.append(("-" if v is None else (f"{v:.4%}" if c.startswith("median_rel") else f"{v:.5g}")).rjust(22))
        lines.append(name.ljust(24) + "".join(cells))
    if table.get("comparisons"):
        from calib.compare import format_comparisons, from_dict

        lines += ["", "each method against the best other method at each budget (paired over plants: "
                      "best value of the method - of the other, lower is better; better/worse only where the "
                      "95 % bootstrap interval excludes 0; W/T/L: plants won, tied, lost):",
                  format_comparisons([from_dict(c) for c in table["comparisons"]], with_method=True)]
    return "\n".join(lines)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


FAMILY_SIZES: dict[str, dict[str, int]] = {
    "small": {"train_plants": 12, "train_budget": 60, "keep": 60, "test_plants": 8, "budget": 20, "epochs": 800},
    "medium": {"train_plants": 24, "train_budget": 200, "keep": 100, "test_plants": 24, "budget": 30, "epochs": 3000},
}
"""Sizes of :func:`family_protocol` (a simulated family's experiment costs what the user's plant costs)."""


def family_protocol(problem: Mapping[str, Any], size: str = "small", **changes: Any) -> Protocol:
    """The benchmark for any family (a TOML file, a factory, a foreign FMU, a built-in one):
    the cart-pole protocol's design (GLIS sweep with the transfer pass, the autoencoder choosing
    its start, Meta-GLIS against the paper's Meta-GLIS, the stored optima and GLIS in x on
    held-out plants) at ``size``, with ``changes`` (Protocol fields, e.g. test_plants=4).
    The family is built here, so a bad spec is one error before any experiment."""
    from calib.problems import cached_family

    if size not in FAMILY_SIZES:
        raise ConfigError(f"size must be one of {sorted(FAMILY_SIZES)}, got {size!r}")
    family = cached_family(dict(problem))
    if family.x_space.dim < 2:
        raise ConfigError(f"problem {family.name!r} has {family.x_space.dim} hyperparameter; a latent space "
                          "needs at least 2")
    sized = {**FAMILY_SIZES[size], **{k: v for k, v in changes.items() if v is not None}}
    unknown = sorted(set(sized) - set(Protocol.__dataclass_fields__))
    if unknown:
        raise ConfigError(f"unknown protocol settings {unknown}")
    budget = int(sized["budget"])
    sized.setdefault("glis_budget", budget)
    sized.setdefault("reference_budget", budget)
    # No refine pass unless asked for (``refine=N``): it is measured on two families only, and
    # mixed on the one whose training optima were nearer converged (README).
    base = replace(CARTPOLE_MEDIUM, problem=dict(problem), methods=("meta-glis-lhs", "stored"), latent_searches=(), refine=0,
                   outside_plants=0, latent_dim=min(3, family.x_space.dim - 1),
                   budgets=tuple(b for b in (5, 10, 20, 30, 50, 100) if b < budget) + (budget,),
                   glis_n_initial=min(10, budget), n_initial=min(6, budget), train_options={"delta": 0.5, "eps": 0.5})
    return replace(base, **sized)


def protocol(name: str) -> Protocol:
    if name not in PROTOCOLS:
        raise ConfigError(f"unknown benchmark protocol {name!r}; choose from {sorted(PROTOCOLS)}")
    return PROTOCOLS[name]
