"""Write measured.csv: the mass-spring-damper at m = 1 kg, c = 0.5 N.s/m, k = 4 N/m, pushed by a
sequence of force steps, position sampled every 10 ms with 2 mm of seeded measurement noise.

It stands for a recorded experiment: the `fit` example (msd_fit.toml) recovers c and k from it.
Run from the repository root: ``python models/MassSpringDamper/record.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calib.plant import FMUPlant

HERE = Path(__file__).resolve().parent
TRUE = {"m": 1.0, "c": 0.5, "k": 4.0}


def record(path: Path = HERE / "measured.csv", step: float = 0.01, T: float = 6.0, seed: int = 0) -> pd.DataFrame:
    t = np.round(np.arange(int(round(T / step)) + 1) * step, 10)
    force = np.select([t < 0.5, t < 2.0, t < 3.5, t < 4.5], [0.0, 2.0, -1.0, 3.0], 0.5)
    with FMUPlant(HERE.parents[1] / "fmus" / "MassSpringDamper.fmu") as plant:
        u, y = plant.input_refs(["F"]), plant.output_refs(["x"])
        plant.setup(TRUE)
        x = [plant.get_real(y)[0]]
        for k in range(len(t) - 1):
            x.append(plant.exchange(u, [force[k]], step, y)[0])
    noise = np.random.default_rng(seed).normal(0.0, 0.002, len(t))
    table = pd.DataFrame({"time": t, "F": force, "x": np.round(np.asarray(x) + noise, 6)})
    table.to_csv(path, index=False)
    return table


if __name__ == "__main__":
    record()
