"""``calib demo``: the README's main command."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from calib_cli.common import progress_bar, stage_progress, user_errors


@user_errors
def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory for the demo's runs and report (re-run to resume).")] = Path("runs/demo"),
    smoke: Annotated[bool, typer.Option("--smoke", help="Tiny sizes that finish in seconds (CI).")] = False,
    workers: Annotated[int, typer.Option(help="Worker processes (0: all cores).")] = 0,
) -> None:
    """Run the whole pipeline on the shipped cart-pole FMU: meta-dataset, autoencoder, Meta-GLIS on new plants, report."""
    from calib.demo import SMOKE, DemoSettings, run_demo, summary_lines

    settings = SMOKE if smoke else DemoSettings()
    with progress_bar() as bar:
        progress = stage_progress(bar)
        summary = run_demo(out, settings, workers=workers or None, log=bar.console.print if bar.console else typer.echo,
                           progress=progress)
    for line in summary_lines(summary):
        typer.echo(line)
