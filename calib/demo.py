"""``calib demo``: the whole pipeline on the shipped cart-pole FMU at small sizes.

meta-dataset (GLIS per training plant) -> 3-D autoencoder -> Meta-GLIS on new plants against
GLIS in x from a Latin hypercube -> the performance gaps and the bound of Theorem 1 -> an HTML
report.

The demo's guarantee is at a level that fits its size: alpha = 0.4, delta = 0.1 needs m = 10
validation plants (calib.bounds.minimum_validation_size), where the paper's alpha = 0.1, delta =
0.05 needs 185, more than a demo of ten minutes can run. The sizes are set by that budget. On a
quiet 2-core machine (8 min 55 s in all): the sweep of 560 experiments of 8 s 195 s, the
transfer pass 26 s, the start selection 55 s, the validation's 10 plants of 60 experiments
248 s (GLIS in x warm-started at theta_o, 30 more per plant, is left to ``calib validate
--method glis-warm``). Every stage writes a run directory under ``out``; running
the demo again in the same directory resumes where it stopped.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from calib.manifest import write_json, write_manifest


@dataclass(frozen=True)
class DemoSettings:
    """Sizes of the demo."""

    train_plants: int = 10
    """Training plants of the meta-dataset."""
    train_budget: int = 56
    """Closed-loop experiments per training plant (GLIS, as the authors); 56 rather than 100 pays
    for the transfer pass and the start selection within the demo's 10 minutes."""
    transfer: bool = True
    """Then try every training plant's best point on the other plants (calib.dataset.transfer)."""
    T_exp: float = 8.0
    """Length of one experiment, s (the paper: 40 s). With 10 s, 80 experiments per training
    plant and 3 selection plants the demo took 12 min 45 s on a quiet 2-core machine of this
    workplace (9 min 37 s on an earlier, faster one); a validation plant's good controllers run
    the whole experiment, so its length sets the validation's time (334 s at 10 s, 250 s at 8 s)."""
    latent_dim: int = 3
    """Latent dimension n_z of the autoencoder."""
    lam: float = 0.5
    """Rank weight lambda of the autoencoder loss (the paper's MPC value)."""
    epochs: int = 1500
    """Autoencoder epoch cap (early stopping usually ends sooner)."""
    start_plants: int = 2
    """Selection plants on which the model chooses how Meta-GLIS starts (calib.start)."""
    test_plants: int = 10
    """New plants calibrated by every method (m of the bound: at least
    minimum_validation_size(alpha, delta), else the demo says it has no bound)."""
    budget: int = 30
    """Experiments per new plant and method."""
    baselines: tuple[str, ...] = ()
    """Methods run on the new plants besides Meta-GLIS and GLIS in x (the reference of the bound)."""
    n_initial: int = 6
    """Initial latent points of Meta-GLIS."""
    seed: int = 0
    """Seed of the training sweep; the test plants use seed + 1000."""
    alpha: float = 0.4
    """The guarantee holds for at least 1 - alpha of new plants (the paper: 0.1)..."""
    delta: float = 0.1
    """...with probability at least 1 - delta over the validation plants."""

    @property
    def bounded(self) -> bool:
        """Whether the test plants are enough for the bound at (alpha, delta)."""
        from calib.bounds import minimum_validation_size

        return self.test_plants >= minimum_validation_size(self.alpha, self.delta)


SMOKE = DemoSettings(train_plants=3, train_budget=12, T_exp=2.0, epochs=30, start_plants=2, test_plants=5, budget=6, n_initial=3,
                     alpha=0.5, delta=0.2, baselines=("glis-warm",))
"""Tiny sizes for CI (with the warm-started GLIS too, so CI runs it); 5 plants give a bound only
at the loose level alpha = 0.5, delta = 0.2."""


