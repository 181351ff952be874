"""One report section per run directory: the figures, tables and notes each kind of run yields.

Each builder reads what its run left behind, says what is missing instead of failing, and
hands the numbers to :mod:`calib.report.figdata` and :mod:`calib.report.figures`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from calib.bounds import performance_gap
from calib.errors import CalibError
from calib.report import figdata as D
from calib.report import figures as F
from calib.report.runs import Run

@dataclass
class Table:
    title: str
    columns: list[str]
    rows: list[list[str]]
    caption: str = ""


@dataclass
class GuaranteeView:
    """A guarantee and its growth table, as the template shows it."""

    g: D.Guarantee
    sentence: str
    growth_note: str
    primary: bool


@dataclass
class Section:
    id: str
    title: str
    run: Run
    intro: list[str] = field(default_factory=list)
    guarantees: list[GuaranteeView] = field(default_factory=list)
    blocks: list[Any] = field(default_factory=list)
    """Figures and tables in page order."""
    notes: list[str] = field(default_factory=list)
    """What is missing or could not be drawn."""

    def add(self, block: Any) -> None:
        self.blocks.append(block)

    @property
    def figures(self) -> list[F.Figure]:
        return [b for b in self.blocks if isinstance(b, F.Figure)]


@dataclass
class Context:
    """Shared between sections: colours and the runs of the page."""

    colours: F.Colours = field(default_factory=F.Colours)
    runs: list[Run] = field(default_factory=list)


def fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            return "n/a"
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}"
    return str(value)


def x_variables(run: Run, frame: pd.DataFrame | None = None, prefix: str = "x.") -> list[dict[str, Any]]:
    """The variables of a space from the manifest's problem; from the columns when absent."""
    key = "x_space" if prefix == "x." else "theta_space"
    variables = run.problem.get(key)
    if isinstance(variables, list) and variables and all(isinstance(v, Mapping) and "name" in v for v in variables):
        return [dict(v) for v in variables]
    if frame is None:
        return []
    out = []
    for col in [c for c in frame.columns if c.startswith(prefix)]:
        values = frame[col].to_numpy(dtype=float)
        values = values[np.isfinite(values)]
        lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
        out.append({"name": col[len(prefix):], "lower": lo, "upper": hi if hi > lo else lo + 1.0})
    run.problems.append(f"{run.rel}: manifest has no problem.{key}; axis ranges come from the data")
    return out


def columns_of(variables: Sequence[Mapping[str, Any]], prefix: str = "x.") -> list[str]:
    return [prefix + v["name"] for v in variables]


# --------------------------------------------------------------------------------------------
# dataset
# --------------------------------------------------------------------------------------------


def load_dataset_frame(run: Run) -> pd.DataFrame | None:
    try:
        from calib.dataset import load_dataset  # type: ignore[attr-defined]
    except ImportError:
        load_dataset = None
    try:
        if load_dataset is not None:
            return load_dataset(run.path)
        files = sorted(p for p in run.path.rglob("*.parquet") if not p.name.startswith("."))
        if not files:
            return None
        return pd.concat([pd.read_parquet(p) for p in files], ignore_index=True)
    except (CalibError, OSError, ValueError) as exc:
        run.problems.append(f"{run.rel}: the dataset could not be read: {exc}")
        return None


def _stages(run: Run) -> dict[str, pd.Series]:
    """Each instance's best value after the sweep and after each pass (one entry: no pass ran)."""
    from calib.dataset.read import best_by_pass

    try:
        return best_by_pass(run.path)
    except (CalibError, OSError, ValueError):
        return {}  # load_dataset_frame has said why the dataset cannot be read


