"""Linearise an FMU numerically, for plants that come without a CasADi model.

The discrete-time model at the sample time is taken straight from the FMU's own flow map:
the FMU is re-initialised at the operating point with one state or input perturbed (the
initial state is set through start values, i.e. a saved-and-restored state without needing
the optional FMI get/setFMUstate), stepped by Ts with the input held, and the Jacobians come
from central differences. This includes the FMU's integrator, so no separate ZOH is needed.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from calib.errors import ConfigError, SimulationError


def linearise_fmu(
    session,
    start_values: Mapping[str, float],
    state_vars: Sequence[str],
    state_starts: Sequence[str],
    inputs: Sequence[str],
    outputs: Sequence[str],
    x_op: np.ndarray,
    u_op: np.ndarray,
    Ts: float,
    rel_step: float = 1e-5,
    internal_step: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, C, y_op) of x[k+1] = Ad x[k] + Bd u[k], y = y_op + C x around (x_op, u_op).

    ``state_vars`` are the FMU variables that hold the state, ``state_starts`` the start values
    (parameters) that set them at initialisation, in the same order. ``internal_step`` is the
    FMU's fixed internal step, if it has one: Ts must then be a whole multiple of it, since over
    any other Ts the FMU's flow map depends on the phase of its steps and is no linear model.
    A flow map that did not move at all (Ad = I, Bd = 0: an FMU whose step is longer than Ts)
    is refused too, rather than handed to the MPC as a plant that ignores its input.
    """
    if internal_step is not None:
        steps = Ts / internal_step
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise ConfigError(
                f"Ts = {Ts:g} s is not a whole multiple of the FMU's fixed internal step {internal_step:g} s; "
                "the FMU cannot be linearised over it"
            )
    if len(state_vars) != len(state_starts):
        raise ConfigError(f"{len(state_vars)} state variables but {len(state_starts)} start values to set them")
    x_op = np.asarray(x_op, float)
    u_op = np.asarray(u_op, float)
    nx, nu = len(x_op), len(u_op)
    x_refs = session.output_refs(list(state_vars))
    y_refs = session.output_refs(list(outputs))
    u_refs = session.input_refs(list(inputs))

    def start(x: np.ndarray) -> None:
        session.setup({**start_values, **dict(zip(state_starts, map(float, x)))})

    def flow(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        start(x)
        got = session.get_real(x_refs)
        if not np.allclose(got, x, rtol=1e-9, atol=1e-12):
            raise ConfigError(
                f"setting start values {list(state_starts)} does not give states {list(state_vars)} "
                f"(asked {x.tolist()}, got {got.tolist()}); check [model] state_starts"
            )
        return session.exchange(u_refs, u, Ts, x_refs)

    def out(x: np.ndarray) -> np.ndarray:
        start(x)
        return session.get_real(y_refs)

    hx = rel_step * np.maximum(1.0, np.abs(x_op))
    hu = rel_step * np.maximum(1.0, np.abs(u_op))
    Ad = np.empty((nx, nx))
    C = np.empty((len(outputs), nx))
    for i in range(nx):
        e = np.zeros(nx)
        e[i] = hx[i]
        Ad[:, i] = (flow(x_op + e, u_op) - flow(x_op - e, u_op)) / (2 * hx[i])
        C[:, i] = (out(x_op + e) - out(x_op - e)) / (2 * hx[i])
    Bd = np.empty((nx, nu))
    for j in range(nu):
        e = np.zeros(nu)
        e[j] = hu[j]
        Bd[:, j] = (flow(x_op, u_op + e) - flow(x_op, u_op - e)) / (2 * hu[j])
    y_op = out(x_op)
    for name, M in (("Ad", Ad), ("Bd", Bd), ("C", C)):
        if not np.all(np.isfinite(M)):
            raise ConfigError(f"numerical linearisation of the FMU gave a non-finite {name}")
    if nu and np.array_equal(Ad, np.eye(nx)) and not np.any(Bd):
        raise SimulationError(
            f"the FMU's state did not move over Ts = {Ts:g} s (Ad = I, Bd = 0): its internal step is "
            "probably longer than Ts; give it in [model] internal_step so Ts becomes a multiple of it",
            fmu=getattr(getattr(session, "path", None), "name", ""), status="frozen",
        )
    return Ad, Bd, C, y_op
