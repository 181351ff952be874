"""The numbers behind each report figure, as pure functions on arrays and data frames.

Every figure of a report is drawn from one of these functions, so the tests can check the
numbers (ECDF steps, the bound line, band edges) without a browser. Nothing here knows about
plotly or HTML.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from calib import bounds as B
from calib.errors import BoundError

# --------------------------------------------------------------------------------------------
# The guarantee of Theorem 1
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GrowthRow:
    """What the bound would use with a larger validation set (same alpha and delta)."""

    m: int
    eps_m: float
    k_star: int
    exists: bool
    """k* <= m: the bound is defined at this m."""
    level: float
    """k*/m: the empirical quantile level the bound reads off."""
    projected: float | None = None
    """Psi_(k*) if the gaps of new plants followed the observed ones: their quantile at level k*/m."""
    smallest: bool = False
    """This is the smallest m for which a bound exists."""


@dataclass(frozen=True)
class Guarantee:
    """One comparison's guarantee, ready to be put into words."""

    comparison: str
    latent: str
    other: str
    m: int
    alpha: float
    delta: float
    eps_m: float
    k_star: int
    bound: float | None
    """Psi_(k*), or None when k* > m."""
    empirical_quantile: float | None
    error: str
    """Why there is no bound (empty when there is one)."""
    stored_bound: float | None
    """The bound the validation run wrote, for a consistency check."""
    growth: tuple[GrowthRow, ...] = field(default_factory=tuple)

    @property
    def consistent(self) -> bool:
        if self.bound is None or self.stored_bound is None:
            return True
        return math.isclose(self.bound, self.stored_bound, rel_tol=1e-9, abs_tol=1e-12)


def split_comparison(name: str) -> tuple[str, str]:
    """'meta-glis vs glis' -> ('meta-glis', 'glis')."""
    latent, sep, other = name.partition(" vs ")
    if not sep:
        return name, ""
    return latent.strip(), other.strip()


def growth_table(m: int, alpha: float, delta: float, psi: np.ndarray | None = None,
                 factors: Sequence[int] = (1, 2, 5, 10)) -> tuple[GrowthRow, ...]:
    """eps_m and k* for m and larger validation sets, plus the smallest m that gives a bound.

    With the observed gaps ``psi``, each row also projects Psi_(k*) as their empirical quantile
    at level k*/m: what the bound would read if new plants' gaps looked like these."""
    smallest = B.minimum_validation_size(alpha, delta)
    sizes = sorted({int(m * f) for f in factors} | {smallest})
    finite = None if psi is None else np.asarray(psi, float)[np.isfinite(psi)]
    rows = []
    for size in sizes:
        k = B.order_statistic_index(size, alpha, delta)
        exists = k <= size
        projected = B.empirical_quantile(finite, k / size) if exists and finite is not None and finite.size else None
        rows.append(GrowthRow(size, B.dkw_epsilon(size, delta), k, exists, k / size, projected, size == smallest))
    return tuple(rows)


def guarantee(comparison: str, psi: np.ndarray, alpha: float, delta: float, stored: Mapping[str, Any] | None = None) -> Guarantee:
    """Recompute Theorem 1 on the gaps of one comparison (the page shows what calib.bounds says)."""
    psi = np.asarray(psi, dtype=float).ravel()
    latent, other = split_comparison(comparison)
    stored_bound = None
    if stored and isinstance(stored.get("bound"), Mapping):
        stored_bound = stored["bound"].get("bound")
    m = int(psi.size)
    growth = growth_table(max(m, 1), alpha, delta, psi)
    if m == 0:
        return Guarantee(comparison, latent, other, 0, alpha, delta, math.nan, 0, None, None,
                         "no performance gaps were recorded", stored_bound, growth)
    eps = B.dkw_epsilon(m, delta)
    k = B.order_statistic_index(m, alpha, delta)
    try:
        gb = B.gap_bound(psi, alpha, delta)
    except BoundError as exc:
        quantile = B.empirical_quantile(psi[np.isfinite(psi)], 1 - alpha) if np.isfinite(psi).any() else None
        return Guarantee(comparison, latent, other, m, alpha, delta, eps, k, None, quantile, str(exc),
                         stored_bound, growth)
    return Guarantee(comparison, latent, other, m, alpha, delta, gb.eps_m, gb.k_star, gb.bound,
                     gb.empirical_quantile, "", stored_bound, growth)


