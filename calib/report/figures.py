"""Plotly figure specifications (plain data/layout dicts) built from :mod:`calib.report.figdata`.

Figures are plain dicts so that they serialise straight into the page as JSON for
``Plotly.newPlot``; plotly's Python graph objects are not needed to draw them.
"""

from __future__ import annotations

import html
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calib.bounds import ecdf
from calib.report import figdata as D

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"]
FAILED = "#d62728"
_ids = itertools.count()


@dataclass
class Figure:
    """One figure of the page: an id for its div, a heading, a caption and the plotly spec."""

    title: str
    data: list[dict[str, Any]]
    layout: dict[str, Any]
    caption: str = ""
    id: str = field(default_factory=lambda: f"fig-{next(_ids)}")

    def spec(self) -> dict[str, Any]:
        return {"id": self.id, "data": self.data, "layout": self.layout}


class Colours:
    """A stable colour per method name across all figures of one page."""

    def __init__(self) -> None:
        self._map: dict[str, str] = {}

    def __call__(self, name: str) -> str:
        if name not in self._map:
            self._map[name] = PALETTE[len(self._map) % len(PALETTE)]
        return self._map[name]


def _list(a: np.ndarray) -> list:
    """JSON-safe list: NaN and inf become null (plotly draws gaps there)."""
    a = np.asarray(a, dtype=float)
    return [None if not math.isfinite(v) else float(v) for v in a.ravel()]


def _t(value: Any) -> str:
    """A user-supplied string for plotly, which reads a subset of HTML in every label: as entities."""
    return html.escape(str(value), quote=False)


def _rgba(hex_colour: str, alpha: float) -> str:
    h = hex_colour.lstrip("#")
    r, g, b = (int(h[i : i + 2], 16) for i in (0, 2, 4))
    return f"rgba({r},{g},{b},{alpha})"


def _layout(**kw: Any) -> dict[str, Any]:
    base = {
        "margin": {"l": 60, "r": 20, "t": 30, "b": 50},
        "height": 380,
        "legend": {"orientation": "h", "y": -0.2},
        "template": None,
        "plot_bgcolor": "white",
        "xaxis": {"gridcolor": "#e5e5e5", "zeroline": False},
        "yaxis": {"gridcolor": "#e5e5e5", "zeroline": False},
    }
    for key, value in kw.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            base[key] = {**base[key], **value}
        else:
            base[key] = value
    return base


def _band(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, colour: str, name: str, group: str,
          shape: str = "linear", xaxis: str | None = None, yaxis: str | None = None, show: bool = True) -> list[dict]:
    axes = {}
    if xaxis:
        axes = {"xaxis": xaxis, "yaxis": yaxis}
    return [
        {"type": "scatter", "x": _list(x), "y": _list(lo), "mode": "lines", "line": {"width": 0, "shape": shape},
         "hoverinfo": "skip", "showlegend": False, "legendgroup": group, **axes},
        {"type": "scatter", "x": _list(x), "y": _list(hi), "mode": "lines", "line": {"width": 0, "shape": shape},
         "fill": "tonexty", "fillcolor": _rgba(colour, 0.18), "name": name, "legendgroup": group,
         "showlegend": show, "hoverinfo": "skip", **axes},
    ]


# --------------------------------------------------------------------------------------------


