"""``calib benchmark``: the paper's protocols and calib's own, end to end."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from calib_cli.common import progress_bar, stage_progress, user_errors

app = typer.Typer(help="Run a benchmark protocol end to end (dataset, embeddings, methods on held-out plants, bound).",
                  no_args_is_help=True)


def _run(p: Any, out: Path, workers: int, scheduler: str | None = None, dask_workers: int | None = None) -> None:
    """Run protocol ``p`` (calib.benchmark.Protocol) into ``out`` and print its table."""
    from calib.benchmark import format_table, run_protocol

    with progress_bar() as bar:
        table = run_protocol(p, out, workers=workers or None, scheduler=scheduler,
                             dask_workers=dask_workers, log=bar.console.print if bar.console else typer.echo,
                             progress=stage_progress(bar))
    typer.echo(f"reference {table['reference']}: mean best {table['reference_mean_best']:.6g}")
    typer.echo(format_table(table))
    typer.echo(f"results in {out}; render with: calib report {out} -o {out}/report.html")


@app.command()
@user_errors
def rosenbrock(
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory (re-run the same command to resume).")] = Path("runs/bench-rosenbrock"),
    quick: Annotated[bool, typer.Option(help="A small version that runs in a few minutes (used in CI).")] = False,
    workers: Annotated[int, typer.Option(help="Worker processes (0: all cores).")] = 0,
) -> None:
    """The paper's Rosenbrock protocol: N = 500 training plants, 100 test plants, m = 1000 for the bound."""
    from calib.benchmark import protocol

    _run(protocol("rosenbrock-quick" if quick else "rosenbrock"), out, workers)


@app.command()
@user_errors
def curved(
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory (re-run the same command to resume).")] = Path("runs/bench-curved"),
    quick: Annotated[bool, typer.Option(help="A small version that runs in a few minutes.")] = False,
    workers: Annotated[int, typer.Option(help="Worker processes (0: all cores).")] = 0,
) -> None:
    """Optima on a curved 3-D manifold of [0, 1]^20: autoencoder latent against PCA latent."""
    from calib.benchmark import protocol

    _run(protocol("curved-quick" if quick else "curved"), out, workers)


@app.command()
@user_errors
def cartpole(
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory (re-run the same command to resume).")] = Path("runs/bench-cartpole"),
    size: Annotated[str, typer.Option(help="quick (minutes), medium (several hours on 2 cores: 24 training plants x 300 experiments, their transfer and refine passes, 24 test plants, 40 s experiments) or paper (200 training, 100 test plants: use a Dask cluster).")] = "medium",
    workers: Annotated[int, typer.Option(help="Local worker processes (0: all cores).")] = 0,
    scheduler: Annotated[Optional[str], typer.Option(help="Dask scheduler address (tcp://host:8786) for the sweep and the validations.")] = None,
    dask_workers: Annotated[Optional[int], typer.Option(help="Start a local Dask cluster with this many workers for the sweep and the validations.")] = None,
) -> None:
    """The MPC case study: Meta-GLIS against GLIS in x (warm and Latin hypercube), stored optima, PCA, linear decoder, CMA-ES."""
    names = {"quick": "cartpole-quick", "medium": "cartpole", "paper": "cartpole-paper"}
    if size not in names:
        raise typer.BadParameter(f"size must be one of {sorted(names)}, got {size!r}")
    from calib.benchmark import protocol

    _run(protocol(names[size]), out, workers, scheduler, dask_workers)


@app.command()
@user_errors
def family(
    problem: Annotated[str, typer.Option(help="Problem family: a TOML file, package.module:factory, or a built-in name.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory (re-run the same command to resume).")],
    problem_option: Annotated[Optional[list[str]], typer.Option("--problem-option", "-p", help="Family option key=value (repeatable).")] = None,
    size: Annotated[str, typer.Option(help="small (12 training plants x 60 GLIS experiments, 8 test plants x 20) or medium (24 x 200, 24 x 30).")] = "small",
    train_plants: Annotated[Optional[int], typer.Option(min=2, help="Training plants (overrides the size).")] = None,
    train_budget: Annotated[Optional[int], typer.Option(min=2, help="GLIS experiments per training plant.")] = None,
    test_plants: Annotated[Optional[int], typer.Option(min=1, help="Held-out test plants.")] = None,
    budget: Annotated[Optional[int], typer.Option(min=2, help="Experiments per test plant and method.")] = None,
    start_plants: Annotated[Optional[int], typer.Option(min=0, help="Selection plants on which the model chooses its start (default 8).")] = None,
    refine: Annotated[int, typer.Option(min=0, help="Meta-GLIS experiments per training plant of the refine pass (calib dataset refine; default 0: none).")] = 0,
    workers: Annotated[int, typer.Option(help="Local worker processes (0: all cores).")] = 0,
    scheduler: Annotated[Optional[str], typer.Option(help="Dask scheduler address (tcp://host:8786) for the sweep and the validations.")] = None,
    dask_workers: Annotated[Optional[int], typer.Option(help="Start a local Dask cluster with this many workers.")] = None,
) -> None:
    """Any family, yours included: Meta-GLIS against the paper's Meta-GLIS, the stored optima and GLIS in x on held-out plants."""
    from calib.benchmark import family_protocol
    from calib.problems import parse_options

    spec = {"name": problem, "options": parse_options(problem_option)}
    p = family_protocol(spec, size, train_plants=train_plants, train_budget=train_budget, keep=train_budget,
                        test_plants=test_plants, budget=budget, start_plants=start_plants, refine=refine)
    _run(p, out, workers, scheduler, dask_workers)
