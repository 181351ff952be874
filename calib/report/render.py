"""Render a run directory into one self-contained HTML page.

The page inlines plotly's JavaScript once and carries every figure as JSON for
``Plotly.newPlot``, so it opens offline. Templates are Jinja2 with autoescaping: variable names
and FMU descriptions are user input.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import CalibError, DataError
from calib.manifest import atomic_write_text
from calib.report import provenance as P
from calib.report import sections as S
from calib.report.runs import ORDER, find_runs, linked_runs
from calib.report.session import session_section
from calib.shipped import templates_dir

TEMPLATE = "report.html.j2"


def script_json(obj: Any) -> str:
    """JSON safe to place inside <script>: no '</script>', no HTML comment openers, no U+2028."""
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default)
    return (text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
            .replace("\u2028", "\\u2028").replace("\u2029", "\\u2029"))


def _default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        v = obj.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


@dataclass(frozen=True)
class ReportSummary:
    """What was written: the file, its size, the runs found and what is missing."""

    path: Path
    bytes: int
    runs: list[tuple[str, str]]
    """(relative path, kind) of every run directory found."""
    figures: int
    missing: list[str]
    guarantees: list[str]
    problems: list[str]
    """Files that could not be read or runs that could not be drawn (also listed on the page)."""


def build_sections(root: str | os.PathLike) -> tuple[list[S.Section], list[str], list[Any]]:
    runs = find_runs(root)
    # A validation names its model and dataset: draw them too when they live elsewhere.
    runs += sorted(linked_runs(runs), key=lambda r: ORDER.get(r.kind, 99))
    ctx = S.Context(runs=runs)
    built: dict[int, S.Section] = {}
    for i in range(len(runs)):
        run = runs[i]
        builder = {**S.BUILDERS, "session": session_section}.get(run.kind, S.generic_section)
        try:
            built[i] = builder(run, ctx, f"sec-{i}")
        except (CalibError, KeyError, ValueError, TypeError, IndexError) as exc:
            # One malformed run must not cost the page of the others; the page says what broke.
            section = S.Section(f"sec-{i}", f"{run.kind.capitalize()} run ({run.label})", run)
            section.notes.append(f"This run could not be drawn: {type(exc).__name__}: {exc}")
            run.problems.append(f"{run.rel}: {type(exc).__name__}: {exc}")
            built[i] = section
    sections = [built[i] for i in range(len(runs))]
    missing = P.missing_stages(runs)
    return sections, missing, runs


def render_report(run_dir: str | os.PathLike, output: str | os.PathLike, title: str | None = None) -> ReportSummary:
    """Render every run found at or below ``run_dir`` into the HTML file ``output``."""
    import jinja2
    import plotly
    from plotly.offline import get_plotlyjs

    root = Path(run_dir)
    out = Path(output)
    if out.exists() and out.is_dir():
        raise DataError(f"output {out} is a directory; give a file name such as report.html")
    sections, missing, runs = build_sections(root)
    figures = [f for s in sections for f in s.figures]
    for i, fig in enumerate(figures):
        fig.id = f"fig-{i}"  # the same run gives the same page
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(templates_dir())), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["fmt"] = S.fmt
    env.filters["pct"] = lambda v: S.D.percent(v)
    env.globals.update(isinstance=isinstance, Figure=S.F.Figure, Table=S.Table)
    # The headline: a bound against the reference first, then other bounds; comparisons without
    # a bound are grouped per validation run (they all lack it for the same reason: m is too small).
    guarantees = sorted((g for s in sections for g in s.guarantees if g.g.bound is not None), key=lambda g: not g.primary)
    unbounded = [S.unbounded_group(s) for s in sections if any(g.g.bound is None for g in s.guarantees)]
    provenance = [
        {"run": r, "command": P.command_line(r.manifest), "checksums": P.checksums(r.manifest) + P.fmu_checksums(r.manifest),
         "settings": json.dumps(r.manifest.get("settings", {}), indent=2, sort_keys=True, default=str),
         "seeds": json.dumps(r.manifest.get("seeds", {}), sort_keys=True, default=str),
         "versions": r.manifest.get("versions", {}), "machine": r.manifest.get("machine", {}),
         "problem": r.manifest.get("problem", {}), "inputs": json.dumps(r.manifest.get("inputs", {}), sort_keys=True, default=str)}
        for r in runs
    ]
    problems = [p for r in runs for p in r.problems]
    family = next((r.problem.get("name") for r in runs if r.problem.get("name")), None)
    html = env.get_template(TEMPLATE).render(
        title=title or f"calib report: {root.resolve().name}" + (f" ({family})" if family else ""),
        root=str(root),
        generated=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        runs=runs,
        sections=sections,
        guarantees=guarantees,
        unbounded=unbounded,
        missing=missing,
        problems=problems,
        provenance=provenance,
        plotly_js=get_plotlyjs(),
        plotly_version=plotly.__version__,
        figures_json=script_json([f.spec() for f in figures]),
    )
    atomic_write_text(out, html)
    return ReportSummary(out, len(html.encode()), [(r.rel, r.kind) for r in runs], len(figures), missing,
                         [g.sentence for g in guarantees] + [u["sentence"] for u in unbounded], problems)