def dataset_section(run: Run, ctx: Context, sid: str) -> Section:
    sec = Section(sid, f"Meta-dataset ({run.label})", run)
    frame = load_dataset_frame(run)
    if frame is None or frame.empty:
        sec.notes.append("This dataset run has no rows yet (no Parquet data found): run `calib dataset` to fill it.")
        return sec
    variables = x_variables(run, frame)
    ok = frame["ok"].astype(bool) if "ok" in frame else pd.Series(True, index=frame.index)
    per = frame.groupby("instance").size() if "instance" in frame else pd.Series([len(frame)])
    failed = frame[~ok]
    reasons = D.top_reasons(failed) if "reason" in frame else ""
    planned = (run.manifest.get("plan") or {}).get("n") if isinstance(run.manifest.get("plan"), Mapping) else None
    if isinstance(planned, int) and per.size < planned:
        sec.notes.append(f"The sweep is not finished: {per.size} of {planned} plants are done; "
                         "run the same `calib dataset` command again to resume.")
    sec.intro.append(f"{per.size} instances, {len(frame)} stored points ({fmt(per.median())} per instance median), "
                     f"{int((~ok).sum())} failed evaluations" + (f": {reasons}." if reasons else "."))
    cols = [c for c in columns_of(variables) if c in frame]
    stages = _stages(run)
    if len(stages) > 1:
        from calib.dataset.read import pass_gains

        for kind, g in pass_gains(stages).items():
            sec.intro.append(f"The {kind} pass lowered the best point of {g['lowered']} of {stages[kind].size} instances, "
                             f"their mean best from {fmt(g['mean_before'])} to {fmt(g['mean_after'])}.")
        labels = {"sweep": "after the sweep", "transfer": "after the transfer pass", "refine": "after the refine pass"}
        sec.add(F.ecdf_values_figure("Best value per instance", {labels[k]: v.to_numpy(float) for k, v in stages.items()},
                                     "f* (best stored value)",
                                     f"Distribution of the best stored value over the {frame['instance'].nunique()} "
                                     "instances after each stage that wrote the dataset: a curve to the left of "
                                     "another is the lower optima that stage found.", ctx.colours))
    elif "instance" in frame and "f" in frame:
        best_f = frame[ok].groupby("instance")["f"].min() if ok.any() else frame.groupby("instance")["f"].min()
        sec.add(F.ecdf_values_figure("Best value per instance", {"instance optima": best_f.to_numpy(float)}, "f* (best stored value)",
                                     f"Distribution of the best stored value over the {best_f.size} instances.", ctx.colours))
    if cols:
        groups = {"all stored points": frame.loc[ok, cols].to_numpy(float)}
        if "rank" in frame:
            groups["instance optima (rank 0)"] = frame.loc[ok & (frame["rank"] == 0), cols].to_numpy(float)
        vars_present = [v for v in variables if "x." + v["name"] in frame]
        sec.add(F.histogram_grid("Hyperparameters in the dataset", vars_present, groups, ctx.colours,
                                 "Fraction of points per bin over each variable's range (log bins where the variable is log)."))
    theta_vars = x_variables(run, frame, prefix="theta.") if any(c.startswith("theta.") for c in frame.columns) else []
    tcols = [c for c in columns_of(theta_vars, "theta.") if c in frame]
    if tcols and "instance" in frame:
        thetas = frame.groupby("instance")[tcols].first().to_numpy(float)
        sec.add(F.histogram_grid("Plant parameters theta of the instances", [v for v in theta_vars if "theta." + v["name"] in frame],
                                 {"instances": thetas}, ctx.colours, "The family parameters drawn for the dataset's instances."))
    return sec


# --------------------------------------------------------------------------------------------
# model
# --------------------------------------------------------------------------------------------


def model_section(run: Run, ctx: Context, sid: str) -> Section:
    sec = Section(sid, f"Latent space ({run.label})", run)
    meta = run.json("model.json")
    if not isinstance(meta, dict):
        sec.notes.append("model.json is missing: the model was not trained (or not saved) yet; run `calib train`.")
        return sec
    kind = meta.get("kind", "?")
    names = list(meta.get("names") or [])
    sec.intro.append(f"Embedding kind {kind}, latent dimension {meta.get('latent_dim', '?')}, {len(names)} decision variables.")
    summary = meta.get("summary") if isinstance(meta.get("summary"), Mapping) else {}
    scalars = [[str(k), fmt(v)] for k, v in summary.items() if isinstance(v, (int, float, str)) and not isinstance(v, bool)]
    if scalars:
        sec.add(Table("Training summary", ["quantity", "value"], scalars,
                      f"As the training run recorded it (errors on the {summary.get('evaluated_on', 'held-out')} instances)."))
    start_table(sec, run)
    history = meta.get("history") or {}
    curves = {k: (np.arange(1, len(v) + 1), np.asarray(v, float)) for k, v in history.items()
              if isinstance(v, list) and v and all(isinstance(a, (int, float)) or a is None for a in v)}
    if curves:
        sec.add(F.lines_figure("Training loss", {f"{k} loss": v for k, v in curves.items()}, "epoch", "weighted reconstruction loss",
                               "Loss per epoch on the training and held-out instances.", ctx.colours))
    from calib.embed.view import load_view

    view = load_view(run.path)
    space = meta.get("x_space")
    if view is None or not isinstance(space, list):
        sec.notes.append("This model was trained before calib stored its latent views (latent_view.npz): "
                         "train it again to see the latent-space figures.")
        return sec
    latent_figures(sec, view, space, ctx)
    if "A" in view:
        names = [v["name"] for v in space]
        sec.add(F.heatmap_figure("Normalised columns of the linear decoder A", view["A"],
                                 [f"z{l + 1}" for l in range(view["A"].shape[1])], names,
                                 "Each column of A (box coordinates) scaled to unit length: which "
                                 "hyperparameters each latent coordinate moves."))
    return sec


