"""A plant integrated as the authors' code integrated theirs: scipy's ``vode`` (BDF) asked for the
state every millisecond, the input changed between the calls with ``set_f_params``.

That integrator does not hold an input to the millisecond. ``ode.integrate(t)`` lets vode step
past ``t`` and interpolate back, so a new input acts only from vode's next internal step, which on
a smooth plant is several milliseconds long. On the cart-pole at theta_o, after the input rises by
1.49 N at 43 ms, its velocity at 86 ms is 0.0108 m/s below the exact solution's: the step arrived
about 11 ms late. Their closed loop ran with that lag, so reproducing their outcomes needs it
(``profile=authors`` of the cart-pole); calib's FMUs integrate with a fixed RK4 step and apply
each input at once. The equations are the FMU's own: the CasADi model built from the same
Modelica source and shipped beside it.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np

from calib.errors import SimulationError

SUBSTEP = 1e-3
"""Interval at which the authors' loop asked for the state and changed the input, s."""


def _binary(symbol: str) -> Callable[[str, str], str]:
    return lambda a, b: f"({a} {symbol} {b})"


def _call(name: str) -> Callable[..., str]:
    return lambda *args: f"{name}({', '.join(args)})"


def _operations() -> dict[int, Callable[..., str]]:
    import casadi as ca

    table = {
        "OP_ADD": _binary("+"), "OP_SUB": _binary("-"), "OP_MUL": _binary("*"), "OP_DIV": _binary("/"),
        "OP_POW": _binary("**"), "OP_CONSTPOW": _binary("**"), "OP_NEG": lambda a: f"(-{a})",
        "OP_SQ": lambda a: f"({a} * {a})", "OP_TWICE": lambda a: f"(2.0 * {a})", "OP_INV": lambda a: f"(1.0 / {a})",
        "OP_SQRT": _call("sqrt"), "OP_SIN": _call("sin"), "OP_COS": _call("cos"), "OP_TAN": _call("tan"),
        "OP_ASIN": _call("asin"), "OP_ACOS": _call("acos"), "OP_ATAN": _call("atan"), "OP_ATAN2": _call("atan2"),
        "OP_EXP": _call("exp"), "OP_LOG": _call("log"), "OP_FABS": _call("fabs"), "OP_SINH": _call("sinh"),
        "OP_COSH": _call("cosh"), "OP_TANH": _call("tanh"), "OP_FMIN": _call("_fmin"), "OP_FMAX": _call("_fmax"),
        "OP_SIGN": _call("_sign"), "OP_FLOOR": _call("floor"), "OP_CEIL": _call("ceil"),
        "OP_ASSIGN": lambda a: a,
        # Comparisons and logic are 0.0 or 1.0 in CasADi, as here.
        "OP_LT": lambda a, b: f"float({a} < {b})", "OP_LE": lambda a, b: f"float({a} <= {b})",
        "OP_EQ": lambda a, b: f"float({a} == {b})", "OP_NE": lambda a, b: f"float({a} != {b})",
        "OP_NOT": lambda a: f"float(not {a})", "OP_AND": lambda a, b: f"float(bool({a}) and bool({b}))",
        "OP_OR": lambda a, b: f"float(bool({a}) or bool({b}))",
        "OP_IF_ELSE_ZERO": lambda c, x: f"({x} if {c} else 0.0)",
    }
    return {getattr(ca, name): emit for name, emit in table.items() if hasattr(ca, name)}


