"""Rerun a finished validation's Meta-GLIS with today's code (and optional setting changes) on the
same plants and experiment seeds, and compare it, paired, with every method the run holds.

    python bench/rerun_meta_glis.py RUN_DIR [--with OTHER_RUN_DIR:LABEL ...] [--set key=value ...]

RUN_DIR is a validation directory (``calib validate -o``, or a benchmark's ``test/``). An
experiment whose point some method of that plant already ran is not simulated again: its logged
outcome is reused. That is exact only where an experiment's value is a function of the point, the
plant and its seed: formula families and closed loops with the timing model (``timing=model``),
not measured timing, which is refused. The run's own Meta-GLIS rows come back unchanged where
today's code asks the same points (the check: ``new experiments 0`` on such a plant). The
settings are the run's, as its manifest records them: a run from before a setting existed gets
that setting's old behaviour unless ``--set`` changes it (``--set transfer_check=true``).

``--with DIR:LABEL`` adds the ``meta-glis`` rows of another validation on the same plants and
seeds under LABEL (e.g. a ``--stages latent`` run as ``meta-glis:latent``), for the table and as
more logged outcomes. Writes ``RUN_DIR/rerun-meta-glis.parquet`` and prints the mean best value
per method and budget, then the rerun against every other method: paired per-plant differences,
95 % bootstrap interval, wins/ties/losses.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

RERUN = "meta-glis (today)"


class Logged:
    """A family whose experiments at logged points return the logged outcome."""

    def __init__(self, family, outcomes):
        self.family, self.outcomes, self.new = family, outcomes, 0

    def __getattr__(self, name):
        return getattr(self.family, name)

    def evaluate(self, x, theta, seed=0):
        key = np.asarray(x, dtype=float).round(10).tobytes()
        if key not in self.outcomes:
            self.new += 1
            self.outcomes[key] = self.family.evaluate(x, theta, seed)
        return self.outcomes[key]


def _outcomes(history: pd.DataFrame, space) -> dict[bytes, object]:
    from calib.optim.base import Outcome

    cols = [f"x.{n}" for n in space.names]
    info_cols = [c for c in history.columns if c.startswith("info.")]
    out = {}
    for r in history.to_dict("records"):
        x = space.clip(np.array([r[c] for c in cols], dtype=float))
        info = {c[5:]: r[c] for c in info_cols if pd.notna(r[c])}
        out[x.round(10).tobytes()] = Outcome(float(r["f"]), bool(r["ok"]), str(r.get("reason") or ""), info,
                                             float(r.get("seconds") or 0.0))
    return out


def rerun_plant(task: dict) -> tuple[int, pd.DataFrame, int]:
    from calib.calibrate import meta_glis
    from calib.dataset.plan import plant_seeds
    from calib.embed import load_embedding
    from calib.history import drive
    from calib.history import frame as history_frame
    from calib.problems import cached_family
    from calib.stored import load_stored
    from calib.validate import ValidationSettings

    man = task["manifest"]
    raw = dict(man["settings"])
    s = ValidationSettings(**{**raw, "methods": tuple(raw["methods"]), "extra_models": tuple(raw["extra_models"])})
    spec = man["problem"]["spec"]
    family = cached_family(spec)
    k = task["plant"]
    theta = np.asarray(task["theta"], dtype=float)
    seed = plant_seeds(s.seed, k)[0]
    logged = Logged(family, _outcomes(task["history"], family.x_space))
    settings = replace(s.calibration(seed), **task["changes"])
    opt = meta_glis(load_embedding(man["inputs"]["model_dir"]), settings,
                    load_stored(man["inputs"]["dataset_dir"], spec), theta)
    result = drive(opt, logged, theta, s.budget, seed=seed)
    rows = history_frame(result, family.x_space.names, RERUN)
    rows.insert(0, "plant", k)
    return k, rows, logged.new


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--with", dest="others", action="append", default=[], metavar="DIR:LABEL")
    ap.add_argument("--set", dest="changes", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--budgets", default="5,10,20,30")
    args = ap.parse_args()

    from calib.compare import format_comparisons, paired

    man = json.loads((args.run_dir / "manifest.json").read_text())
    if man["problem"]["spec"].get("options", {}).get("timing") == "measured":
        raise SystemExit("error: measured timing makes an experiment's value depend on the machine's load; "
                         "logged outcomes cannot stand in for a rerun")
    changes = dict(item.split("=", 1) for item in args.changes)
    changes = {k: _value(v) for k, v in changes.items()}
    parts = sorted((args.run_dir / "parts").glob("plant-*.parquet"))
    history = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
    for spec in args.others:
        folder, label = spec.split(":", 1)
        other = pd.concat([pd.read_parquet(p) for p in sorted(Path(folder).glob("parts/plant-*.parquet"))])
        history = pd.concat([history, other[other["method"] == "meta-glis"].assign(method=label)], ignore_index=True)
    plants = pd.read_parquet(args.run_dir / "plants.parquet").set_index("plant")
    theta_cols = [c for c in plants.columns if c.startswith("theta.")]
    finished = sorted(int(p.stem.split("-")[1]) for p in parts)
    tasks = [{"manifest": man, "plant": k, "theta": plants.loc[k, theta_cols].to_numpy(float).tolist(),
              "history": history[history["plant"] == k], "changes": changes} for k in finished]
    rows, new = [], {}
    with ProcessPoolExecutor(args.workers) as pool:
        for k, frame, n in pool.map(rerun_plant, tasks):
            rows.append(frame)
            new[k] = n
            print(f"plant {k}: new experiments {n}", flush=True)
    rerun = pd.concat(rows, ignore_index=True)
    rerun.to_parquet(args.run_dir / "rerun-meta-glis.parquet")
    everything = pd.concat([history[history["plant"].isin(finished)], rerun], ignore_index=True)
    budgets = [int(b) for b in args.budgets.split(",")]
    best = {b: everything[everything["eval"] < b].groupby(["plant", "method"])["best_so_far"].min().unstack()
            for b in budgets}
    print(f"\n{len(finished)} plants; {sum(new.values())} new experiments; changes {changes or 'none'}")
    print("mean best value (lower is better)")
    print(pd.DataFrame({b: t.mean() for b, t in best.items()}).sort_values(budgets[-1]).round(4).to_string())
    print(f"\n{RERUN} against each method (paired over plants)")
    out = []
    for method in sorted(set(everything["method"]) - {RERUN}):
        for b in budgets:
            both = best[b][[RERUN, method]].dropna()
            out.append(paired(both[RERUN].to_numpy(), both[method].to_numpy(), names=(RERUN, method), budget=b))
    print(format_comparisons(out, with_method=False))


if __name__ == "__main__":
    main()