def start_table(sec: Section, run: Run) -> None:
    """How the model's Meta-GLIS starts (calib.start): the choice and its evidence per budget."""
    from calib.start import CANDIDATES, START_FILE, StartChoice

    raw = run.json(START_FILE)
    if not isinstance(raw, dict):
        settings = run.json("metaglis.json")
        stages = settings.get("stages") if isinstance(settings, dict) else None
        if stages:
            sec.intro.append(f"Meta-GLIS runs stages {stages!r}" + (
                " (no start chosen: the latent search)." if stages == "auto" else "."))
        return
    choice = StartChoice.from_dict(raw)
    sec.intro.append(choice.summary() + ".")
    best = {c: np.asarray(choice.best[c], dtype=float) for c in CANDIDATES}
    rows = []
    for j, budget in enumerate(choice.checkpoints):
        a, b = best[CANDIDATES[0]][:, j], best[CANDIDATES[1]][:, j]
        rows.append([str(budget), str(int((a < b).sum())), str(int((b < a).sum())), fmt(float(np.median(a))),
                     fmt(float(np.median(b)))])
    sec.add(Table("How Meta-GLIS starts", ["budget", f"{CANDIDATES[0]} lower", f"{CANDIDATES[1]} lower",
                                           f"median best, {CANDIDATES[0]}", f"median best, {CANDIDATES[1]}"], rows,
                  f"Both starts on {choice.plants} selection plants drawn for the choice (lower is better); the "
                  f"model keeps the one lower at more (plant, budget) pairs: {choice.stages!r}."))


def latent_figures(sec: Section, view: Mapping[str, np.ndarray], variables: list[dict], ctx: Context) -> None:
    """The stored latent views (calib.embed.view) of a model."""
    names = [v["name"] for v in variables]
    X, fbest, Z = view["X"], view["f"], view["Z"]
    nz = Z.shape[1]
    zc = np.log10(np.maximum(fbest - fbest.min(), 0) + 1) if D.use_log_axis([fbest]) else fbest
    marker = {"size": 5, "color": zc.tolist(), "colorscale": "Viridis", "showscale": True,
              "colorbar": {"title": {"text": "log10 f*" if D.use_log_axis([fbest]) else "f*"}}}
    zn = [f"z{i + 1}" for i in range(nz)]
    if nz >= 2:
        pairs = [(i, j) for i in range(nz) for j in range(i + 1, nz)][:6]
        sec.add(F.scatter_pairs("Training optima in the latent space", pairs, zn, [("encoded optima", Z, marker)],
                                f"The best point of each of {len(Z)} training instances, encoded; colour is its value.",
                                ranges=[(0, 1)] * nz))
    else:
        sec.add(F.scatter_pairs("Training optima in the latent space", [(0, 1)], ["z1", "f*"],
                                [("encoded optima", np.c_[Z[:, 0], fbest], {"size": 5})],
                                f"The best point of each of {len(Z)} training instances, encoded, against its value."))
    lower = np.array([v["lower"] for v in variables], float)
    upper = np.array([v["upper"] for v in variables], float)
    spread = np.std((X - lower) / (upper - lower), axis=0)
    pairs = D.coordinate_pairs(names, spread)
    if pairs:
        logs = [bool(v.get("log")) for v in variables]
        sec.add(F.scatter_pairs(
            "Decoded manifold against the data", pairs, names,
            [("decoded z (Sobol sample)", view["Xd"], {"size": 3, "color": F.PALETTE[3], "opacity": 0.5}),
             ("training optima", X, {"size": 4, "color": F.PALETTE[0]})],
            f"Projections onto the most varied pairs of variables: {len(view['Xd'])} latent points decoded, and the "
            "training optima.", ranges=list(zip(lower.tolist(), upper.tolist())), logs=logs))
    sec.add(F.bar_figure("Reconstruction error per coordinate", names, view["rmse_normalised"], "RMS error / range",
                         f"decode(encode(x)) - x over {len(X)} training optima, as a fraction of each variable's range.", ".1%"))


