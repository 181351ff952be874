"""``calib dataset``: build a meta-dataset by sweeping a plant family; ``calib dataset info``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib.dataset.passes import summary_line
from calib_cli.common import progress_bar, user_errors

app = typer.Typer(
    name="dataset",
    help=(
        "Build a meta-dataset: run an optimiser on each plant of a family and keep its best distinct "
        "points. Runs on local processes or a Dask cluster; re-run the same command to resume."
    ),
    invoke_without_command=True,
    no_args_is_help=False,
)


@app.callback(invoke_without_command=True)
@user_errors
def dataset(
    ctx: typer.Context,
    problem: Annotated[Optional[str], typer.Option(help="Problem family: rosenbrock, cartpole, a TOML file or package.module:factory.")] = None,
    problem_option: Annotated[Optional[list[str]], typer.Option("--problem-option", "-p", help="Family option key=value (repeatable), e.g. -p n=20 or -p T_exp=40.")] = None,
    plants: Annotated[Optional[int], typer.Option("-n", "--plants", help="Number of plants (instances) in the sweep.")] = None,
    plan: Annotated[Optional[str], typer.Option(help="How plants are chosen: random, lhs (Latin hypercube), grid, or table (--plan-file).")] = None,
    plan_file: Annotated[Optional[Path], typer.Option(help="CSV or Parquet file of theta rows, for --plan table.")] = None,
    optimizer: Annotated[Optional[str], typer.Option(help="Optimiser per plant: de, glis, cmaes or random (default: de for formula families such as rosenbrock, glis for simulated plants).")] = None,
    budget: Annotated[Optional[int], typer.Option(help="Experiments per plant (default: 10 x dim(x) x keep for de, keep otherwise).")] = None,
    keep: Annotated[Optional[int], typer.Option("-k", "--keep", help="Best distinct points kept per plant.")] = None,
    seed: Annotated[Optional[int], typer.Option(min=0, help="Sweep seed; every plant's seeds derive from it and the plant id.")] = None,
    workers: Annotated[Optional[int], typer.Option(help="Local worker processes (default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option(help="Run on an existing Dask cluster at this address, e.g. tcp://host:8786.")] = None,
    dask_workers: Annotated[Optional[int], typer.Option(help="Start a local Dask cluster with this many worker processes.")] = None,
    retries: Annotated[Optional[int], typer.Option(help="Reruns of a plant whose worker process died before it is recorded as failed.")] = None,
    out: Annotated[Optional[Path], typer.Option("-o", "--out", help="Run directory (created, or resumed if it holds the same sweep).")] = None,
    resume: Annotated[bool, typer.Option(help="Continue a run directory that holds the same sweep; --no-resume refuses one with finished plants.")] = True,
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="Run the plants recorded as failed again (after fixing the cause); their new rows replace the failure rows.")] = False,
) -> None:
    """Run a sweep (when no sub-command is given)."""
    if ctx.invoked_subcommand is not None:
        return
    if problem is None and out is None:
        typer.echo(ctx.get_help())
        raise typer.Exit()
    if problem is None or out is None:
        raise typer.BadParameter("a sweep needs both --problem and --out (see calib dataset --help)")
    from calib.dataset import SweepSettings, run_sweep, sweep_section
    from calib.problems import parse_options

    defaults = sweep_section(problem) if problem.endswith(".toml") else {}

    def pick(value, key, fallback):
        return value if value is not None else defaults.get(key, fallback)

    settings = SweepSettings(
        optimizer=pick(optimizer, "optimizer", None),
        budget=pick(budget, "budget", None),
        keep=pick(keep, "keep", 1000),
        keep_failures=defaults.get("keep_failures"),
        decimals=defaults.get("decimals", 6),
        retries=pick(retries, "retries", 2),
        optimizer_options=defaults.get("optimizer_options", {}),
    )
    with progress_bar() as bar:
        task = bar.add_task("experiments", total=None, status="")

        first = [True]

        def show(state) -> None:
            # Experiments, not plants: a plant of hundreds of closed-loop experiments takes
            # minutes, its experiments seconds.
            if first[0]:  # plants from earlier sessions must not count towards the speed (ETA)
                bar.reset(task, total=state.experiments_total, completed=state.experiments)
                first[0] = False
            bar.update(
                task,
                total=state.experiments_total,
                completed=state.experiments,
                status=f"plants {state.done}/{state.total}  failed {state.failed}  {state.rate:,.1f} exp/s",
            )

        summary = run_sweep(
            problem,
            out,
            n=pick(plants, "plants", None),
            plan=pick(plan, "plan", "random"),
            plan_file=pick(plan_file, "plan_file", None),
            levels=defaults.get("levels"),
            seed=pick(seed, "seed", 0),
            settings=settings,
            problem_options=parse_options(problem_option),
            workers=workers,
            scheduler=scheduler,
            dask_workers=dask_workers,
            resume=resume,
            retry_failed=retry_failed,
            progress=show,
        )
    typer.echo(
        f"{summary.done}/{summary.total} plants in {out} ({summary.resumed} from earlier runs), "
        f"{summary.failed} failed; {summary.evaluations} experiments ({summary.failed_evaluations} failed, "
        f"stored with their reason) in {summary.seconds:.1f} s ({summary.rate:,.1f}/s)"
        + (f"; {summary.worker_deaths} worker process(es) died" if summary.worker_deaths else "")
        + (f"; {summary.replayed} more replayed from the logs of plants an earlier run left in flight"
           if summary.replayed else "")
    )
    for instance, reason in sorted(summary.failed_plants.items()):
        typer.echo(f"  plant {instance} failed: {reason.splitlines()[0] if reason else '?'}", err=True)
    if summary.total and summary.failed == summary.total:
        typer.echo(f"error: every plant of the sweep failed; see {out} with `calib dataset info`", err=True)
        raise typer.Exit(code=1)
    if summary.evaluations and summary.failed_evaluations == summary.evaluations:
        typer.echo(f"error: every experiment of the sweep failed; `calib dataset info {out}` lists the reasons", err=True)
        raise typer.Exit(code=1)


@app.command()
@user_errors
def info(
    run_dir: Annotated[Path, typer.Argument(help="Run directory of a sweep.")],
    per_plant: Annotated[bool, typer.Option(help="List the best value of every plant.")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON instead.")] = False,
) -> None:
    """Summarise a sweep: plants done and pending, failures by reason, best values, time spent."""
    from calib.dataset import dataset_info

    s = dataset_info(run_dir)
    if json_out:
        import json

        typer.echo(json.dumps(s, indent=2, sort_keys=True, default=str))
        return
    settings = s["settings"]
    typer.echo(f"{run_dir}: problem {s['problem']}, plan {s['plan'].get('kind')} (seed {s['plan'].get('seed')}), "
               f"optimizer {settings.get('optimizer')} budget {settings.get('budget')} keep {settings.get('keep')}")
    typer.echo(f"plants: {s['done']}/{s['plants']} done, {s['pending']} pending, {s['failed_plants']} failed")
    if s["pending"]:
        ids = s["pending_ids"]
        typer.echo(f"pending: {', '.join(map(str, ids[:20]))}{' ...' if len(ids) > 20 else ''}")
    for reason, count in sorted(s["plant_failures"].items(), key=lambda kv: -kv[1]):
        typer.echo(f"  failed plants, {count} x: {reason}")
    typer.echo(f"experiments: {s['experiments']} run, {s['failed_experiments']} failed; {s['rows']} rows stored")
    if s["transfer"] is not None:
        nearest = s["transfer"].get("nearest")
        typer.echo(f"transfer pass ({'every other plant' if nearest is None else f'{nearest} nearest plants'}): "
                   f"{s['transfer_plants']}/{s['done']} plants, {s['transfer_experiments']} experiments "
                   f"({s['transfer_failed_experiments']} failed){_gain(s, 'transfer')}")
    if s["refine"] is not None:
        typer.echo(f"refine pass (Meta-GLIS of {s['refine'].get('model')}, {s['refine'].get('budget')} experiments a plant): "
                   f"{s['refine_plants']}/{s['done']} plants, {s['refine_experiments']} experiments "
                   f"({s['refine_failed_experiments']} failed){_gain(s, 'refine')}")
    for reason, count in sorted(s["experiment_failures"].items(), key=lambda kv: -kv[1])[:10]:
        typer.echo(f"  failed experiments, {count} x: {reason}")
    if s["best_summary"]:
        b = s["best_summary"]
        typer.echo(f"best value per plant: min {b['min']:.6g}, median {b['median']:.6g}, max {b['max']:.6g}")
    if per_plant:
        for instance, value in sorted(s["best"].items()):
            typer.echo(f"  plant {instance}: {value:.6g}")
    typer.echo(f"time: {s['wall_seconds']:.1f} s wall over {s['sessions']} session(s), "
               f"{s['plant_seconds']:.1f} s in plants ({s['plant_cpu_seconds']:.1f} s CPU)")
    if s["worker_deaths"] or s["interrupted_plants"]:
        typer.echo(f"worker processes died {s['worker_deaths']} time(s); {s['interrupted_plants']} plant(s) were "
                   "interrupted by a stopped session and rerun")
    if s["inflight"]:
        typer.echo(f"in flight when the last session stopped: {len(s['inflight'])} plant(s) with "
                   f"{sum(s['inflight'].values())} experiments logged; the same command replays them and goes on")


def _gain(s: dict, kind: str) -> str:
    g = s["pass_gains"].get(kind)
    if not g:
        return ""
    return (f"; lowered the best point of {g['lowered']} plant{'s' if g['lowered'] != 1 else ''}, "
            f"mean best {g['mean_before']:.6g} -> {g['mean_after']:.6g}")


@app.command()
@user_errors
def transfer(
    run_dir: Annotated[Path, typer.Argument(help="Run directory of a finished sweep.")],
    nearest: Annotated[Optional[int], typer.Option(help="Try the best points of this many plants nearest in theta (default: every other plant).")] = None,
    workers: Annotated[Optional[int], typer.Option(help="Local worker processes (default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option(help="Run on an existing Dask cluster at this address, e.g. tcp://host:8786.")] = None,
    dask_workers: Annotated[Optional[int], typer.Option(help="Start a local Dask cluster with this many worker processes.")] = None,
) -> None:
    """Try every plant's best point on the other plants and keep what improves their K best.

    Short per-plant searches end far from each plant's optimum, while plants of a family share
    good regions: one experiment per pair of plants often finds a better point than the plant's
    own search did. Re-run the same command to resume.
    """
    from calib.dataset.transfer import transfer_optima

    with progress_bar() as bar:
        task = bar.add_task("transfer experiments", total=None, status="")

        def show(done: int, total: int) -> None:
            bar.update(task, total=total, completed=done, status="")

        summary = transfer_optima(run_dir, nearest=nearest, workers=workers, scheduler=scheduler,
                                  dask_workers=dask_workers, progress=show)
    typer.echo(summary_line("transfer", run_dir, summary, "found a better point than their own search"))


@app.command()
@user_errors
def refine(
    run_dir: Annotated[Path, typer.Argument(help="Run directory of a finished sweep (after its transfer pass, if any).")],
    model: Annotated[Path, typer.Argument(help="Model directory fitted on this dataset (calib train).")],
    budget: Annotated[int, typer.Option(help="Meta-GLIS experiments per plant.")] = 30,
    workers: Annotated[Optional[int], typer.Option(help="Local worker processes (default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option(help="Run on an existing Dask cluster at this address, e.g. tcp://host:8786.")] = None,
    dask_workers: Annotated[Optional[int], typer.Option(help="Start a local Dask cluster with this many worker processes.")] = None,
) -> None:
    """Run the model's Meta-GLIS on every plant of its own dataset and keep what improves their K best.

    A Meta-GLIS trained on short per-plant searches often finds better points on a plant in a
    few experiments than the plant's own search did. Each plant searches with the other plants'
    stored optima; fit the model again (calib train) on the refined dataset afterwards. Re-run
    the same command to resume.
    """
    from calib.dataset.refine import refine_optima

    with progress_bar() as bar:
        task = bar.add_task("refine experiments", total=None, status="")

        def show(done: int, total: int) -> None:
            bar.update(task, total=total, completed=done, status="")

        summary = refine_optima(run_dir, model, budget=budget, workers=workers, scheduler=scheduler,
                                dask_workers=dask_workers, progress=show)
    typer.echo(summary_line("refine", run_dir, summary, "found a better point than they had stored"))
    typer.echo(f"fit the model again on the refined dataset: calib train {run_dir} -o MODEL")
