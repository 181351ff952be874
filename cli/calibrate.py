"""``calib calibrate``: Meta-GLIS on one new plant."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import user_errors


@user_errors
def calibrate(
    model_dir: Annotated[Path, typer.Argument(help="Model directory written by `calib train`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory to write the history, best point and manifest to.")],
    problem: Annotated[Optional[str], typer.Option(help="Problem family; defaults to the one the model was trained on.")] = None,
    problem_option: Annotated[Optional[list[str]], typer.Option("--problem-option", help="Family option key=value (repeatable).")] = None,
    theta: Annotated[Optional[list[str]], typer.Option("--theta", help="Plant parameter name=value (repeatable); unnamed ones sit at the centre of the box.")] = None,
    theta_vector: Annotated[Optional[str], typer.Option(help="The whole theta vector as comma-separated numbers, in the family's order.")] = None,
    budget: Annotated[int, typer.Option(help="Number of experiments on the plant.")] = 30,
    n_initial: Annotated[int, typer.Option(help="Number of initial latent points.")] = 6,
    initial: Annotated[str, typer.Option(help="Initial latent points: 'data' (encoded representative training optima), 'nearest' (encoded optima of the training plants nearest in theta) or 'lhs' (a Latin hypercube, as in the paper).")] = "data",
    dataset: Annotated[Optional[Path], typer.Option(help="Training meta-dataset for the 'data' and 'nearest' designs; defaults to the one the model was trained on.")] = None,
    transform: Annotated[str, typer.Option(help="What GLIS interpolates: log (log of f above its best, resolves the bottom) or none (f, as in the paper).")] = "log",
    delta: Annotated[float, typer.Option(help="GLIS exploration weight (0.5 for MPC tuning, 0.1 for Rosenbrock).")] = 0.5,
    rbf_epsilon: Annotated[float, typer.Option(help="GLIS RBF shape parameter.")] = 0.5,
    seed: Annotated[int, typer.Option(help="Seed of Meta-GLIS's initial design and search.")] = 0,
    experiment_seed: Annotated[int, typer.Option(help="Seed of the experiments' noise (same for every evaluation).")] = 0,
) -> None:
    """Calibrate one plant by GLIS in the model's latent space and save every experiment."""
    import warnings

    from calib.calibrate import MetaGLISSettings, calibrate as run_calibration, save_calibration, theta_from_options
    from calib.embed import load_embedding
    from calib.manifest import read_manifest
    from calib.problems import parse_options, resolve_family

    manifest = read_manifest(model_dir, "model")
    spec = manifest.get("problem", {}).get("spec") if problem is None else {"name": problem, "options": {}}
    if not spec:
        raise typer.BadParameter("the model does not record its problem; pass --problem")
    family = resolve_family(spec, parse_options(problem_option))
    embedding = load_embedding(model_dir)
    vector = [float(v) for v in theta_vector.split(",")] if theta_vector else None
    th = theta_from_options(family, parse_options(theta), vector)
    train_space = manifest.get("problem", {}).get("theta_space")
    if train_space is not None:
        embedding.theta_space = train_space
    settings = MetaGLISSettings(budget=budget, n_initial=n_initial, initial=initial, transform=transform, delta=delta,
                                rbf_epsilon=rbf_epsilon, seed=seed)
    stored = None
    if initial != "lhs":
        dataset = dataset or manifest.get("inputs", {}).get("dataset_dir")
        if not dataset or not Path(dataset).is_dir():
            raise typer.BadParameter(f"--initial {initial} needs the training dataset, and {dataset or 'none'} is not a "
                                     "directory; pass --dataset DIR or use --initial lhs")
        from calib.stored import load_stored

        stored = load_stored(dataset, family.spec)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_calibration(family, th, embedding, settings, experiment_seed=experiment_seed, stored=stored)
    warning = next((str(w.message) for w in caught if "outside the training" in str(w.message)), None)
    if warning:
        typer.echo(f"warning: {warning}", err=True)
    save_calibration(out, result, family=family, theta=th, settings=settings, model_dir=model_dir,
                     experiment_seed=experiment_seed, warning=warning)
    fails = int((~result.history["ok"]).sum())
    typer.echo(f"best f = {result.best_f:.6g} after {len(result.history)} experiments ({fails} failed); "
               f"best x written to {out / 'result.json'}")
