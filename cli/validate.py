"""``calib validate``: Meta-GLIS against full-space optimisation on new plants, with the bound."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import progress_bar, user_errors

# The library's defaults (calib.validate.ValidationSettings), written out so that `calib --help`
# does not import the pipeline; tests/cli/test_commands.py checks they are the same.
PLANTS, SEED, ALPHA, DELTA, REFERENCE, REFERENCE_BUDGET, METHODS = 200, 1000, 0.1, 0.05, "de", 4000, ("meta-glis", "glis")


@user_errors
def validate(
    model_dir: Annotated[Path, typer.Argument(help="Model directory written by `calib train`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Validation run directory (re-run the same command to resume).")],
    plants: Annotated[int, typer.Option("--plants", "-m", help="Number m of new validation plants drawn from p(theta) (the bound at alpha 0.1, delta 0.05 needs m >= 185).")] = PLANTS,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the validation plants; must differ from the training sweep's seed.")] = SEED,
    alpha: Annotated[float, typer.Option(help="The guarantee holds with probability 1 - alpha per new plant.")] = ALPHA,
    delta: Annotated[float, typer.Option(help="...and with confidence 1 - delta over the validation set.")] = DELTA,
    budget: Annotated[Optional[int], typer.Option(help="Experiments per plant for Meta-GLIS and the meta-learning baselines (default: the model's Meta-GLIS budget).")] = None,
    glis_budget: Annotated[Optional[int], typer.Option(help="Experiments per plant for GLIS in the full space x (default: --budget).")] = None,
    reference: Annotated[str, typer.Option(help="Reference optimiser in x (de, cmaes, glis).")] = REFERENCE,
    reference_budget: Annotated[int, typer.Option(help="Experiments per plant for the reference optimiser.")] = REFERENCE_BUDGET,
    method: Annotated[Optional[list[str]], typer.Option("--method", help="Methods besides Meta-GLIS (always run: the bound is about it) and the reference (repeatable; default glis): meta-glis (staged: stored optima, latent, local), meta-glis:STAGES (e.g. meta-glis:latent, calib's Meta-GLIS before the stages), meta-glis-lhs (the paper's), glis, glis-warm, stored, nearest, cmaes.")] = None,
    extra_model: Annotated[Optional[list[str]], typer.Option("--extra-model", help="Another model directory searched in its latent space, [how=]DIR (how: meta-glis, floor, nelder-mead, de, cmaes, random; repeatable). Named by its directory.")] = None,
    dataset: Annotated[Optional[Path], typer.Option(help="Training dataset (for stored-optima baselines); defaults to the model's.")] = None,
    n_initial: Annotated[Optional[int], typer.Option(help="Initial latent points of Meta-GLIS (default: the model's).")] = None,
    initial: Annotated[Optional[str], typer.Option(help="Meta-GLIS's initial latent points: data, nearest or lhs (default: the model's).")] = None,
    transform: Annotated[Optional[str], typer.Option(help="What every GLIS interpolates: log or none (default: the model's).")] = None,
    glis_delta: Annotated[Optional[float], typer.Option(help="GLIS exploration weight in x and z (default: the model's).")] = None,
    rbf_epsilon: Annotated[Optional[float], typer.Option(help="GLIS RBF shape parameter (default: the model's).")] = None,
    stages: Annotated[Optional[str], typer.Option(help="Stages of Meta-GLIS: '+'-joined subset of stored+latent+local (default: the model's).")] = None,
    workers: Annotated[int, typer.Option(help="Parallel worker processes (0: all cores).")] = 0,
    scheduler: Annotated[Optional[str], typer.Option(help="Run the plants on an existing Dask cluster at this address, e.g. tcp://host:8786 (the model and dataset directories must be readable there).")] = None,
    dask_workers: Annotated[Optional[int], typer.Option(help="Start a local Dask cluster with this many worker processes.")] = None,
    no_bound: Annotated[bool, typer.Option("--no-bound", help="Run even when m is too small for the bound (report the gaps only).")] = False,
) -> None:
    """Validate a latent space on m new plants: Psi, its empirical CDF and the bound of Theorem 1."""
    from calib.compare import format_comparisons
    from calib.manifest import read_manifest
    from calib.validate import ValidationSettings, validate as run_validation
    from calib.validate import results as validation_results

    settings = ValidationSettings(
        plants=plants, seed=seed, alpha=alpha, delta=delta, budget=budget, glis_budget=glis_budget,
        reference=reference, reference_budget=reference_budget, methods=_methods(method),
        n_initial=n_initial, initial=initial, transform=transform, delta_glis=glis_delta, rbf_epsilon=rbf_epsilon,
        stages=stages, extra_models=tuple(extra_model or ()), require_bound=not no_bound,
    )
    with progress_bar() as bar:
        task = bar.add_task("validation experiments", total=None, status=f"{plants} plants")
        started: list[int] = []

        def show(done: int, total: int) -> None:
            if not started:  # the first call counts the plants finished by earlier runs
                started.append(done)
                if done:
                    typer.echo(f"resuming the validation in {out}: {round(done / total * plants)} of {plants} plants "
                               "finished earlier; plants left in flight go on from their logged experiments", err=True)
            bar.update(task, completed=done, total=total)

        bounds = run_validation(model_dir, out, settings, dataset_dir=dataset, workers=workers or None,
                                scheduler=scheduler, dask_workers=dask_workers, progress=show)
    for name, entry in bounds.items():
        b = entry["bound"]
        if b is None:
            typer.echo(f"{name}: no bound ({entry['error']}; --no-bound ran it without one)")
        else:
            typer.echo(f"{name}: Psi_(k*) = {b['bound']:.4g} (k* = {b['k_star']} of m = {b['m']}, eps_m = {b['eps_m']:.4g}); "
                       f"empirical {1 - alpha:.0%} quantile {b['empirical_quantile']:.4g}")
    table, comparisons = validation_results(out)
    typer.echo("mean best value per method and budget (lower is better; the reference at its own budget):")
    typer.echo(table.to_string(float_format=lambda v: f"{v:.6g}", na_rep="-"))
    if comparisons:
        typer.echo(f"{comparisons[0].method} against the best other method at each budget (paired over plants; "
                   "better/worse only where the 95 % interval excludes 0):")
        typer.echo(format_comparisons(comparisons))
    covers = read_manifest(out, "validation")["covers"]
    typer.echo(("the bound covers" if any(e["bound"] for e in bounds.values()) else "no bound; it would cover")
               + " Meta-GLIS with " + ", ".join(f"{k}={v}" for k, v in covers.items())
               + " (calib calibrate uses the model's settings by default)")
    typer.echo(f"results in {out}")


def _methods(given: list[str] | None) -> tuple[str, ...]:
    """Meta-GLIS first (the subject of the bound), then the given baselines (default: glis)."""
    rest = [m for m in dict.fromkeys(given or METHODS) if m != "meta-glis"]
    return ("meta-glis", *rest)
