"""Shared plumbing for commands: one-line errors, progress bars, option parsing."""

from __future__ import annotations

import functools
import sys
from typing import Any, Callable, TypeVar

import typer

from calib.errors import CalibError

F = TypeVar("F", bound=Callable[..., Any])


def user_errors(func: F) -> F:
    """Print a CalibError (or a missing file) as one line on stderr and exit with status 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (CalibError, FileNotFoundError, PermissionError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=2) from None
        except KeyboardInterrupt:
            typer.echo("interrupted: finished work is saved; run the same command again to resume", err=True)
            raise typer.Exit(code=130) from None

    return wrapper  # type: ignore[return-value]


def progress_bar(transient: bool = False):
    """A rich progress bar with done/total, rate and ETA on a terminal; elsewhere (output to a
    file or a pipe) a plain line on stderr at most every ``LINE_EVERY`` seconds and at the end."""
    if not sys.stderr.isatty() and not _force_progress():
        return LineProgress()
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        transient=transient,
    )


def stage_progress(bar: Any) -> Callable[[str, int | None], Callable[..., None]]:
    """``progress(label, total)`` for a pipeline of stages (demo, benchmark): each stage gets
    its own line of ``bar`` and a ``tick(done, total)`` that takes numbers or a sweep's state."""
    def progress(label: str, total: int | None) -> Callable[..., None]:
        task = bar.add_task(label, total=total, status="")

        def tick(done: Any, total: int | None = None) -> None:
            # A sweep's state counts experiments (plants x budget); the others pass numbers.
            if hasattr(done, "experiments"):
                total, done_n = done.experiments_total, done.experiments
            else:
                done_n = done
            bar.update(task, completed=done_n, total=total, status=_status(done))
        return tick
    return progress


def _status(p: Any) -> str:
    failed = getattr(p, "failed", None)
    rate = getattr(p, "rate", None)
    parts = []
    if failed is not None:
        parts.append(f"{failed} failed")
    if rate:
        parts.append(f"{rate:.1f} exp/s")
    return ", ".join(parts)


LINE_EVERY = 15.0
"""Seconds between the progress lines written when stderr is not a terminal."""


class LineProgress:
    """The part of rich's Progress the commands use, as occasional plain lines on stderr."""

    console = None

    def __init__(self) -> None:
        import time

        self._tasks: dict[int, dict[str, Any]] = {}
        # The first line after LINE_EVERY seconds: a command that fails early prints only its error.
        self._last = time.monotonic()

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if exc_type is None:  # an error is the command's one line, without a progress line before it
            for task_id in self._tasks:
                self._print(task_id)

    def add_task(self, description: str, total: float | None = None, **fields: Any) -> int:
        task_id = len(self._tasks)
        self._tasks[task_id] = {"description": description, "total": total, "completed": 0, "status": "", **fields,
                                "printed": None}
        return task_id

    def reset(self, task_id: int, **fields: Any) -> None:
        self.update(task_id, **fields)

    def update(self, task_id: int, **fields: Any) -> None:
        import time

        task = self._tasks[task_id]
        task.update({k: v for k, v in fields.items() if v is not None})
        if time.monotonic() - self._last >= LINE_EVERY:
            self._print(task_id)

    def _print(self, task_id: int) -> None:
        import time

        task = self._tasks[task_id]
        total = "?" if task["total"] is None else _count(task["total"])
        line = f"{task['description']}: {_count(task['completed'])}/{total}  {task.get('status', '')}".rstrip()
        if line != task["printed"]:
            typer.echo(line, err=True)
            task["printed"] = line
        self._last = time.monotonic()


def _count(value: float) -> str:
    """A count as people write it: 100100000 stays 100100000, never 1.001e+08."""
    return f"{int(value)}" if float(value).is_integer() else f"{value:g}"


def _force_progress() -> bool:
    import os

    return os.environ.get("CALIB_PROGRESS", "") == "1"