def ecdf_figure(comparison: str, e: D.EcdfData) -> Figure:
    """ECDF of Psi with its DKW band, the bound Psi_(k*) and the empirical (1 - alpha) quantile."""
    sx, sF = D.step_points(e.x, e.F)
    _, lo = D.step_points(e.x, e.band_lower)
    _, hi = D.step_points(e.x, e.band_upper)
    data = _band(sx, lo, hi, PALETTE[0], f"DKW band (1 - delta = {1 - e.delta:.0%})", "band", shape="hv")
    data.append({"type": "scatter", "x": _list(sx), "y": _list(sF), "mode": "lines+markers", "name": "empirical CDF of Psi",
                 "line": {"shape": "hv", "color": PALETTE[0]}, "marker": {"size": 4}})
    if e.bound is not None:
        data.append({"type": "scatter", "x": [e.bound, e.bound], "y": [0, 1], "mode": "lines",
                     "name": f"bound Psi_(k*) = {D.percent(e.bound)}", "line": {"color": PALETTE[1], "width": 2}})
    if e.quantile is not None:
        data.append({"type": "scatter", "x": [e.quantile, e.quantile], "y": [0, 1], "mode": "lines",
                     "name": f"empirical {1 - e.alpha:.0%} quantile = {D.percent(e.quantile)}",
                     "line": {"color": PALETTE[2], "width": 2, "dash": "dash"}})
    data.append({"type": "scatter", "x": _list([sx.min(), sx.max()]) if sx.size else [0, 1], "y": [1 - e.alpha, 1 - e.alpha],
                 "mode": "lines", "name": f"1 - alpha = {1 - e.alpha:.0%}", "line": {"color": "#777", "dash": "dot", "width": 1}})
    layout = _layout(xaxis={"title": {"text": "performance gap Psi"}, "tickformat": ".1%"},
                     yaxis={"title": {"text": "fraction of validation plants"}, "range": [0, 1.02]})
    caption = (f"Empirical CDF of Psi over {e.x.size} validation plants for {comparison}: Psi < 0 means the latent "
               "method found a better value. The shaded band is the DKW confidence band.")
    return Figure(f"Performance gap: {comparison}", data, layout, caption)


def convergence_figures(curves: Sequence[D.Convergence], colours: Colours, what: str = "plants") -> list[Figure]:
    """Two panels: mean with its 95 % interval, and median with the interquartile range."""
    # Log axes only when every best-so-far value is positive (MPC costs J can be negative) and
    # the curves span a decade; then the interval's lower end is held at the smallest value seen.
    positive = all(c.minimum is not None and np.all(c.minimum[np.isfinite(c.minimum)] > 0) for c in curves)
    log_mean = positive and D.use_log_axis([c.mean for c in curves])
    log_median = positive and D.use_log_axis([np.r_[c.q25, c.q75] for c in curves])
    mean_data, median_data = [], []
    for c in curves:
        col = colours(c.method)
        lo = np.maximum(c.mean_lo, c.minimum) if log_mean else c.mean_lo
        mean_data += _band(c.evals, lo, c.mean_hi, col, f"{_t(c.method)}: 95 % CI", c.method, show=False)
        mean_data.append({"type": "scatter", "x": _list(c.evals), "y": _list(c.mean), "mode": "lines", "name": _t(c.method),
                          "line": {"color": col}, "legendgroup": c.method})
        median_data += _band(c.evals, c.q25, c.q75, col, f"{_t(c.method)}: IQR", c.method, show=False)
        median_data.append({"type": "scatter", "x": _list(c.evals), "y": _list(c.median), "mode": "lines", "name": _t(c.method),
                            "line": {"color": col}, "legendgroup": c.method})
    n = max((int(c.n[0]) for c in curves if c.n.size), default=0)
    figs = []
    for title, data, log, band in (("mean", mean_data, log_mean, "95 % confidence interval of the mean"),
                                   ("median", median_data, log_median, "interquartile range")):
        layout = _layout(xaxis={"title": {"text": "evaluations"}},
                         yaxis={"title": {"text": f"best-so-far f ({title})"}, "type": "log" if log else "linear"})
        figs.append(Figure(f"Convergence: {title} best-so-far", data, layout,
                           f"{title.capitalize()} over {n} {what} with the {band}" + (", log axis." if log else ".")))
    return figs