# --------------------------------------------------------------------------------------------
# calibration
# --------------------------------------------------------------------------------------------


def calibration_section(run: Run, ctx: Context, sid: str) -> Section:
    sec = Section(sid, f"Calibration of one plant ({run.label})", run)
    history = run.parquet("history.parquet")
    result = run.json("result.json")
    theta = run.manifest.get("theta")
    if theta is not None:
        tv = x_variables(run, prefix="theta.")
        names = [v["name"] for v in tv] if len(tv) == len(theta) else [f"theta{i + 1}" for i in range(len(theta))]
        sec.intro.append("Plant: " + ", ".join(f"{n} = {fmt(v)}" for n, v in zip(names, theta)) + ".")
    if history is None or history.empty:
        sec.notes.append("history.parquet is missing: the calibration has not recorded any experiment yet.")
        return sec
    method = str(history["method"].iloc[0]) if "method" in history else "calibration"
    h = history.sort_values("eval")
    best = h["best_so_far"].to_numpy(float) if "best_so_far" in h else np.minimum.accumulate(h["f"].to_numpy(float))
    ok = h["ok"].astype(bool).to_numpy() if "ok" in h else np.ones(len(h), bool)
    sec.add(F.single_convergence_figure(h["eval"].to_numpy(float) + 1, h["f"].to_numpy(float), best, ok, method))
    variables = x_variables(run, h)
    cols = [c for c in columns_of(variables) if c in h]
    if isinstance(result, dict) and result.get("best_x") is not None:
        rows = [[v["name"], fmt(x), v.get("unit", ""), fmt(v["lower"]), fmt(v["upper"])]
                for v, x in zip(variables, result["best_x"])]
        sec.add(Table(f"Calibrated hyperparameters (best f = {fmt(result.get('best_f'))})",
                      ["variable", "value", "unit", "lower", "upper"], rows))
    else:
        sec.notes.append("result.json is missing: the calibration may not have finished.")
    zcols = sorted((c for c in h.columns if c.startswith("z.")), key=lambda c: int(c[2:]) if c[2:].isdigit() else 0)
    if len(zcols) >= 2:
        Z = h[zcols].to_numpy(float)
        pairs = [(i, j) for i in range(len(zcols)) for j in range(i + 1, len(zcols))][:3]
        marker = {"size": 7, "color": (h["eval"].to_numpy(float) + 1).tolist(), "colorscale": "Viridis", "showscale": True,
                  "colorbar": {"title": {"text": "evaluation"}}}
        sec.add(F.scatter_pairs("Latent points tried", pairs, [f"z{i + 1}" for i in range(len(zcols))], [("experiments", Z, marker)],
                                "Each experiment's latent point, coloured by when it was tried.", ranges=[(0, 1)] * len(zcols)))
    if cols:
        sec.add(F.histogram_grid("Hyperparameters tried", [v for v in variables if "x." + v["name"] in h],
                                 {method: h[cols].to_numpy(float)}, ctx.colours, "Decoded hyperparameters of every experiment."))
    return sec


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------


def _stride(evals: np.ndarray, limit: int = 400) -> np.ndarray:
    """Indices keeping every early evaluation and a geometric subset of late ones."""
    n = evals.size
    if n <= limit:
        return np.arange(n)
    return np.unique(np.r_[np.arange(min(100, n)), np.geomspace(100, n, limit - 100).astype(int) - 1])


def _thin(c: D.Convergence, limit: int = 400) -> D.Convergence:
    idx = _stride(c.evals, limit)
    return D.Convergence(c.method, *(getattr(c, f)[idx] for f in ("evals", "n", "mean", "mean_lo", "mean_hi", "median", "q25", "q75")),
                         None if c.minimum is None else c.minimum[idx])


