"""``calib report RUN_DIR -o FILE.html``: one self-contained HTML page from a run directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from calib_cli.common import user_errors


@user_errors
def report(
    run_dir: Annotated[Path, typer.Argument(help="A run directory (dataset, model, calibration, validation, or one holding several).")],
    output: Annotated[Path, typer.Option("--out", "-o", "--output", help="The HTML file to write.")] = Path("report.html"),
    title: Annotated[str | None, typer.Option(help="Page title (default: the run directory's name).")] = None,
) -> None:
    """Render the figures, guarantee and provenance of a run into one HTML file that works offline."""
    from calib.report import render_report

    summary = render_report(run_dir, output, title=title)
    kinds = ", ".join(f"{run_dir if rel == '.' else rel} ({kind})" for rel, kind in summary.runs)
    typer.echo(f"wrote {summary.path} ({summary.bytes / 1e6:.1f} MB, {summary.figures} figures) from {kinds}")
    for sentence in summary.guarantees[:1]:
        typer.echo(sentence)
    for item in summary.missing:
        typer.echo(f"missing: {item}")
    for item in summary.problems:
        typer.echo(f"warning: {item}", err=True)