def single_convergence_figure(evals: np.ndarray, f: np.ndarray, best: np.ndarray, ok: np.ndarray, method: str) -> Figure:
    """One calibration run: every evaluation and the best-so-far line; failures in red."""
    ok = np.asarray(ok, bool)
    # Failed runs carry a huge penalised value; drawn at their real height they would squash the
    # rest, so they sit at the top of the successful values with the penalty in the hover text.
    top = float(np.nanmax(f[ok])) if ok.any() else float(np.nanmax(f))
    data = [
        {"type": "scatter", "x": _list(evals[ok]), "y": _list(f[ok]), "mode": "markers", "name": "evaluation",
         "marker": {"size": 5, "color": PALETTE[0], "opacity": 0.6}},
        {"type": "scatter", "x": _list(evals), "y": _list(best), "mode": "lines", "name": "best so far",
         "line": {"shape": "hv", "color": PALETTE[1]}},
    ]
    if (~ok).any():
        data.append({"type": "scatter", "x": _list(evals[~ok]), "y": [top] * int((~ok).sum()), "mode": "markers",
                     "name": f"failed ({int((~ok).sum())})", "marker": {"symbol": "x", "size": 8, "color": FAILED},
                     "text": [f"failed: penalised f = {v:.4g}" for v in f[~ok]], "hoverinfo": "x+text"})
    log = D.use_log_axis([f[ok], best[np.isfinite(best)]])
    layout = _layout(xaxis={"title": {"text": "evaluations"}}, yaxis={"title": {"text": "f"}, "type": "log" if log else "linear"})
    return Figure(f"Convergence of {method}", data, layout,
                  "Every evaluation and the best value so far; failed experiments are marked at the top (hover for "
                  "their penalised value, which the optimiser was told).")


def histogram_grid(title: str, variables: Sequence[Mapping[str, Any]], groups: Mapping[str, np.ndarray],
                   colours: Colours, caption: str, columns: int = 4) -> Figure:
    """One panel per variable on its own scale; one step histogram per group (method)."""
    n = len(variables)
    rows = math.ceil(n / columns)
    gap_x = 0.06
    width = (1 - gap_x * (columns - 1)) / columns
    height = (1 - 0.08 * (rows - 1)) / rows
    data, layout = [], _layout(height=max(260, 200 * rows + 80), showlegend=True)
    layout.pop("xaxis"), layout.pop("yaxis")
    for i, var in enumerate(variables):
        r, c = divmod(i, columns)
        suffix = "" if i == 0 else str(i + 1)
        x0 = c * (width + gap_x)
        y1 = 1 - r * (height + 0.08)
        log = bool(var.get("log")) and float(var["lower"]) > 0
        unit = f" [{var['unit']}]" if var.get("unit") else ""
        layout[f"xaxis{suffix}"] = {"domain": [x0, x0 + width], "anchor": f"y{suffix}", "type": "log" if log else "linear",
                                    "title": {"text": _t(f"{var['name']}{unit}"), "font": {"size": 11}}, "gridcolor": "#eee", "zeroline": False,
                                    "tickfont": {"size": 9}}
        layout[f"yaxis{suffix}"] = {"domain": [max(0, y1 - height + 0.06), y1], "anchor": f"x{suffix}", "gridcolor": "#eee", "zeroline": False,
                                    "tickfont": {"size": 9}, "rangemode": "tozero"}
        for method, X in groups.items():
            h = D.histogram(X[:, i], var)
            # An exact step outline: each bin's level from its left edge to its right edge.
            data.append({"type": "scatter", "x": _list(np.r_[h.edges[0], h.edges]),
                         "y": _list(np.r_[0, h.fraction, 0]), "mode": "lines", "line": {"shape": "hv", "color": colours(method), "width": 1.5},
                         "name": _t(method), "legendgroup": method, "showlegend": i == 0,
                         "xaxis": f"x{suffix}", "yaxis": f"y{suffix}"})
    layout["legend"] = {"orientation": "h", "y": 1.02, "yanchor": "bottom"}
    layout["margin"] = {"l": 40, "r": 10, "t": 40, "b": 40}
    return Figure(title, data, layout, caption)