def run_demo(out: str | Path, settings: DemoSettings = DemoSettings(), *, workers: int | None = None,
             log: Callable[[str], None] = print, progress: Any = None) -> dict[str, Any]:
    """Run (or resume) the demo into ``out``; returns the summary (also in summary.json)."""
    from calib.calibrate import MetaGLISSettings
    from calib.dataset import SweepSettings, run_sweep
    from calib.embed.fit import model_is_current
    from calib.pipeline import finish_model_start, train
    from calib.report import render_report
    from calib.start import start_line
    from calib.validate import ValidationSettings, validate

    s = settings
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, "demo", settings=asdict(s), seeds={"train": s.seed, "test": s.seed + 1000},
                   problem={"name": "cartpole", "options": {"T_exp": s.T_exp}})
    problem = {"name": "cartpole", "options": {"T_exp": s.T_exp}}

    log(f"[1/4] meta-dataset: {s.train_plants} cart-pole plants x {s.train_budget} closed-loop experiments of {s.T_exp:g} s (GLIS)")
    run_sweep(problem, out / "dataset", n=s.train_plants, seed=s.seed, workers=workers,
              settings=SweepSettings(optimizer="glis", budget=s.train_budget, keep=s.train_budget,
                                     optimizer_options={"delta": 0.5, "eps": 0.5}),
              progress=progress("meta-dataset experiments", s.train_plants * s.train_budget) if progress else None)

    if s.transfer:
        from calib.dataset.transfer import transfer_optima

        log(f"[1/4] transfer pass: every training plant tries the best point of the other {s.train_plants - 1}")
        tick = progress("transfer experiments", None) if progress else None
        transfer_optima(out / "dataset", workers=workers, progress=tick)

    log(f"[2/4] autoencoder: 14 hyperparameters -> {s.latent_dim}-D latent space")
    model = out / "model"
    # The model carries the Meta-GLIS settings the demo validates: calibrate's defaults.
    calibration = MetaGLISSettings(budget=s.budget, n_initial=s.n_initial, delta=0.5, rbf_epsilon=0.5)
    tick = progress("start selection experiments", None) if progress else None
    if not model_is_current(model, out / "dataset"):
        train(out / "dataset", model, kind="autoencoder", calibration=calibration, start_plants=s.start_plants,
              settings={"latent_dim": s.latent_dim, "lam": s.lam, "epochs": s.epochs, "seed": s.seed},
              workers=workers, start_progress=tick)
    else:
        finish_model_start(model, out / "dataset", plants=s.start_plants, workers=workers, progress=tick)
    log(f"[2/4] {start_line(model)}")

    log(f"[3/4] {s.test_plants} new plants: Meta-GLIS vs GLIS in x, {s.budget} experiments each"
        + (f"; bound at alpha = {s.alpha}, delta = {s.delta}" if s.bounded else ""))
    vs = ValidationSettings(
        plants=s.test_plants, seed=s.seed + 1000, alpha=s.alpha, delta=s.delta, reference="glis",
        reference_budget=s.budget, methods=("meta-glis",) + tuple(s.baselines), require_bound=s.bounded,
    )
    tick = progress("validation experiments", None) if progress else None
    validate(model, out / "validation", vs, workers=workers,
             progress=(lambda done, total: tick(done, total)) if tick else None)

    log("[4/4] report")
    rep = render_report(out, out / "report.html", title="calib demo: cart-pole MPC calibration")
    summary = summarise(out / "validation", s.budget)
    summary["guarantee"] = guarantee(out / "validation", "meta-glis vs glis", s)
    summary["report"] = str(rep.path)
    write_json(out / "summary.json", summary)
    return summary


