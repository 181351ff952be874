"""``calib simulate``: one closed-loop experiment, its trajectories, cost breakdown and plot."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import user_errors


def _pairs(items: list[str] | None, what: str) -> dict[str, float]:
    from calib.errors import ConfigError

    out: dict[str, float] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not key.strip():
            raise ConfigError(f"{what} must look like name=number, got {item!r}")
    return out


def _from_file(path: Path | None, what: str):
    """A JSON list (full vector) or object (name -> value) from a file."""
    from calib.errors import ConfigError

    if path is None:
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: {what} file is not valid JSON ({exc})") from None
    if isinstance(data, dict) and what in data and isinstance(data[what], (list, dict)):
        data = data[what]  # e.g. a cost.json/manifest-like wrapper {"x": {...}}
    if not isinstance(data, (list, dict)):
        raise ConfigError(f"{path}: {what} file must hold a JSON list or an object of name: value")
    return data


@user_errors
def simulate(
    problem: Annotated[str, typer.Option("--problem", help="Problem family: 'cartpole' or a TOML file of your FMU family.")] = "cartpole",
    option: Annotated[Optional[list[str]], typer.Option("--problem-option", "-p", help="Family option key=value (repeatable), e.g. -p T_exp=10 -p timing=measured -p mpc_model=nominal.")] = None,
    x_file: Annotated[Optional[Path], typer.Option("--x-file", help="JSON file with the hyperparameters: a list in vector order or an object name: value.")] = None,
    x_set: Annotated[Optional[list[str]], typer.Option("--x", help="Set one hyperparameter, name=value (repeatable); the rest keep their defaults.")] = None,
    theta_file: Annotated[Optional[Path], typer.Option("--theta-file", help="JSON file with the plant parameters theta.")] = None,
    theta_set: Annotated[Optional[list[str]], typer.Option("--theta", help="Set one plant parameter, name=value (repeatable).")] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the measurement noise and the disturbance (>= 0).")] = 0,
    timeout: Annotated[Optional[float], typer.Option("--timeout", min=0.001, help="Seconds the experiment may take before it is stopped (same as -p timeout=S; overrides a TOML [experiment] timeout). Default: derived from the experiment's measured speed.")] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory to write.")] = Path("simulation"),
    fmt: Annotated[str, typer.Option("--format", help="Trajectory file format: csv or parquet.")] = "csv",
) -> None:
    """Run one closed-loop experiment and write trajectories, the cost breakdown and an HTML plot.

    An experiment that hangs past its timeout, or whose FMU crashes, is reported in one line
    and exits with status 1 (a bad option or file exits with 2).
    """
    from calib.errors import SimulationError
    from calib.simulate import run_simulation
    from calib.problems import parse_options

    x = _from_file(x_file, "x")
    if x_set:
        if isinstance(x, list):
            from calib.errors import ConfigError

            raise ConfigError("--x name=value needs --x-file to be an object of name: value (or no --x-file)")
        x = {**(x or {}), **_pairs(x_set, "--x")}
    theta = _from_file(theta_file, "theta")
    if theta_set:
        theta = {**(theta if isinstance(theta, dict) else {}), **_pairs(theta_set, "--theta")}
    options = parse_options(option)
    if timeout is not None:
        options["timeout"] = timeout
    try:
        res = run_simulation(problem, options, x=x, theta=theta, seed=seed, out=out, fmt=fmt)
    except SimulationError as exc:
        typer.echo(f"experiment failed: {exc}", err=True)
        raise typer.Exit(code=1) from None
    c = res["cost"]
    line = f"J = {c['J']:.4f}  (J_perf {c['J_perf']:.4f}, J_calc {c['J_calc']:.4g}, J_stop {c['J_stop']:.4g})"
    if c["stop_reason"]:
        line += f"  stopped: {c['stop_reason']}: {c['stop_detail']}"
    typer.echo(line)
    if c.get("internal_step"):
        typer.echo(f"Ts = {c['Ts'] * 1e3:g} ms: rounded down to a whole number of the FMU's fixed internal step "
                   f"({c['internal_step'] * 1e3:g} ms)")
    typer.echo(f"wrote {res['trajectories']}, {out / 'cost.json'}, {res['plot']}")