def trajectory_figure(method: str, bands: Mapping[str, D.TrajectoryBand], colour: str, single: bool = False) -> Figure:
    """Each signal (with its reference) on a stacked panel: mean and 10-90 % band of successful
    runs, failed runs drawn."""
    signals = [s for s in bands if not s.endswith("_ref")]
    layout = _layout(height=200 * len(signals) + 80)
    layout.pop("xaxis"), layout.pop("yaxis")
    data: list[dict] = []
    step = 1.0 / len(signals)
    any_band = next(iter(bands.values()))
    for i, s in enumerate(signals):
        b = bands[s]
        suffix = "" if i == 0 else str(i + 1)
        ax, ay = f"x{suffix}", f"y{suffix}"
        top = 1 - i * step
        layout[f"xaxis{suffix}"] = {"domain": [0, 1], "anchor": ay, "gridcolor": "#eee", "matches": "x" if i else None,
                                    "showticklabels": i == len(signals) - 1,
                                    "title": {"text": "time t [s]"} if i == len(signals) - 1 else None}
        layout[f"yaxis{suffix}"] = {"domain": [top - step + 0.06, top], "anchor": ax, "gridcolor": "#eee", "zeroline": False,
                                    "title": {"text": s, "font": {"size": 11}}}
        ref = bands.get(f"{s}_ref")
        focus = _focus_range(b, ref)
        if focus is not None:
            # Scale to the successful runs: a diverging failed run would flatten them into a line.
            layout[f"yaxis{suffix}"]["range"] = focus
        if not single:
            data += _band(b.t, b.lo, b.hi, colour, "10-90 % of successful runs", "band", xaxis=ax, yaxis=ay, show=i == 0)
        data.append({"type": "scatter", "x": _list(b.t), "y": _list(b.mean), "mode": "lines",
                     "name": "measured" if single else "mean of successful runs",
                     "line": {"color": colour}, "legendgroup": "mean", "showlegend": i == 0, "xaxis": ax, "yaxis": ay})
        if ref is not None:
            data.append({"type": "scatter", "x": _list(ref.t), "y": _list(ref.mean), "mode": "lines",
                         "name": f"reference {s}_ref", "line": {"color": "black", "dash": "dash", "width": 1},
                         "xaxis": ax, "yaxis": ay})
        for j, y in enumerate(b.failed):
            data.append({"type": "scatter", "x": _list(b.t), "y": _list(y), "mode": "lines", "name": "failed run",
                         "line": {"color": FAILED, "width": 0.8}, "opacity": 0.6, "legendgroup": "failed",
                         "showlegend": i == 0 and j == 0, "xaxis": ax, "yaxis": ay})
    layout["legend"] = {"orientation": "h", "y": 1.02, "yanchor": "bottom"}
    layout["margin"] = {"l": 70, "r": 10, "t": 40, "b": 40}
    n_ok, n_failed = any_band.n_ok, any_band.n_failed
    if single:
        status = "ran to the end" if n_failed == 0 else "failed (drawn in red)"
        return Figure(f"Closed loop: {method}", data, layout, f"One closed-loop experiment; it {status}.")
    caption = (f"{n_ok + n_failed} test plants under the hyperparameters {method} found: {n_ok} ran to the end, "
               f"{n_failed} failed" + (" (drawn in red" + (f", first {len(any_band.failed)}" if n_failed > len(any_band.failed) else "") + "; the axes follow the successful runs)." if n_failed else "."))
    return Figure(f"Closed loop with {method}: {n_failed} of {n_ok + n_failed} runs failed", data, layout, caption)


def _focus_range(b: D.TrajectoryBand, ref: D.TrajectoryBand | None) -> list[float] | None:
    values = np.r_[b.lo, b.hi, ref.mean if ref is not None else []]
    values = values[np.isfinite(values)]
    if not b.failed or values.size == 0:
        return None
    lo, hi = float(values.min()), float(values.max())
    pad = 0.25 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.5
    return [lo - pad, hi + pad]