def validation_section(run: Run, ctx: Context, sid: str) -> Section:
    sec = Section(sid, f"Validation on new plants ({run.label})", run)
    s = run.settings
    alpha, delta = float(s.get("alpha", 0.1)), float(s.get("delta", 0.05))
    reference = run.manifest.get("reference") or s.get("reference") or "the reference optimiser"
    plants = run.parquet("plants.parquet")
    history = run.parquet("history.parquet")
    final = run.parquet("final.parquet")
    bounds = run.json("bounds.json")
    n_plants = len(plants) if plants is not None else s.get("plants")
    sec.intro.append(f"{n_plants} validation plants; alpha = {alpha}, delta = {delta}; reference optimiser: {reference}.")
    covers = run.manifest.section("covers")
    if covers:
        sec.intro.append("The bounds cover Meta-GLIS with " + ", ".join(f"{k} = {v}" for k, v in covers.items())
                         + "; calib calibrate says whether a calibration ran these settings.")
    if not isinstance(bounds, dict):
        sec.notes.append("bounds.json is missing: the validation has not been summarised yet (it may still be running), "
                         "so there is no guarantee and no performance-gap figure.")
        bounds = {}
    for name, entry in bounds.items():
        if not isinstance(entry, Mapping) or "psi" not in entry:
            sec.notes.append(f"bounds.json entry {name!r} has no psi values.")
            continue
        psi = np.asarray(entry["psi"], dtype=float)
        g = D.guarantee(name, psi, alpha, delta, entry)
        sentence = D.guarantee_sentence(g, reference)
        if not g.consistent:
            sec.notes.append(f"{name}: bounds.json stores Psi_(k*) = {g.stored_bound} but the gaps give {g.bound}; "
                             "the page shows the value recomputed from the gaps.")
        sec.guarantees.append(GuaranteeView(g, sentence, growth_note(g), primary=g.other == reference))
        if psi.size:
            sec.add(F.ecdf_figure(name, D.ecdf_data(psi, alpha, delta)))
    sec.guarantees.sort(key=lambda v: not v.primary)
    if history is None:
        parts = sorted((run.path / "parts").glob("plant-*.parquet"))
        if parts:
            try:
                history = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
            except (OSError, ValueError, pa.ArrowException) as exc:  # a corrupt or half-written file
                run.problems.append(f"{run.rel}/parts could not be read: {type(exc).__name__}: {str(exc)[:200]}")
            else:
                sec.notes.append(f"The validation is not summarised yet: {len(parts)} of {n_plants} plants have finished; "
                                 "the figures below show those plants.")
    if history is None or history.empty:
        sec.notes.append("history.parquet is missing: no convergence curves, results table or hyperparameter figures.")
        return sec
    methods = list(pd.unique(history["method"].astype(str)))
    lengths = {m: int(history.loc[history["method"] == m, "eval"].max()) + 1 for m in methods}
    # The horizon is the latent budget; runs far longer (the reference, searches standing in for
    # the best the latent space allows) are drawn flat at their final value.
    short = int(s.get("budget") or np.median(list(lengths.values())))
    curves, flat = [], []
    for m in methods:
        c = D.convergence(history[history["method"] == m], m)
        if lengths[m] > 3 * short:
            # A reference run 40 times longer would squash every other curve into the left edge.
            flat.append((m, lengths[m], c))
            k = min(short, c.evals.size)
            c = D.Convergence(f"{m} (final after {lengths[m]})", c.evals[:k], np.full(k, c.n[-1]),
                              *(np.full(k, getattr(c, f)[-1]) for f in ("mean", "mean_lo", "mean_hi", "median", "q25", "q75", "minimum")))
        curves.append(_thin(c))
    for fig in F.convergence_figures(curves, ctx.colours):
        if flat:
            fig.caption += " " + "; ".join(f"{m} ran {n} evaluations" for m, n, _ in flat) + ": drawn flat at the final value."
        sec.add(fig)
    budgets = s.get("budgets") or sorted({b for b in (s.get("budget"), s.get("glis_budget")) if b and b <= 3 * short}
                                         | set(D.default_budgets(short)))
    budgets, rows = D.results_table(history, final, budgets)
    columns = (["method", "plants"] + [f"mean / median at {b}" for b in budgets]
               + ["final mean / median", "evaluations", "failures", "time per plant [s]"])
    table_rows = []
    for r in rows:
        cells = [r["method"], str(r["plants"])]
        cells += [f"{fmt(r['at'][b][0])} / {fmt(r['at'][b][1])}" if b in r["at"] and math.isfinite(r["at"][b][0]) else "n/a"
                  for b in budgets]
        cells += [f"{fmt(r['final'][0])} / {fmt(r['final'][1])} (after {r['evals_per_plant']})",
                  str(r["evals"]), f"{r['failures']}" + (f" ({r['reasons']})" if r["reasons"] else ""),
                  fmt(r.get("seconds_mean"))]
        table_rows.append(cells)
    sec.add(Table("Results per method", columns, table_rows,
                  "Best value found after each budget (mean / median over plants; a method stopped before a budget keeps "
                  "its last value out of that column). Failed experiments count with their penalised value."))
    gaps = gap_table(history, reference, budgets)
    if gaps is not None:
        sec.add(gaps)
    from calib.compare import all_against_best_baseline

    # A reference run far longer than the methods stands in for the optimum and is no baseline;
    # one of the methods' own budget (the demo's GLIS in x) is compared like any other method.
    from calib.validate import reference_is_baseline

    peer = reference_is_baseline(history, {**s, "reference": reference}, short)
    runs = history if peer else history[history["method"] != reference]
    pairs = all_against_best_baseline(runs, budgets, methods=[m for m in methods if m != reference])
    for block in comparison_blocks(pairs, ctx.colours):
        sec.add(block)
    variables = x_variables(run, history)
    present = [v for v in variables if "x." + v["name"] in history]
    cols = ["x." + v["name"] for v in present]
    if cols:
        sampled = {m: history.loc[history["method"] == m, cols].to_numpy(float) for m in methods}
        sec.add(F.histogram_grid("Hyperparameters tried, per method", present, sampled, ctx.colours,
                                 "Every experiment of every plant: fraction of points per bin, each variable on its own scale."))
        opt = D.optima(history)
        best = {m: opt.loc[opt["method"] == m, cols].to_numpy(float) for m in methods}
        sec.add(F.histogram_grid("Calibrated hyperparameters (optima), per method", present, best, ctx.colours,
                                 "The best point each method found on each plant."))
    if plants is not None and not plants.empty:
        theta_vars = [v for v in x_variables(run, plants, prefix="theta.") if "theta." + v["name"] in plants]
        if theta_vars:
            sec.add(F.histogram_grid("Validation plants", theta_vars,
                                     {"validation plants": plants[["theta." + v["name"] for v in theta_vars]].to_numpy(float)},
                                     ctx.colours, "The family parameters theta of the new plants, drawn with a seed the "
                                     "training sweep never used."))
    traj = run.parquet("trajectories.parquet")
    if traj is not None and not traj.empty:
        for m in pd.unique(traj["method"].astype(str)):
            bands = D.trajectory_bands(traj[traj["method"] == m])
            sec.add(F.trajectory_figure(m, bands, ctx.colours(m)))
    return sec