def percent(value: float | None, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{100 * value:.{digits}f} %"


def guarantee_sentence(g: Guarantee, reference: str | None = None) -> str:
    """The guarantee in plain words with the numbers filled in (``reference`` names the reference optimiser)."""
    other = f"the reference optimiser {g.other}" if reference and g.other == reference else g.other
    if g.bound is None:
        return (
            f"No guarantee for {g.latent} against {g.other} yet: {g.error}."
            if g.error else f"No guarantee for {g.latent} against {g.other}."
        )
    if g.bound >= 0:
        outcome = f"loses at most Psi_(k*) = {percent(g.bound)} against {other}"
    else:
        outcome = f"does at least {percent(-g.bound)} better than {other} (Psi_(k*) = {percent(g.bound)})"
    return (
        f"With probability at least 1 - delta = {percent(1 - g.delta, 0)} over the validation set of m = {g.m} "
        f"plants, a new plant from this family calibrated in the latent space with {g.latent} {outcome}, "
        f"with probability at least 1 - alpha = {percent(1 - g.alpha, 0)} (k* = {g.k_star}, eps_m = {g.eps_m:.4f})."
    )


# --------------------------------------------------------------------------------------------
# ECDF of the performance gap
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EcdfData:
    """The step function, its DKW band and the two vertical lines of one comparison."""

    x: np.ndarray
    """Sorted gaps Psi."""
    F: np.ndarray
    """i/m at each sorted gap."""
    band_lower: np.ndarray
    band_upper: np.ndarray
    bound: float | None
    quantile: float | None
    alpha: float
    delta: float


def ecdf_data(psi: np.ndarray, alpha: float, delta: float) -> EcdfData:
    psi = np.asarray(psi, dtype=float).ravel()
    psi = psi[np.isfinite(psi)]
    x, F = B.ecdf(psi)
    if x.size:
        _, lo, hi = B.dkw_band(psi, delta)
        quantile = B.empirical_quantile(psi, 1 - alpha)
    else:
        lo, hi, quantile = np.array([]), np.array([]), None
    try:
        bound = B.gap_bound(psi, alpha, delta).bound
    except BoundError:
        bound = None
    return EcdfData(x, F, lo, hi, bound, quantile, alpha, delta)


def step_points(x: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points of a right-continuous step drawn with plotly's 'hv' shape, starting at F = 0."""
    if x.size == 0:
        return x, F
    return np.concatenate([[x[0]], x]), np.concatenate([[0.0], F])


# --------------------------------------------------------------------------------------------
# Convergence of best-so-far
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Convergence:
    """Best-so-far statistics over plants at each evaluation count, for one method."""

    method: str
    evals: np.ndarray
    """1-based number of evaluations."""
    n: np.ndarray
    """Plants that reached this many evaluations."""
    mean: np.ndarray
    mean_lo: np.ndarray
    mean_hi: np.ndarray
    """95 % confidence interval of the mean (normal approximation)."""
    median: np.ndarray
    q25: np.ndarray
    q75: np.ndarray
    minimum: np.ndarray | None = None
    """Smallest best-so-far over plants (decides whether a log axis can show every value)."""


def best_so_far_matrix(history: pd.DataFrame, group: str = "plant") -> tuple[np.ndarray, np.ndarray]:
    """(evals, matrix plants x evals) of best-so-far; NaN after a plant's last evaluation.

    Uses the recorded best_so_far column when present, else the running minimum of f."""
    frame = history.sort_values([group, "eval"]) if group in history else history.sort_values("eval")
    if "best_so_far" not in frame:
        frame = frame.assign(best_so_far=frame.groupby(group)["f"].cummin() if group in frame else frame["f"].cummin())
    groups = [g for _, g in frame.groupby(group, sort=True)] if group in frame else [frame]
    length = int(max(g["eval"].max() for g in groups)) + 1
    M = np.full((len(groups), length), np.nan)
    for i, g in enumerate(groups):
        M[i, g["eval"].to_numpy(dtype=int)] = g["best_so_far"].to_numpy(dtype=float)
    # best_so_far is inf until a run's first successful evaluation: no value yet, not infinity.
    M[~np.isfinite(M)] = np.nan
    return np.arange(1, length + 1), M


def convergence(history: pd.DataFrame, method: str, group: str = "plant") -> Convergence:
    evals, M = best_so_far_matrix(history, group)
    n = np.sum(np.isfinite(M), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"), _quiet():
        mean = np.nanmean(M, axis=0)
        sd = np.nanstd(M, axis=0, ddof=1) if M.shape[0] > 1 else np.zeros(M.shape[1])
        half = 1.96 * np.nan_to_num(sd) / np.sqrt(np.maximum(n, 1))
        q25, median, q75 = np.nanpercentile(M, [25, 50, 75], axis=0)
        minimum = np.nanmin(M, axis=0)
    return Convergence(method, evals, n, mean, mean - half, mean + half, median, q25, q75, minimum)


@contextmanager
def _quiet() -> Iterator[None]:
    """Silence numpy's all-NaN-slice warnings for evaluation counts no plant reached."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def use_log_axis(arrays: Sequence[np.ndarray], decades: float = 1.0) -> bool:
    """Log axis only when every value is positive (MPC costs can be negative) and they span decades."""
    values = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays]) if arrays else np.array([])
    values = values[np.isfinite(values)]
    if values.size == 0 or np.any(values <= 0):
        return False
    return math.log10(values.max() / values.min()) >= decades


# --------------------------------------------------------------------------------------------
# Results table
# --------------------------------------------------------------------------------------------


def default_budgets(max_evals: int) -> list[int]:
    picks = [b for b in (5, 10, 20, 30, 50, 100, 200, 500) if b < max_evals]
    return sorted(set(picks[-4:] + [max_evals]))


def results_table(history: pd.DataFrame, final: pd.DataFrame | None, budgets: Sequence[int] | None) -> tuple[list[int], list[dict[str, Any]]]:
    """Per method: mean and median best value at each budget, failures, time spent."""
    max_evals = int(history["eval"].max()) + 1 if len(history) else 0
    budgets = sorted({int(b) for b in (budgets or default_budgets(max_evals)) if 0 < int(b) <= max_evals}) or [max_evals]
    rows = []
    for method, h in history.groupby("method", sort=False):
        _, M = best_so_far_matrix(h)
        row: dict[str, Any] = {"method": method, "plants": int(M.shape[0]), "at": {}}
        for b in budgets:
            if b > M.shape[1]:
                row["at"][b] = (math.nan, math.nan)  # this method stopped earlier
                continue
            col = M[:, b - 1]
            col = col[np.isfinite(col)]
            row["at"][b] = (float(np.mean(col)), float(np.median(col))) if col.size else (math.nan, math.nan)
        with _quiet():
            last = np.nanmin(M, axis=1)
        last = last[np.isfinite(last)]
        row["final"] = (float(np.mean(last)), float(np.median(last))) if last.size else (math.nan, math.nan)
        row["evals_per_plant"] = int(M.shape[1])
        ok = h["ok"].astype(bool) if "ok" in h else pd.Series(True, index=h.index)
        row["evals"] = len(h)
        row["failures"] = int((~ok).sum())
        row["reasons"] = top_reasons(h[~ok]) if "reason" in h else ""
        if final is not None and "method" in final and "seconds" in final:
            fm = final[final["method"] == method]
            row["seconds_total"] = float(fm["seconds"].sum())
            row["seconds_mean"] = float(fm["seconds"].mean()) if len(fm) else math.nan
        rows.append(row)
    return budgets, rows


def top_reasons(failed: pd.DataFrame, n: int = 3) -> str:
    if failed.empty:
        return ""
    counts = failed["reason"].fillna("").astype(str).replace("", "unknown").value_counts()
    return "; ".join(f"{reason} ({count})" for reason, count in counts.head(n).items())


# --------------------------------------------------------------------------------------------
# Hyperparameter distributions
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Histogram:
    """Fraction of points per bin, over a variable's own range (log-spaced bins when log)."""

    edges: np.ndarray
    fraction: np.ndarray
    outside: int
    """Points outside the variable's range (not binned, but counted)."""


def bin_edges(variable: Mapping[str, Any], bins: int = 30) -> np.ndarray:
    lo, hi = float(variable["lower"]), float(variable["upper"])
    if variable.get("log") and lo > 0:
        return np.logspace(math.log10(lo), math.log10(hi), bins + 1)
    if variable.get("integer") and hi - lo + 1 <= bins:
        return np.arange(math.floor(lo), math.floor(hi) + 2) - 0.5
    return np.linspace(lo, hi, bins + 1)


def histogram(values: np.ndarray, variable: Mapping[str, Any], bins: int = 30) -> Histogram:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    edges = bin_edges(variable, bins)
    inside = (values >= edges[0]) & (values <= edges[-1])
    counts, _ = np.histogram(values[inside], bins=edges)
    total = max(values.size, 1)
    return Histogram(edges, counts / total, int(values.size - inside.sum()))


def optima(history: pd.DataFrame, group: str = "plant") -> pd.DataFrame:
    """The best evaluation of each (group, method): where each run ended up."""
    keys = [k for k in (group, "method") if k in history]
    # A run whose best is a failure still counts, through its penalised value.
    idx = history.groupby(keys, sort=False)["f"].idxmin() if keys else [history["f"].idxmin()]
    return history.loc[list(idx)]


# --------------------------------------------------------------------------------------------
# Closed-loop trajectories
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectoryBand:
    """One signal of one method on a common time grid: mean and band over successful runs."""

    signal: str
    t: np.ndarray
    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    """10th and 90th percentiles over successful runs."""
    failed: list[np.ndarray]
    """Each failed run on the grid, shown on its own."""
    failed_plants: list[Any]
    n_ok: int
    n_failed: int


NOT_SIGNALS = {"plant", "method", "t", "ok", "J", "osqp_iterations", "compute_time", "qp_status"}
"""Columns of a stored trajectory table that are not signals of the plant."""


def signal_names(traj: pd.DataFrame) -> list[str]:
    """The plant's signals in a stored trajectory table, in column order: outputs and inputs
    (``<s>_ref``, ``<s>_true`` and ``<s>_disturbance`` belong to their signal ``s``)."""
    derived = ("_ref", "_true", "_disturbance")
    return [c for c in traj.columns if c not in NOT_SIGNALS and not c.startswith("x_hat_") and not c.endswith(derived)]


def trajectory_bands(traj: pd.DataFrame, signals: Sequence[str] | None = None, points: int = 400,
                     max_failed_shown: int = 20) -> dict[str, TrajectoryBand]:
    """Resample each plant's run onto one grid and summarise; a failed run is counted and drawn.
    ``signals`` default to every signal of the table; each one's reference is ``<s>_ref``."""
    signals = signal_names(traj) if signals is None else list(signals)
    runs = [(plant, g.sort_values("t")) for plant, g in traj.groupby("plant", sort=True)]
    t_end = max(float(g["t"].max()) for _, g in runs)
    t_start = min(float(g["t"].min()) for _, g in runs)
    grid = np.linspace(t_start, t_end, points)
    status = {plant: bool(g["ok"].astype(bool).all()) if "ok" in g else True for plant, g in runs}
    out = {}
    for signal in [s for s in signals if s in traj]:
        ok_rows, failed, failed_plants = [], [], []
        for plant, g in runs:
            y = np.interp(grid, g["t"].to_numpy(float), g[signal].to_numpy(float), right=np.nan)
            if status[plant]:
                ok_rows.append(y)
            else:
                failed_plants.append(plant)
                if len(failed) < max_failed_shown:
                    failed.append(y)
        if ok_rows:
            Y = np.vstack(ok_rows)
            with _quiet():
                mean = np.nanmean(Y, axis=0)
                lo, hi = np.nanpercentile(Y, [10, 90], axis=0)
        else:
            mean = lo = hi = np.full(grid.size, np.nan)
        out[signal] = TrajectoryBand(signal, grid, mean, lo, hi, failed, failed_plants, len(ok_rows), len(failed_plants))
    plant, g = runs[0]
    for name in [f"{s}_ref" for s in signals if f"{s}_ref" in traj]:
        ref = np.interp(grid, g["t"].to_numpy(float), g[name].to_numpy(float))
        out[name] = TrajectoryBand(name, grid, ref, ref, ref, [], [], 1, 0)
    return out


# --------------------------------------------------------------------------------------------
# Latent space
# --------------------------------------------------------------------------------------------


def coordinate_pairs(names: Sequence[str], spread: np.ndarray | None = None, limit: int = 6) -> list[tuple[int, int]]:
    """Which pairs of coordinates to project onto: the most varied coordinates, paired in order."""
    n = len(names)
    if n < 2:
        return []
    order = list(np.argsort(-np.asarray(spread))) if spread is not None else list(range(n))
    chosen = order[: min(n, 2 * limit)]
    pairs = [(int(chosen[i]), int(chosen[i + 1])) for i in range(0, len(chosen) - 1, 2)]
    return pairs[:limit]
