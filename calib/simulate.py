"""``calib simulate``: one closed-loop experiment of a family, written as a run directory."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from calib.errors import ConfigError


def run_simulation(
    problem: str | dict = "cartpole",
    options: dict[str, Any] | None = None,
    x: dict[str, float] | Sequence[float] | None = None,
    theta: dict[str, float] | Sequence[float] | None = None,
    seed: int = 0,
    out: str | Path = "simulation",
    fmt: str = "csv",
) -> dict[str, Any]:
    """Run one experiment of a family and write its run directory (``calib simulate``).

    Writes ``trajectories.csv`` or ``.parquet`` (one row per controller sample), ``cost.json``
    (J and its breakdown), ``plot.html`` (each output with its reference, and the inputs; plotly inlined, opens offline)
    and ``manifest.json`` (kind "simulation"). x and theta default to the family's
    ``default_x`` / ``default_theta`` (the cart-pole: the good configuration at theta_o);
    a mapping replaces only the named entries.
    """
    from calib.manifest import write_json, write_manifest
    from calib.problems import resolve_family

    if fmt not in ("csv", "parquet"):
        raise ConfigError(f"format must be 'csv' or 'parquet', got {fmt!r}")
    family = resolve_family(problem, options or {})
    if not family.closed_loop:
        raise ConfigError(f"problem {family.name!r} has no closed-loop experiment to simulate")
    x_vec = _vector(family.x_space, family.default_x, x, "x")
    th_vec = _vector(family.theta_space, family.default_theta, theta, "theta")
    result = family.experiment(x_vec, th_vec, seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    import pandas as pd

    y_names, u_names = family.output_names, family.input_names
    table = pd.DataFrame(result.columns(y_names, u_names))
    table.insert(0, "plant", 0)
    table["ok"] = result.cost["stop_reason"] != "crashed"
    traj = out / f"trajectories.{fmt}"
    if fmt == "csv":
        table.to_csv(traj, index=False)
    else:
        table.to_parquet(traj, index=False)
    cost = {**result.cost, "info": result.info}
    write_json(out / "cost.json", cost)
    _plot(table, result, y_names, u_names, out / "plot.html")
    write_manifest(
        out, "simulation",
        settings={"problem": family.spec, "x": dict(zip(family.x_space.names, x_vec.tolist())),
                  "theta": dict(zip(family.theta_space.names, th_vec.tolist())), "format": fmt},
        seeds={"noise": seed}, problem=family.spec,
        inputs={"fmu": str(family.fmu_path or "")},
        extra={"J": result.J, "stop_reason": result.cost["stop_reason"]},
    )
    return {"out": str(out), "J": result.J, "cost": result.cost, "trajectories": str(traj), "plot": str(out / "plot.html")}


def _vector(space, default, given, what: str) -> np.ndarray:
    base = np.asarray(default, float) if default is not None else (space.lower + space.upper) / 2
    if given is None:
        return base.copy()
    if isinstance(given, dict):
        vec = base.copy()
        for name, value in given.items():
            if name not in space.names:
                raise ConfigError(f"{what} has no entry {name!r}; entries are {space.names}")
            vec[space.names.index(name)] = float(value)
        return vec
    return space.check(np.asarray(given, float), what)


def _plot(table, result: Any, y_names, u_names, path: Path) -> None:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from calib.manifest import atomic_write_text

    rows = len(y_names) + 1
    fig = make_subplots(rows=rows, cols=1, shared_xaxes=True, subplot_titles=[*y_names, ", ".join(u_names)])
    t = table["t"]
    for i, name in enumerate(y_names):
        fig.add_trace(go.Scatter(x=t, y=table[name], name=f"{name} measured", line={"width": 1}), row=i + 1, col=1)
        fig.add_trace(go.Scatter(x=t, y=table[f"{name}_ref"], name=f"{name}_ref", line={"dash": "dash"}), row=i + 1, col=1)
    for name in u_names:
        fig.add_trace(go.Scatter(x=t, y=table[name], name=name, line={"shape": "hv"}), row=rows, col=1)
    c = result.cost
    title = f"J = {c['J']:.4g} (J_perf {c['J_perf']:.4g}, J_calc {c['J_calc']:.4g}, J_stop {c['J_stop']:.4g})"
    if c["stop_reason"]:
        title += f"; stopped: {c['stop_reason']} at {c['stop_time']:.3f} s"
    fig.update_layout(title=title, height=250 * rows, xaxis_title="time (s)")
    atomic_write_text(path, fig.to_html(include_plotlyjs=True, full_html=True))