def scatter_pairs(title: str, pairs: Sequence[tuple[int, int]], names: Sequence[str], layers: Sequence[tuple[str, np.ndarray, dict]],
                  caption: str, columns: int = 3, ranges: Sequence[tuple[float, float]] | None = None,
                  logs: Sequence[bool] | None = None) -> Figure:
    """Pairwise 2-D projections; each layer is (name, points (n, d), marker dict)."""
    columns = max(1, min(columns, len(pairs)))
    rows = math.ceil(len(pairs) / columns)
    # One or two panels stay about square instead of stretching over the page.
    width = (1 - 0.07 * (columns - 1)) / columns if len(pairs) > 2 else min(0.45, (1 - 0.07 * (columns - 1)) / columns)
    height = (1 - 0.12 * (rows - 1)) / rows
    layout = _layout(height=(300 if len(pairs) > 2 else 420) * rows + 60)
    layout.pop("xaxis"), layout.pop("yaxis")
    data: list[dict] = []
    for k, (i, j) in enumerate(pairs):
        r, c = divmod(k, columns)
        suffix = "" if k == 0 else str(k + 1)
        x0, y1 = c * (width + 0.07), 1 - r * (height + 0.12)
        xa = {"domain": [x0, x0 + width], "anchor": f"y{suffix}", "title": {"text": _t(names[i]), "font": {"size": 11}}, "gridcolor": "#eee", "zeroline": False}
        ya = {"domain": [y1 - height, y1], "anchor": f"x{suffix}", "title": {"text": _t(names[j]), "font": {"size": 11}}, "gridcolor": "#eee", "zeroline": False}
        for axis, idx in ((xa, i), (ya, j)):
            if logs is not None and logs[idx]:
                axis["type"] = "log"
            elif ranges is not None:
                lo, hi = ranges[idx]
                pad = 0.03 * (hi - lo)  # markers on the box boundary stay whole
                axis["range"] = [lo - pad, hi + pad]
        layout[f"xaxis{suffix}"], layout[f"yaxis{suffix}"] = xa, ya
        for n, (name, P, marker) in enumerate(layers):
            if "colorbar" in marker:
                right = (columns - 1) * (width + 0.07) + width
                marker = {**marker, "colorbar": {**marker["colorbar"], "x": right + 0.02, "xanchor": "left"}}
            data.append({"type": "scatter", "x": _list(P[:, i]), "y": _list(P[:, j]),
                         "mode": "markers", "name": _t(name), "marker": marker, "legendgroup": name, "showlegend": k == 0,
                         "xaxis": f"x{suffix}", "yaxis": f"y{suffix}"})
    layout["legend"] = {"orientation": "h", "y": 1.02, "yanchor": "bottom"}
    layout["margin"] = {"l": 50, "r": 10, "t": 40, "b": 40}
    return Figure(title, data, layout, caption)


def bar_figure(title: str, labels: Sequence[str], values: np.ndarray, ytitle: str, caption: str, tickformat: str = "") -> Figure:
    data = [{"type": "bar", "x": [_t(v) for v in labels], "y": _list(values), "marker": {"color": PALETTE[0]}, "name": ytitle}]
    layout = _layout(showlegend=False, yaxis={"title": {"text": ytitle}, "tickformat": tickformat}, xaxis={"type": "category"})
    return Figure(title, data, layout, caption)


def heatmap_figure(title: str, M: np.ndarray, xlabels: Sequence[str], ylabels: Sequence[str], caption: str) -> Figure:
    lim = float(np.nanmax(np.abs(M))) if M.size else 1.0
    data = [{"type": "heatmap", "z": [_list(row) for row in M], "x": [_t(v) for v in xlabels], "y": [_t(v) for v in ylabels], "colorscale": "RdBu",
             "zmin": -lim, "zmax": lim, "reversescale": True, "colorbar": {"title": {"text": "weight"}}}]
    layout = _layout(height=max(300, 22 * len(ylabels) + 120), xaxis={"type": "category"}, yaxis={"type": "category", "autorange": "reversed"})
    return Figure(title, data, layout, caption)


