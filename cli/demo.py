"""``calib demo``: the README's main command."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from calib_cli.common import progress_bar, user_errors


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
        def progress(label: str, total: int | None):
            task = bar.add_task(label, total=total, status="")

            def tick(done: Any, total: int | None = None) -> None:
                # A sweep's state counts experiments (plants x budget); the others pass numbers.
                if hasattr(done, "experiments"):
                    total, done_n = done.experiments_total, done.experiments
                else:
                    done_n = done
                bar.update(task, completed=done_n, total=total, status=_status(done))
            return tick

        summary = run_demo(out, settings, workers=workers or None, log=bar.console.print if bar.console else typer.echo,
                           progress=progress)
    for line in summary_lines(summary):
        typer.echo(line)


def _status(p: Any) -> str:
    failed = getattr(p, "failed", None)
    rate = getattr(p, "rate", None)
    parts = []
    if failed is not None:
        parts.append(f"{failed} failed")
    if rate:
        parts.append(f"{rate:.1f} exp/s")
    return ", ".join(parts)

