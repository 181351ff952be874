"""The report section of a calibration session (``calib calibrate --external``).

Drawn from what the session stored only (history, result, the training optima copied at its
start, the told trajectories): no model is loaded and no family is built at render time, and
nothing of calib.session (the optimiser behind it) is imported.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from calib.report import figures as F
from calib.report.runs import Run
from calib.report.sections import Context, Section, Table, columns_of, fmt, x_variables

HISTORY, RESULT, TRAINING = "history.parquet", "result.json", "training_optima.parquet"
"""Files of a session directory (calib.session writes them)."""
MAX_TRAJECTORIES = 6
"""Trajectories drawn per signal: the best, the latest and the first few others."""


def session_section(run: Run, ctx: Context, sid: str) -> Section:
    sec = Section(sid, f"Calibration session ({run.label})", run)
    m = run.manifest
    theta = m.get("theta")
    budget = run.settings.get("budget")
    if theta is None:
        sec.intro.append("Plant: theta unknown; the initial design came from the optima of all training plants.")
    else:
        tv = x_variables(run, prefix="theta.")
        names = [v["name"] for v in tv] if len(tv) == len(theta) else [f"theta{i + 1}" for i in range(len(theta))]
        sec.intro.append("Plant: " + ", ".join(f"{n} = {fmt(v)}" for n, v in zip(names, theta))
                         + "; the initial design came from the nearest training plants.")
    if m.get("warning"):
        sec.notes.append(str(m["warning"]))
    result = run.json(RESULT)
    if isinstance(result, Mapping) and result.get("guarantee"):
        sec.intro.append(f"Guarantee: {result['guarantee']}.")
    history = run.parquet(HISTORY)
    if history is None or history.empty:
        sec.notes.append("No experiment has been told yet (`calib ask`, run it, `calib tell`).")
        return sec
    h = history.sort_values("eval")
    ok = h["ok"].astype(bool).to_numpy()
    f = h["f"].to_numpy(float)
    best = h["best_so_far"].to_numpy(float)
    sec.intro.append(f"{len(h)} of {budget} experiments told, {int((~ok).sum())} failed.")
    sec.add(F.single_convergence_figure(h["eval"].to_numpy(float) + 1, f, best, ok, "the session"))
    sec.add(Table("Experiments", ["trial", "J", "best so far", "told as", "note"],
                  [[str(int(r["eval"])), fmt(r["f"]), fmt(r["best_so_far"]), str(r.get("source", "")),
                    ("failed: " if not r["ok"] else "") + str(r.get("reason") or "")] for _, r in h.iterrows()]))
    if isinstance(result, Mapping) and isinstance(result.get("best_settings"), Mapping):
        sec.add(Table(f"Best hyperparameters so far (trial {result.get('best_trial')}, J = {fmt(result.get('best_f'))})",
                      ["setting", "value"], [[str(k), fmt(v)] for k, v in result["best_settings"].items()],
                      "In the units the controller uses."))
    variables = x_variables(run, h)
    cols = [c for c in columns_of(variables) if c in h]
    training = run.parquet(TRAINING)
    if cols:
        groups = {}
        if training is not None and all(c in training for c in cols):
            groups["training optima"] = training[cols].to_numpy(float)
        groups["experiments"] = h[cols].to_numpy(float)
        if ok.any():
            groups["best so far"] = h[cols].to_numpy(float)[[int(np.argmin(np.where(ok, f, np.inf)))]]
        caption = ("The hyperparameters of every experiment of the session and of its best one, against the best "
                   "point of each training plant: a chosen value far outside the training optima is one the "
                   "model never saw work.")
        if "training optima" not in groups:
            caption += " (The training optima were not stored with this session.)"
        sec.add(F.histogram_grid("Hyperparameters tried against the training optima",
                                 [v for v in variables if "x." + v["name"] in h], groups, ctx.colours, caption))
    _trajectories(sec, run, h, ok, f)
    return sec


def _trajectories(sec: Section, run: Run, h: pd.DataFrame, ok: np.ndarray, f: np.ndarray) -> None:
    if "trajectory" not in h or not (h["trajectory"].astype(str) != "").any():
        return
    told = h[h["trajectory"].astype(str) != ""]
    best_i = int(np.argmin(np.where(ok, f, np.inf))) if ok.any() else None
    best_trial = None if best_i is None else int(h["eval"].iloc[best_i])
    chosen = [int(t) for t in told["eval"]]
    order = ([best_trial] if best_trial in chosen else []) + [chosen[-1]] + chosen
    picked = list(dict.fromkeys(order))[:MAX_TRAJECTORIES]
    signals = run.manifest.get("signals") or {}
    outputs = list(signals.get("outputs") or [])
    inputs = list(signals.get("inputs") or [])
    tables = {}
    for trial in picked:
        rel = str(told.loc[told["eval"] == trial, "trajectory"].iloc[0])
        path = run.path / rel
        if not path.is_file():
            run.problems.append(f"{run.rel}/{rel} is missing")
            continue
        try:
            tables[trial] = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
        except (OSError, ValueError) as exc:
            run.problems.append(f"{run.rel}/{rel}: {exc}")
    if not tables:
        return
    colours = F.Colours()
    for signal in outputs + inputs:
        series = {}
        for trial, table in tables.items():
            if signal in table and "t" in table:
                label = f"trial {trial}" + (" (best)" if trial == best_trial else "")
                series[label] = (table["t"].to_numpy(float), table[signal].to_numpy(float))
        ref = f"{signal}_ref"
        first = next(iter(tables.values()))
        if ref in first:
            series["reference"] = (first["t"].to_numpy(float), first[ref].to_numpy(float))
        if series:
            sec.add(F.lines_figure(f"Measured trajectories: {signal}", series, "time t [s]", signal,
                                   f"{signal} as measured in the told experiments (best, latest and first ones).", colours))


__all__ = ["session_section"]
