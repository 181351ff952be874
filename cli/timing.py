"""``calib timing calibrate``: fit the compute-time model T_calc = kappa (c0 + c_it n_var iterations)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import user_errors

app = typer.Typer(help="The deterministic compute-time model of the MPC case study.", no_args_is_help=True)


@app.command("calibrate")
@user_errors
def calibrate(
    configs: Annotated[int, typer.Option("--configs", help="Number of MPC configurations to time (the good one plus random ones).")] = 12,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the random configurations and of the noise.")] = 0,
    t_exp: Annotated[float, typer.Option("--t-exp", help="Length of each timed experiment, s.")] = 4.0,
    path: Annotated[Optional[Path], typer.Option("--path", help="Where to store the constants; default $CALIB_TIMING_FILE or ~/.config/calib/timing.json.")] = None,
) -> None:
    """Time OSQP on this machine and store c0 and c_it for the 'model' timing mode."""
    from calib.problems.cartpole import calibrate_timing

    res = calibrate_timing(n_configs=configs, seed=seed, T_exp=t_exp, path=path)
    typer.echo(f"c0 = {res['c0'] * 1e6:.2f} us, c_it = {res['c_it'] * 1e9:.3f} ns per iteration and QP variable "
               f"(Pearson r {res['pearson_r']:.4f} over {res['experiments']} experiments)")
    typer.echo(f"wrote {res['path']}")


@app.command("show")
@user_errors
def show() -> None:
    """Print the timing constants in use and where they come from."""
    from calib.control.timing import load_timing, timing_file

    t = load_timing()
    where = t.source if t.source != "default" else f"built-in defaults ({timing_file()} does not exist)"
    typer.echo(f"c0 = {t.c0 * 1e6:.2f} us, c_it = {t.c_it * 1e9:.3f} ns  from {where}")