def summarise(validation_dir: Path, budget: int) -> dict[str, Any]:
    final = pd.read_parquet(validation_dir / "final.parquet")
    means = final.groupby("method")["best_f"].mean().to_dict()
    fails = final.groupby("method")["failures"].sum().to_dict()
    wide = final.pivot(index="plant", columns="method", values="best_f")
    wins = int((wide["meta-glis"] <= wide.drop(columns="meta-glis").min(axis=1)).sum()) if "meta-glis" in wide else 0
    from calib.compare import paired

    both = wide[["meta-glis", "glis"]].dropna() if {"meta-glis", "glis"} <= set(wide) else None
    versus = None if both is None else paired(both["meta-glis"].to_numpy(), both["glis"].to_numpy(),
                                              names=("meta-glis", "glis"), budget=budget).to_dict()
    return {"budget": budget, "mean_best_J": means, "failed_experiments": fails, "meta_glis_wins": wins,
            "plants": int(len(wide)), "versus_glis": versus}


def guarantee(validation_dir: Path, comparison: str, s: DemoSettings) -> dict[str, Any]:
    """The bound of one comparison as the validation wrote it, with the levels it holds at."""
    import json

    from calib.bounds import minimum_validation_size

    entry = json.loads((validation_dir / "bounds.json").read_text()).get(comparison) or {}
    return {"comparison": comparison, "alpha": s.alpha, "delta": s.delta, "m": s.test_plants,
            "needs_m": minimum_validation_size(s.alpha, s.delta), "budget": s.budget,
            "bound": entry.get("bound"), "error": entry.get("error")}


def guarantee_line(g: dict[str, Any]) -> str:
    """The demo's guarantee in words, labelled with its (demo-sized) level."""
    b = g.get("bound")
    if not b:
        return (f"No guarantee: {g['m']} validation plants are too few for the bound at alpha = {g['alpha']:g}, "
                f"delta = {g['delta']:g} (it needs m >= {g['needs_m']}).")
    psi = b["bound"]
    # Psi = (J_meta - J_glis) / |J_glis| <= bound: Meta-GLIS's J is at most bound |J_glis| above GLIS's.
    outcome = (f"at most {psi:.1%} of |J| above" if psi >= 0 else f"at least {-psi:.1%} of |J| below")
    return (f"Guarantee at the demo's level alpha = {g['alpha']:g}, delta = {g['delta']:g} (m = {b['m']} plants; the "
            f"paper's alpha = 0.1 needs m >= 185): with probability {1 - g['delta']:.0%}, on at least "
            f"{1 - g['alpha']:.0%} of new plants of this family Meta-GLIS's best J after {g['budget']} experiments is "
            f"{outcome} that of GLIS in x after {g['budget']} (Psi_(k*) = {psi:+.4g}, k* = {b['k_star']}).")


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """What ``calib demo`` prints at the end; the last line is the guarantee."""
    m = summary["mean_best_J"]
    lines = [
        f"Meta-GLIS   mean best J after {summary['budget']} experiments: {m.get('meta-glis', float('nan')):+.3f}"
        "  (J is the closed-loop cost: lower is better)",
        f"GLIS in x   (Latin hypercube start):                  {m.get('glis', float('nan')):+.3f}",
    ]
    if "glis-warm" in m:
        lines.append(f"GLIS in x   (warm start at the theta_o optimum):      {m['glis-warm']:+.3f}")
    lines += [
        f"Meta-GLIS best on {summary['meta_glis_wins']} of {summary['plants']} new plants; "
        f"failed experiments: {sum(summary['failed_experiments'].values())}",
    ]
    v = summary.get("versus_glis")
    if v:
        lines.append(f"Meta-GLIS - GLIS in x, paired over {v['plants']} plants: mean {v['mean_difference']:+.3f}, "
                     f"median {v['median_difference']:+.3f}, 95 % interval [{v['low']:+.3f}, {v['high']:+.3f}], "
                     f"wins/ties/losses {v['wins']}/{v['ties']}/{v['losses']}: {v['verdict']}")
    lines.append(f"report: {summary['report']}")
    if "guarantee" in summary:
        lines.append(guarantee_line(summary["guarantee"]))
    return lines


__all__ = ["SMOKE", "DemoSettings", "run_demo", "summary_lines"]
