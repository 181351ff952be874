"""``calib validate``: Meta-GLIS against full-space optimisation on new plants, with the bound."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import progress_bar, user_errors


@user_errors
def validate(
    model_dir: Annotated[Path, typer.Argument(help="Model directory written by `calib train`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Validation run directory (re-run the same command to resume).")],
    plants: Annotated[int, typer.Option("--plants", "-m", help="Number m of new validation plants drawn from p(theta) (the bound at alpha 0.1, delta 0.05 needs m >= 185).")] = 200,
    seed: Annotated[int, typer.Option(help="Seed of the validation plants; must differ from the training sweep's seed.")] = 1000,
    alpha: Annotated[float, typer.Option(help="The guarantee holds with probability 1 - alpha per new plant.")] = 0.1,
    delta: Annotated[float, typer.Option(help="...and with confidence 1 - delta over the validation set.")] = 0.05,
    budget: Annotated[int, typer.Option(help="Experiments per plant for Meta-GLIS and the meta-learning baselines.")] = 100,
    glis_budget: Annotated[int, typer.Option(help="Experiments per plant for GLIS in the full space x.")] = 100,
    reference: Annotated[str, typer.Option(help="Reference optimiser in x (de, cmaes, glis).")] = "de",
    reference_budget: Annotated[int, typer.Option(help="Experiments per plant for the reference optimiser.")] = 4000,
    method: Annotated[Optional[list[str]], typer.Option("--method", help="Methods besides the reference (repeatable): meta-glis, meta-glis-lhs (the paper's), glis, glis-warm, stored, nearest, cmaes.")] = None,
    extra_model: Annotated[Optional[list[Path]], typer.Option("--extra-model", help="Another model directory searched by the same Meta-GLIS (repeatable).")] = None,
    dataset: Annotated[Optional[Path], typer.Option(help="Training dataset (for stored-optima baselines); defaults to the model's.")] = None,
    n_initial: Annotated[int, typer.Option(help="Initial latent points of Meta-GLIS.")] = 6,
    initial: Annotated[str, typer.Option(help="Meta-GLIS's initial latent points: data (encoded representative training optima), nearest (those of the plants nearest in theta) or lhs (a Latin hypercube).")] = "data",
    transform: Annotated[str, typer.Option(help="What every GLIS interpolates: log (log of f above its best, resolves the bottom) or none (f, as in the paper).")] = "log",
    glis_delta: Annotated[float, typer.Option(help="GLIS exploration weight in x and z.")] = 0.1,
    rbf_epsilon: Annotated[float, typer.Option(help="GLIS RBF shape parameter.")] = 1.0,
    workers: Annotated[int, typer.Option(help="Parallel worker processes (0: all cores).")] = 0,
    scheduler: Annotated[Optional[str], typer.Option(help="Run the plants on an existing Dask cluster at this address, e.g. tcp://host:8786 (the model and dataset directories must be readable there).")] = None,
    dask_workers: Annotated[Optional[int], typer.Option(help="Start a local Dask cluster with this many worker processes.")] = None,
    no_bound: Annotated[bool, typer.Option("--no-bound", help="Run even when m is too small for the bound (report the gaps only).")] = False,
) -> None:
    """Validate a latent space on m new plants: Psi, its empirical CDF and the bound of Theorem 1."""
    from calib.validate import ValidationSettings, validate as run_validation

    settings = ValidationSettings(
        plants=plants, seed=seed, alpha=alpha, delta=delta, budget=budget, glis_budget=glis_budget,
        reference=reference, reference_budget=reference_budget, methods=tuple(method or ("meta-glis", "glis")),
        n_initial=n_initial, initial=initial, transform=transform, delta_glis=glis_delta, rbf_epsilon=rbf_epsilon,
        extra_models=tuple(str(p) for p in extra_model or ()), require_bound=not no_bound,
    )
    with progress_bar() as bar:
        task = bar.add_task("validation plants", total=plants, status="")
        bounds = run_validation(model_dir, out, settings, dataset_dir=dataset, workers=workers or None,
                                scheduler=scheduler, dask_workers=dask_workers,
                                progress=lambda done, total: bar.update(task, completed=done))
    for name, entry in bounds.items():
        b = entry["bound"]
        if b is None:
            typer.echo(f"{name}: no bound ({entry['error']})")
        else:
            typer.echo(f"{name}: Psi_(k*) = {b['bound']:.4g} (k* = {b['k_star']} of m = {b['m']}, eps_m = {b['eps_m']:.4g}); "
                       f"empirical {1 - alpha:.0%} quantile {b['empirical_quantile']:.4g}")
    typer.echo(f"results in {out}")
