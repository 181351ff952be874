"""How sure a comparison of methods is: paired per-plant differences with bootstrap intervals.

Every method of a validation or benchmark runs on the same plants with the same experiment
seeds, so methods are compared plant by plant: d_i = best_method(i) - best_baseline(i) at one
budget (lower is better, so d < 0 is a win). A method is called *better* (or *worse*) than the
baseline only where the 95 % bootstrap interval of the mean difference excludes zero; otherwise
(and with fewer than two plants, which give no interval) the comparison is *undecided*, whatever
the win count says.
"""

from __future__ import annotations

import inspect
from dataclasses import asdict, dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import scipy.stats

CONFIDENCE = 0.95
RESAMPLES = 2000


@dataclass(frozen=True)
class PairedComparison:
    """One method against one baseline at one budget, over the plants both have."""

    method: str
    baseline: str
    budget: int
    plants: int
    mean_difference: float
    """Mean over plants of best(method) - best(baseline); negative: the method is lower."""
    low: float
    """Lower end of the bootstrap interval of the mean difference."""
    high: float
    wins: int
    """Plants where the method is strictly lower than the baseline."""
    ties: int
    losses: int
    median_difference: float = float("nan")
    """Median over plants of best(method) - best(baseline) (the interval is the mean's)."""

    @property
    def verdict(self) -> str:
        if self.high < 0:
            return "better"
        if self.low > 0:
            return "worse"
        return "undecided"

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "verdict": self.verdict}


def _seed_keyword() -> str:
    # scipy 1.15 renamed random_state to rng (SPEC 7); both are supported in the declared range.
    return "rng" if "rng" in inspect.signature(scipy.stats.bootstrap).parameters else "random_state"


def mean_interval(d: np.ndarray, seed: int = 0, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``d`` (a point interval when d is constant;
    none, NaN, for fewer than two plants: one plant says nothing about the spread)."""
    d = np.asarray(d, dtype=float)
    if d.size < 2:
        return float("nan"), float("nan")
    if np.ptp(d) == 0:
        return float(d[0]), float(d[0])
    res = scipy.stats.bootstrap((d,), np.mean, confidence_level=confidence, n_resamples=RESAMPLES,
                                method="percentile", vectorized=True, **{_seed_keyword(): np.random.default_rng(seed)})
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def paired(method: np.ndarray, baseline: np.ndarray, *, names: tuple[str, str], budget: int,
           seed: int = 0) -> PairedComparison:
    """Compare two aligned per-plant arrays of best values (lower is better)."""
    a, b = np.asarray(method, dtype=float), np.asarray(baseline, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired comparison needs aligned plants, got {a.shape} and {b.shape}")
    d = a - b
    low, high = mean_interval(d, seed)
    return PairedComparison(
        method=names[0], baseline=names[1], budget=int(budget), plants=int(d.size),
        mean_difference=float(d.mean()) if d.size else float("nan"), low=low, high=high,
        wins=int((d < 0).sum()), ties=int((d == 0).sum()), losses=int((d > 0).sum()),
        median_difference=float(np.median(d)) if d.size else float("nan"),
    )


def best_at(history: pd.DataFrame, budget: int) -> pd.DataFrame:
    """Best successful value per plant (rows) and method (columns) within the first ``budget``
    experiments; a plant whose method has no successful experiment yet is NaN."""
    h = history[(history["eval"] < budget) & history["ok"].astype(bool)]
    return h.groupby(["plant", "method"])["f"].min().unstack("method")


def against_best_baseline(history: pd.DataFrame, method: str, budgets: Sequence[int],
                          baselines: Sequence[str] | None = None, seed: int = 0) -> list[PairedComparison]:
    """At each budget: ``method`` against the baseline with the lowest mean best value there.

    ``history`` holds one row per experiment with columns plant, method, eval, f and ok. Plants
    missing for either side are left out of that pair (their count is in ``plants``).
    """
    out = []
    for budget in budgets:
        table = best_at(history, budget)
        if method not in table:
            continue
        others = [c for c in table.columns if c != method and (baselines is None or c in baselines)]
        if not others:
            continue
        best = min(others, key=lambda c: table[c].mean())
        both = table[[method, best]].dropna()
        out.append(paired(both[method].to_numpy(), both[best].to_numpy(), names=(method, best), budget=budget,
                          seed=seed))
    return out


def all_against_best_baseline(history: pd.DataFrame, budgets: Sequence[int],
                              methods: Sequence[str] | None = None, seed: int = 0) -> list[PairedComparison]:
    """:func:`against_best_baseline` for every method of ``history`` (or ``methods``), each
    against the best of the others at each budget, rows grouped by method."""
    names = list(methods) if methods is not None else [str(m) for m in pd.unique(history["method"])]
    return [r for m in names for r in against_best_baseline(history, m, budgets, seed=seed)]


def format_comparisons(rows: Sequence[PairedComparison], with_method: bool = False) -> str:
    """The comparisons as aligned text, one line per budget (W/T/L: wins, ties, losses), with a
    first column naming the method when ``with_method``."""
    width = max([len(r.method) for r in rows] + [6]) + 2 if with_method else 0
    head = "method".ljust(width) if with_method else ""
    lines = [head + f"{'budget':>6}  {'against':<22} {'mean diff':>10} {'median diff':>11}  {'95 % interval':<24} "
             f"{'W/T/L':>9}  verdict"]
    for r in rows:
        interval = f"[{r.low:.4g}, {r.high:.4g}]" if np.isfinite([r.low, r.high]).all() else f"n/a ({r.plants} plant)"
        wtl = f"{r.wins}/{r.ties}/{r.losses}"
        name = r.method.ljust(width) if with_method else ""
        lines.append(name + f"{r.budget:>6}  {r.baseline:<22} {r.mean_difference:>10.4g} {r.median_difference:>11.4g}  "
                     f"{interval:<24} {wtl:>9}  {r.verdict}")
    return "\n".join(lines)


def comparisons_dict(rows: Sequence[PairedComparison]) -> list[Mapping[str, Any]]:
    return [r.to_dict() for r in rows]


def from_dict(d: Mapping[str, Any]) -> PairedComparison:
    """A comparison read back from :func:`comparisons_dict` (e.g. a benchmark's results.json)."""
    fields = {k: d[k] for k in PairedComparison.__dataclass_fields__ if k in d}
    return PairedComparison(**fields)
