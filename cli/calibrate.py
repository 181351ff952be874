"""``calib calibrate``: Meta-GLIS on one new plant."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import progress_bar, user_errors


@user_errors
def calibrate(
    model_dir: Annotated[Path, typer.Argument(help="Model directory written by `calib train`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="New directory for the history, best point and manifest (an existing calibration is never overwritten).")],
    problem: Annotated[Optional[str], typer.Option(help="Problem family; defaults to the one the model was trained on.")] = None,
    problem_option: Annotated[Optional[list[str]], typer.Option("--problem-option", "-p", help="Family option key=value (repeatable).")] = None,
    theta: Annotated[Optional[list[str]], typer.Option("--theta", help="Plant parameter name=value (repeatable); unnamed ones sit at the centre of the box.")] = None,
    theta_vector: Annotated[Optional[str], typer.Option(help="The whole theta vector as comma-separated numbers, in the family's order.")] = None,
    budget: Annotated[Optional[int], typer.Option(help="Number of experiments on the plant (default: the model's).")] = None,
    n_initial: Annotated[Optional[int], typer.Option(help="Number of initial latent points (default: the model's).")] = None,
    initial: Annotated[Optional[str], typer.Option(help="Initial latent points: 'data' (encoded representative training optima), 'nearest' (encoded optima of the training plants nearest in theta) or 'lhs' (a Latin hypercube, as in the paper); default: the model's.")] = None,
    dataset: Annotated[Optional[Path], typer.Option(help="Training meta-dataset for the 'data' and 'nearest' designs; defaults to the one the model was trained on.")] = None,
    transform: Annotated[Optional[str], typer.Option(help="What GLIS interpolates: log (log of f above its best) or none (f, as in the paper); default: the model's.")] = None,
    delta: Annotated[Optional[float], typer.Option(help="GLIS exploration weight (default: the model's).")] = None,
    rbf_epsilon: Annotated[Optional[float], typer.Option(help="GLIS RBF shape parameter (default: the model's).")] = None,
    seed: Annotated[Optional[int], typer.Option(min=0, help="Seed of Meta-GLIS's initial design and search (default: the model's).")] = None,
    stages: Annotated[Optional[str], typer.Option(help="What Meta-GLIS runs, '+'-joined in this order: stored (the exact optima of the training plants nearest in theta), latent (GLIS in the latent space), local (a search in x from the best point: CMA-ES, or GLIS with at most two hyperparameters); 'latent' alone is the unstaged Meta-GLIS; default: the model's (the start calib train chose: stored+local or latent).")] = None,
    experiment_seed: Annotated[int, typer.Option(min=0, help="Seed of the experiments' noise (same for every evaluation).")] = 0,
    external: Annotated[bool, typer.Option("--external", help="Start a session for experiments calib does not run (a real machine): `calib ask OUT` gives each point, `calib tell OUT` records its result. Theta is optional.")] = False,
) -> None:
    """Calibrate one plant with Meta-GLIS (stored optima, GLIS in the model's latent space, a local
    search in x) and save every experiment, each with the stage that proposed it.

    Meta-GLIS runs with the settings stored with the model unless an option changes them; the
    command says which validated guarantee applies to the settings it ran.
    """
    import warnings

    from calib.calibrate import model_settings
    from calib.dataset.store import JOURNAL
    from calib.pipeline import calibrate_plant
    from calib.problems import parse_options

    changes = {"budget": budget, "n_initial": n_initial, "initial": initial, "transform": transform, "delta": delta,
               "rbf_epsilon": rbf_epsilon, "seed": seed, "stages": stages}
    if external:
        from calib_cli.session import start

        start(model_dir, out, problem=problem, problem_option=problem_option, theta=theta, theta_vector=theta_vector,
              dataset=dataset, changes={k: v for k, v in changes.items() if v is not None})
        return
    th = [float(v) for v in theta_vector.split(",")] if theta_vector else parse_options(theta, "--theta")
    total = budget or model_settings(model_dir).budget
    if (out / JOURNAL).is_file() and not (out / "manifest.json").is_file():
        typer.echo(f"resuming the interrupted calibration in {out}", err=True)
    with warnings.catch_warnings(), progress_bar() as bar:
        warnings.simplefilter("ignore")  # the warning that matters is printed as one line below
        task = bar.add_task("calibration experiments", total=total, status="")
        run = calibrate_plant(model_dir, th, out, settings={k: v for k, v in changes.items() if v is not None},
                              problem=problem, problem_options=parse_options(problem_option), dataset=dataset,
                              experiment_seed=experiment_seed, progress=lambda n: bar.update(task, completed=n))
    if run.warning:
        typer.echo(f"warning: {run.warning}", err=True)
    fails = int((~run.result.history["ok"]).sum())
    typer.echo(f"best f = {run.best_f:.6g} after {len(run.result.history)} experiments ({fails} failed); "
               f"best x written to {out / 'result.json'}")
    for line in run.guarantee:
        typer.echo(line)