def python_function(fn: Any) -> Callable[..., list[float]] | None:
    """``fn`` (a CasADi function of dense vectors) as plain Python on float sequences, or None
    when it uses an operation this translation does not know.

    vode calls the right-hand side tens of thousands of times per experiment; through CasADi's
    numpy conversions a call costs about 90 us, the straight-line Python of its instructions a few.
    """
    import casadi as ca

    f = fn if fn.is_a("SXFunction") else fn.expand()
    ops = _operations()
    lines = [f"    out{k} = [0.0] * {f.nnz_out(k)}" for k in range(f.n_out())]
    for k in range(f.n_instructions()):
        op, out, arg = f.instruction_id(k), f.instruction_output(k), f.instruction_input(k)
        if op == ca.OP_CONST:
            lines.append(f"    w{out[0]} = {float(f.instruction_constant(k))!r}")
        elif op == ca.OP_INPUT:
            lines.append(f"    w{out[0]} = in{arg[0]}[{arg[1]}]")
        elif op == ca.OP_OUTPUT:
            lines.append(f"    out{out[0]}[{out[1]}] = w{arg[0]}")
        elif op in ops:
            lines.append(f"    w{out[0]} = {ops[op](*(f'w{a}' for a in arg))}")
        else:
            return None
    args = ", ".join(f"in{k}" for k in range(f.n_in()))
    outs = ", ".join(f"out{k}" for k in range(f.n_out()))
    source = f"def generated({args}):\n" + "\n".join(lines) + f"\n    return ({outs},)\n"
    namespace: dict[str, Any] = {name: getattr(math, name) for name in (
        "sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "exp", "log", "fabs", "sinh", "cosh", "tanh",
        "floor", "ceil")}
    namespace["_sign"] = lambda v: math.copysign(1.0, v) if v else 0.0
    # C's fmin/fmax: a NaN argument loses.
    namespace["_fmin"] = lambda a, b: b if a != a else a if b != b else min(a, b)
    namespace["_fmax"] = lambda a, b: b if a != a else a if b != b else max(a, b)
    exec(compile(source, f"<{f.name()} as Python>", "exec"), namespace)  # noqa: S102 - our own code
    return namespace["generated"]


class VodePlant:
    """The loop's plant (:class:`calib.loop.Plant`) on an explicit ODE model, integrated by
    scipy's vode (BDF, its default tolerances) with the state asked for every ``substep``
    seconds, as the authors' pendulum_MPC_sim.py did."""

    def __init__(self, model: Any, outputs: Sequence[str], substep: float = SUBSTEP):
        """``model``: a :class:`calib.toolchain.casadi_model.CasadiModel`; ``outputs``: the states
        returned by :meth:`reset` and :meth:`step`."""
        self.model = model
        missing = [name for name in outputs if name not in model.states]
        if missing:
            raise SimulationError(f"{model.name} has no state {missing[0]!r} (states: {', '.join(model.states)})")
        self._y = [model.states.index(name) for name in outputs]
        self.substep = float(substep)
        fast = python_function(model.ode)
        if fast is None:
            ode = model.ode
            self._rhs = lambda t, x, u, p: np.asarray(ode(x, u, p), dtype=float).ravel()
        else:
            self._rhs = lambda t, x, u, p: fast(x, u, p)[0]
        self.configure(model.parameter_defaults)

    def configure(self, parameters: Sequence[float]) -> None:
        """The full parameter vector of the next run (its initial state included), applied by :meth:`reset`."""
        self.p = [float(v) for v in parameters]
        self._x0 = np.asarray(self.model.init(self.p), dtype=float).ravel()
        self._solver = None
        self._t = 0.0

    def reset(self) -> np.ndarray:
        self._t = 0.0
        self._start(self._x0.copy(), [0.0] * len(self.model.inputs))
        return self._x0[self._y].copy()

    def _start(self, state: np.ndarray, u: list[float]) -> None:
        """A fresh vode at ``state`` and the current time."""
        from scipy.integrate import ode

        self._solver = ode(self._rhs).set_integrator("vode", method="bdf")
        self._solver.set_initial_value(state, self._t)
        self._solver.set_f_params(u, self.p)

    def step(self, u: np.ndarray, dt: float) -> np.ndarray:
        u = [float(v) for v in np.ravel(u)]
        for _ in range(max(1, int(round(dt / self.substep)))):
            before = self._solver.y.copy()
            self._solver.set_f_params(u, self.p)
            self._solver.integrate(self._t + self.substep)
            if not self._solver.successful():
                # vode's error test can fail down to its smallest step just after an input jump
                # (scipy 1.15 on the cart-pole's warm start at 14.79 s; 1.17 and their 1.11 do not):
                # start it again from the last good state, as a fresh integration would.
                self._restart(before, u)
            self._t += self.substep
        y = self._solver.y
        if not np.all(np.isfinite(y)):
            raise SimulationError(f"vode failed on {self.model.name} at t = {self._t:.3f} s (non-finite state)")
        return y[self._y].copy()

    def _restart(self, state: np.ndarray, u: list[float]) -> None:
        import warnings

        self._start(state, u)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the failure is handled here; vode's warning says nothing more
            self._solver.integrate(self._t + self.substep)
        if not self._solver.successful():
            raise SimulationError(f"vode failed on {self.model.name} at t = {self._t:.3f} s")