def lines_figure(title: str, series: Mapping[str, tuple[np.ndarray, np.ndarray]], xtitle: str, ytitle: str, caption: str,
                 colours: Colours | None = None) -> Figure:
    colours = colours or Colours()
    data = [{"type": "scatter", "x": _list(x), "y": _list(y), "mode": "lines", "name": _t(name), "line": {"color": colours(name)}}
            for name, (x, y) in series.items()]
    log = D.use_log_axis([y for _, y in series.values()])
    layout = _layout(xaxis={"title": {"text": xtitle}}, yaxis={"title": {"text": ytitle}, "type": "log" if log else "linear"})
    return Figure(title, data, layout, caption)


def ecdf_values_figure(title: str, series: Mapping[str, np.ndarray], xtitle: str, caption: str, colours: Colours) -> Figure:
    """Plain ECDFs of some values per group (e.g. the best value per instance in a dataset)."""
    data = []
    allv = []
    for name, v in series.items():
        x, F = D.step_points(*ecdf(v))
        allv.append(x)
        data.append({"type": "scatter", "x": _list(x), "y": _list(F), "mode": "lines", "name": _t(name),
                     "line": {"shape": "hv", "color": colours(name)}})
    log = D.use_log_axis(allv)
    layout = _layout(xaxis={"title": {"text": xtitle}, "type": "log" if log else "linear"},
                     yaxis={"title": {"text": "fraction"}, "range": [0, 1.02]})
    return Figure(title, data, layout, caption)


def interval_figure(rows: Sequence[Any], colours: Colours) -> Figure:
    """Mean paired difference against the best other method per budget, with its 95 % bootstrap
    interval as error bars (``rows``: :class:`calib.compare.PairedComparison`); below 0 is better."""
    data = []
    methods = list(dict.fromkeys(r.method for r in rows))
    for i, m in enumerate(methods):
        mine = [r for r in rows if r.method == m]
        # A small sideways offset per method keeps the error bars of one budget apart.
        x = [r.budget * (1 + 0.03 * (i - (len(methods) - 1) / 2)) for r in mine]
        y = [r.mean_difference for r in mine]
        data.append({
            "type": "scatter", "mode": "markers", "name": _t(m), "x": _list(x), "y": _list(y),
            "marker": {"color": colours(m), "size": 8, "symbol": ["circle" if r.verdict == "undecided" else "diamond" for r in mine]},
            "error_y": {"type": "data", "symmetric": False, "array": _list([r.high - r.mean_difference for r in mine]),
                        "arrayminus": _list([r.mean_difference - r.low for r in mine]), "color": colours(m)},
            "text": [_t(f"{m} - {r.baseline} at {r.budget}: {r.verdict} ({r.wins}/{r.ties}/{r.losses})") for r in mine],
            "hoverinfo": "text+y",
        })
    budgets = sorted({r.budget for r in rows})
    layout = _layout(xaxis={"title": {"text": "budget (experiments)"}, "type": "log" if len(budgets) > 1 else "linear",
                            "tickvals": budgets, "ticktext": [str(b) for b in budgets]},
                     yaxis={"title": {"text": "mean of best(method) - best(other)"}, "zeroline": True,
                            "zerolinecolor": "#444", "zerolinewidth": 1})
    return Figure("Paired differences against the best other method", data, layout,
                  "Per method and budget: the mean over plants of the method's best value minus that of the best other "
                  "method there, with the 95 % bootstrap interval. Below 0 the method is lower (better); a diamond marks "
                  "an interval that excludes 0 (better or worse), a circle one that does not (undecided).")
