"""``calib ask``, ``calib tell``, ``calib status``: a calibration session of experiments run outside calib.

A session starts with ``calib calibrate MODEL -o RUN --external``; each command here is one
step of it, and every step reads and writes only RUN, so steps may come from different
processes, machines' shells or a notebook.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import user_errors

RunArg = Annotated[Path, typer.Argument(help="Session directory written by `calib calibrate MODEL -o RUN --external`.")]


@user_errors
def ask(
    run_dir: RunArg,
    fmt: Annotated[str, typer.Option("--format", help="How to print the point: json, toml or table.")] = "table",
) -> None:
    """Print the next hyperparameters to try (the same until they are told) and write them to RUN/ask.json."""
    from calib.session import ASK_FILE, Calibration, format_settings

    if fmt not in ("json", "toml", "table"):
        raise typer.BadParameter(f"--format must be json, toml or table, got {fmt!r}")
    session = Calibration.open(run_dir)
    asked = session.ask_trial()
    typer.echo(format_settings(session.ask_record(asked), fmt))
    if fmt == "table":
        typer.echo(f"written to {run_dir / ASK_FILE}; run the experiment, then `calib tell {run_dir} --cost J` "
                   "(or --trajectory FILE, or --failed REASON)", err=True)


@user_errors
def tell(
    run_dir: RunArg,
    cost: Annotated[Optional[float], typer.Option("--cost", help="The experiment's cost J (lower is better).")] = None,
    trajectory: Annotated[Optional[Path], typer.Option("--trajectory", help="The measured trajectory (CSV or Parquet: t, each output and <output>_ref, optional compute_time); J is computed with the family's cost.")] = None,
    failed: Annotated[Optional[str], typer.Option("--failed", help="The experiment could not be run or was unusable: record it as a failure with this reason.")] = None,
    trial: Annotated[Optional[int], typer.Option("--trial", help="Refuse unless this is the trial waiting for a result (a guard against telling a stale point).")] = None,
) -> None:
    """Record the result of the asked point: its cost, its measured trajectory, or a failure."""
    from calib.errors import ConfigError
    from calib.session import Calibration

    given = [o for o, v in (("--cost", cost), ("--trajectory", trajectory), ("--failed", failed)) if v is not None]
    if len(given) != 1:
        raise ConfigError(f"give exactly one of --cost, --trajectory or --failed (got {', '.join(given) or 'none'})")
    session = Calibration.open(run_dir)
    told = session.tell(value=cost, trajectory=trajectory, failed=failed, trial=trial)
    status = session.status()
    line = f"trial {told.trial}: J = {told.value:.6g}"
    if not told.ok:
        line += f" (failed: {told.reason})"
    elif told.reason:
        line += f" ({told.reason})"
    best = status.best
    line += f"; best so far J = {best.value:.6g} at trial {best.trial}" if best else "; no successful trial yet"
    typer.echo(line + f"; {len(status.told)} of {status.budget} experiments told")


@user_errors
def status(run_dir: RunArg) -> None:
    """Show the session's experiments, the best so far and whether the validated guarantee applies."""
    from calib.session import Calibration, controller_settings

    session = Calibration.open(run_dir)
    st = session.status()
    typer.echo(f"session {run_dir}: {len(st.told)} of {st.budget} experiments told"
               + (f", trial {st.pending.trial} asked and waiting for its result" if st.pending else ""))
    theta = session.theta
    if theta is None:
        typer.echo("plant: theta unknown (initial design from all training optima)")
    else:
        names = session.family.theta_space.names
        typer.echo("plant: " + ", ".join(f"{n} = {v:g}" for n, v in zip(names, theta)))
    if session.warning:
        typer.echo(f"warning: {session.warning}")
    if st.told:
        typer.echo(f"{'trial':>5}  {'J':>10}  {'best':>10}  {'how':<10}  note")
        best = float("inf")
        for t in st.told:
            if t.ok:
                best = min(best, t.value)
            note = ("failed: " if not t.ok else "") + t.reason
            typer.echo(f"{t.trial:>5}  {t.value:>10.5g}  {best:>10.5g}  {t.source:<10}  {note}".rstrip())
    if st.best is not None:
        settings = controller_settings(session.family, st.asked[st.best.trial].x)
        typer.echo(f"best so far: trial {st.best.trial}, J = {st.best.value:.6g}: "
                   + ", ".join(f"{s.name}={s.value:.4g}" if isinstance(s.value, float) else f"{s.name}={s.value}"
                               for s in settings))
    typer.echo(f"guarantee: {st.guarantee}")


def start(model_dir: Path, out: Path, *, problem, problem_option, theta, theta_vector, dataset, changes) -> None:
    """``calib calibrate MODEL -o RUN --external``: start (or continue an identical) session with
    the model's Meta-GLIS settings and the options that change them (``changes``)."""
    import warnings

    from calib.problems import parse_options
    from calib.session import Calibration, session_settings

    th = None
    if theta_vector:
        th = [float(v) for v in theta_vector.split(",")]
    elif theta:
        th = {k: float(v) for k, v in parse_options(theta, "--theta").items()}
    settings = session_settings(model_dir, changes, theta_known=th is not None)
    resumed = (out / "manifest.json").is_file()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        session = Calibration(model_dir, out, theta=th, settings=settings, problem=problem,
                              problem_options=parse_options(problem_option) or None, dataset=dataset)
    for w in caught:
        if "outside the training" in str(w.message):
            typer.echo(f"warning: {w.message}", err=True)
    from calib.staged import parse_stages

    stages = parse_stages(settings.stages)
    if "stored" in stages:
        source = "the nearest training plants" if settings.stored_points == "nearest" else "all training plants"
        design = f"Meta-GLIS {'+'.join(stages)}, starting with the stored optima of {source}"
    else:
        design = "Meta-GLIS latent, initial design from " + ("all training optima" if settings.initial == "data" else (
            "the nearest training plants" if settings.initial == "nearest" else "a Latin hypercube"))
    st = session.status()
    verb = f"continuing the session in {out} ({len(st.told)} experiments told)" if resumed else f"started a session in {out}"
    typer.echo(f"{verb}: {settings.budget} experiments, {design}; "
               f"next: `calib ask {out}`, run the experiment, `calib tell {out} --cost J`")
    typer.echo(f"guarantee: {st.guarantee}")