def gap_table(history: pd.DataFrame, reference: str, budgets: Sequence[int]) -> Table | None:
    """Median and 90th percentile of Psi against the reference's final value, per method and budget."""
    ref = history[history["method"] == reference]
    if ref.empty:
        return None
    _, R = D.best_so_far_matrix(ref)
    ref_plants = np.array(sorted(ref["plant"].unique()))
    ref_best = pd.Series(np.nanmin(R, axis=1), index=ref_plants)
    rows = []
    for method, h in history.groupby("method", sort=False):
        if method == reference:
            continue
        _, M = D.best_so_far_matrix(h)
        plants = np.array(sorted(h["plant"].unique()))
        cells = [str(method)]
        for b in budgets:
            if b > M.shape[1]:
                cells.append("n/a")
                continue
            at = pd.Series(M[:, b - 1], index=plants)
            common = at.index.intersection(ref_best.index)
            pair = pd.DataFrame({"a": at.loc[common], "r": ref_best.loc[common]}).dropna()
            if pair.empty:
                cells.append("n/a")
                continue
            psi = performance_gap(pair["a"].to_numpy(), pair["r"].to_numpy())
            cells.append(f"{D.percent(float(np.median(psi)))} / {D.percent(float(np.quantile(psi, 0.9)))}")
        rows.append(cells)
    if not rows:
        return None
    return Table(f"Performance gap Psi against {reference} (its final value) by budget",
                 ["method"] + [f"median / 90th pct at {b}" for b in budgets], rows,
                 "Psi = (f_method - f_reference) / |f_reference| per plant; negative means better than the reference.")


