"""TOML families over the hand-written FMUs, for the tests of tests/fmus (one text, small edits)."""

from __future__ import annotations

from pathlib import Path

OSCILLATOR = """\
name = "oscillator"

[plant]
fmu = "{fmu}"
inputs = ["u"]
outputs = ["y", "s"]
initial_state = {{ x0 = 0.0, v0 = 0.0 }}

[plant.theta]
k = {{ lower = 2.0, upper = 6.0 }}

[model]
states = ["x", "v"]
state_starts = ["x0", "v0"]

[controller]
u_max = [20.0]

[experiment]
T_exp = 1.0
perf_weights = [1.0, 0.0]

[reference]
y = [[0, 0], [0.2, 1.0]]

[x]
N_p = {{ lower = 5, upper = 40, default = 20 }}
Q_du = {{ default = 1e-4 }}
q_y_s = {{ default = 1e-6 }}
"""

ARRAYS = """\
name = "arrays"

[plant]
fmu = "{fmu}"
inputs = ["u[1]", "u[2]"]
outputs = ["y[1]", "y[3]"]
initial_state = {{ "x0[1]" = 0.0, "x0[2]" = 0.0 }}

[plant.theta]
"g[2]" = {{ lower = 1.0, upper = 3.0 }}

[model]
states = ["x[1]", "x[2]"]
state_starts = ["x0[1]", "x0[2]"]

[controller]
u_max = [5.0, 5.0]

[experiment]
T_exp = 1.0

[reference]
"y[1]" = [[0, 0], [0.1, 0.5]]
"y[3]" = [[0, 0], [0.1, 2.0]]
"""

TIMING = {"c0": 5e-5, "c_it": 3e-8}
"""A fixed timing model, so J does not depend on this machine."""
TIMING_OPTIONS = ["c0=5e-5", "c_it=3e-8"]


def write(folder: Path, fmu: Path, text: str = OSCILLATOR, edits: tuple[tuple[str, str], ...] = (),
          name: str = "family.toml") -> Path:
    """The family text for ``fmu`` in ``folder``, with each (old, new) of ``edits`` applied once."""
    body = text.format(fmu=fmu)
    for old, new in edits:
        assert old in body, old
        body = body.replace(old, new, 1)
    path = folder / name
    path.write_text(body)
    return path