def comparison_blocks(rows: Sequence[Any], colours: F.Colours) -> list[Any]:
    """The paired comparisons (:class:`calib.compare.PairedComparison`) as a table and a figure of
    their intervals."""
    if not rows:
        return []
    table = Table(
        "Paired comparison: each method against the best other method",
        ["method", "budget", "against", "plants", "mean difference", "median difference", "95 % interval of the mean",
         "wins / ties / losses", "verdict"],
        [[r.method, str(r.budget), r.baseline, str(r.plants), fmt(r.mean_difference), fmt(r.median_difference),
          f"[{fmt(r.low)}, {fmt(r.high)}]", f"{r.wins} / {r.ties} / {r.losses}", r.verdict] for r in rows],
        "Per plant, the method's best value minus that of the other method with the lowest mean at that budget "
        "(a reference run far longer than the methods stands in for the optimum and is never the other; lower is "
        "better). The interval is a percentile bootstrap of the mean "
        "over plants; a method is better or worse only where it excludes 0, else undecided, whatever the win count.")
    return [table, F.interval_figure(rows, colours)]


def unbounded_group(sec: Section) -> dict[str, Any]:
    """The comparisons of one validation that have no bound, summarised together."""
    views = [v for v in sec.guarantees if v.g.bound is None]
    g = views[0].g
    smallest = next((r for r in g.growth if r.smallest), None)
    need = smallest.m if smallest else None
    rows = []
    for v in views:
        projected = next((r.projected for r in v.g.growth if r.smallest), None)
        rows.append([v.g.comparison, str(v.g.m), D.percent(v.g.empirical_quantile), D.percent(projected)])
    sentence = (f"No guarantee from {sec.run.label} yet: with alpha = {g.alpha} and delta = {g.delta}, k* = {g.k_star} "
                f"exceeds its m = {g.m} plants; the bound needs at least m = {need} validation plants.")
    if need:
        sentence += (f" For it, run the same validation on {need} plants: {validate_command(sec.run, need)} "
                     "(or a larger --alpha or --delta: fewer plants); --no-bound compares the methods on fewer "
                     "plants without a bound" + (", as this run did." if g.m < need else "."))
    return {"sentence": sentence, "need": need, "growth": g.growth, "alpha": g.alpha,
            "columns": ["comparison", "m", f"empirical {1 - g.alpha:.0%} quantile of Psi",
                        f"Psi_(k*) at m = {need} if new gaps look like these"], "rows": rows}


def validate_command(run: Run, plants: int) -> str:
    """The ``calib validate`` command that repeats ``run``'s validation on ``plants`` plants, with
    the options whose values differ from the defaults, into a new directory beside it."""
    import shlex
    from dataclasses import fields

    from calib.validate import ValidationSettings

    s = run.settings
    defaults = {f.name: f.default for f in fields(ValidationSettings)}
    model = run.manifest.inputs.get("model_dir") or "MODEL_DIR"
    words = ["calib", "validate", str(model), "-o", f"{run.path}-m{plants}", "-m", str(plants)]
    options = {"seed": "--seed", "alpha": "--alpha", "delta": "--delta", "reference": "--reference",
               "reference_budget": "--reference-budget"}
    for key, flag in options.items():
        if key in s and s[key] != defaults[key]:
            words += [flag, f"{s[key]:g}" if isinstance(s[key], float) else str(s[key])]
    if "methods" in s and tuple(s["methods"]) != defaults["methods"]:
        for m in s["methods"]:
            words += ["--method", str(m)]
    for entry in s.get("extra_models") or ():
        words += ["--extra-model", str(entry)]
    return shlex.join(words)


def growth_note(g: D.Guarantee) -> str:
    if g.bound is None:
        need = next((r.m for r in g.growth if r.exists), None)
        return f"A bound needs at least m = {need} plants at this alpha and delta." if need else ""
    return (f"With more plants eps_m shrinks like 1/sqrt(m), so k*/m falls towards 1 - alpha = {1 - g.alpha:.0%} and "
            f"Psi_(k*) towards the (1 - alpha) quantile of Psi (empirically {D.percent(g.empirical_quantile)} here).")


# --------------------------------------------------------------------------------------------
# everything else
# --------------------------------------------------------------------------------------------


def generic_section(run: Run, ctx: Context, sid: str) -> Section:
    title = {"demo": "Demo run", "benchmark": "Benchmark run", "simulation": "Simulation run"}.get(run.kind, "Run")
    sec = Section(sid, f"{title} ({run.label})", run)
    results = run.json("results.json")
    if isinstance(results, Mapping) and isinstance(results.get("methods"), Mapping):
        table = results_json_table(results)
        if table is not None:
            sec.add(table)
        if isinstance(results.get("comparisons"), list):
            from calib.compare import from_dict

            for block in comparison_blocks([from_dict(c) for c in results["comparisons"]], ctx.colours):
                sec.add(block)
    traj = run.parquet("trajectories.parquet")
    if traj is not None and not traj.empty and "plant" in traj:
        for m in pd.unique(traj["method"].astype(str)) if "method" in traj else ["run"]:
            sub = traj[traj["method"] == m] if "method" in traj else traj
            sec.add(F.trajectory_figure(m, D.trajectory_bands(sub), ctx.colours(m)))
    return sec


def results_json_table(results: Mapping[str, Any]) -> Table | None:
    """A benchmark's results.json (methods -> {column: value}) as a table, methods as rows."""
    methods = {str(k): v for k, v in results["methods"].items() if isinstance(v, Mapping)}
    if not methods:
        return None

    def order(c: str) -> tuple:
        name, _, budget = c.partition("@")
        return (name, int(budget) if budget.isdigit() else 0)

    cols = sorted({c for r in methods.values() for c in r}, key=order)
    rows = [[name] + [D.percent(r[c]) if c.startswith("median_rel") and isinstance(r.get(c), (int, float)) else fmt(r.get(c))
                      for c in cols] for name, r in methods.items()]
    ref = results.get("reference")
    caption = f"Relative errors are against {ref}" + (f" (mean best {fmt(results.get('reference_mean_best'))})." if ref else ".")
    return Table("Benchmark results", ["method"] + cols, rows, caption)


def simulation_section(run: Run, ctx: Context, sid: str) -> Section:
    sec = Section(sid, f"Closed-loop experiment ({run.label})", run)
    traj = run.parquet("trajectories.parquet")
    if traj is None and run.file("trajectories.csv") is not None:
        try:
            traj = pd.read_csv(run.path / "trajectories.csv")
        except (OSError, ValueError) as exc:
            run.problems.append(f"{run.rel}/trajectories.csv could not be read: {exc}")
    cost = run.json("cost.json")
    s = run.settings
    if isinstance(cost, Mapping) and "J" in cost:
        stop = cost.get("stop_reason") or ""
        sec.intro.append(f"J = {fmt(cost['J'])}" + (f"; stopped: {stop} {cost.get('stop_detail', '')}" if stop else "; ran to the end."))
        keys = [k for k, v in cost.items() if isinstance(v, (int, float, str)) and k != "J"]
        sec.add(Table("Cost breakdown", ["term", "value"], [["J", fmt(cost["J"])]] + [[k, fmt(cost[k])] for k in keys]))
    for what in ("x", "theta"):
        values = s.get(what)
        if isinstance(values, Mapping) and values:
            title = "Hyperparameters x" if what == "x" else "Plant parameters theta"
            sec.add(Table(title, ["name", "value"], [[str(k), fmt(v)] for k, v in values.items()]))
    if traj is None or traj.empty or "t" not in traj:
        sec.notes.append("No trajectories were found (trajectories.parquet or trajectories.csv).")
        return sec
    if "plant" not in traj:
        traj = traj.assign(plant=0)
    sec.add(F.trajectory_figure("outputs with their references, and inputs", D.trajectory_bands(traj), F.PALETTE[0], single=traj["plant"].nunique() == 1))
    return sec


BUILDERS = {
    "dataset": dataset_section,
    "model": model_section,
    "calibration": calibration_section,
    "validation": validation_section,
    "simulation": simulation_section,
}
