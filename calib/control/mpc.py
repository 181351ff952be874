"""Linear MPC as a sparse QP: formulated once with CasADi, solved per step with OSQP.

The QP of one structure (N_p, N_u) is formulated symbolically with CasADi: decision vector
z = [x_0 .. x_Np, u_0 .. u_{Nu-1}, eps_1 .. eps_Np] (states, free inputs, slacks of the soft
output bounds). CasADi gives the Hessian, the constraint Jacobian and the maps from the per-step
data (initial state, last applied input, reference preview) to the gradient and bounds; their
sparsity is fixed by the structure, so an experiment only evaluates them once (model, weights,
Ts) and every step only rewrites the vectors q, l, u of one OSQP workspace.

    min  sum_{j=1}^{Np} (y_j - r_j)' Q_y (y_j - r_j) + Q_du sum_{j=0}^{Nu-1} (u_j - u_{j-1})^2
         + w_eps sum_j eps_j^2
    s.t. x_0 = x_hat, x_{j+1} = Ad x_j + Bd u_min(j, Nu-1)   (inputs held after N_u)
         |u_j| <= u_max, |u_j - u_{j-1}| <= du_max (u_{-1} = last applied input)
         -y_max - eps_j <= y_j <= y_max + eps_j               (soft, for outputs with a bound)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.sparse as sp

from calib.errors import ConfigError


OSQP_INFTY = 1e30
"""OSQP's infinity: bounds beyond it are clipped (infinite bounds never converge in 1.x updates)."""


@dataclass(frozen=True)
class OSQPOptions:
    """OSQP settings that make iteration counts deterministic and small for this MPC.

    OSQP 1.x defaults (adaptive-rho interval 50, termination checked every 25 iterations and a
    duality-gap test) give ~179 iterations per solve on the cart-pole; these give a median of
    10 (mean 11.5) at N_p = 60, Ts = 20 ms with the shifted warm start (see ``bench/episode.py``).
    """

    rho: float = 0.1
    """Initial ADMM step size."""
    sigma: float = 1e-6
    """Regularisation of the primal (keeps the KKT system quasi-definite)."""
    alpha: float = 1.4
    """ADMM over-relaxation. OSQP's default 1.6 needs a mean of 16.4 iterations per step at the
    good configuration, 1.4 needs 11.5 (1.2 and 1.0 need fewer still but stall on some
    random configurations)."""
    adaptive_rho: bool = True
    """Adapt rho during the solve; with a fixed interval this stays deterministic."""
    adaptive_rho_interval: int = 25
    """Iterations between rho updates (fixed: OSQP 0.6 chose it from measured time)."""
    adaptive_rho_tolerance: float = 5.0
    """Only refactorise when rho changes by more than this factor."""
    check_termination: int = 5
    """Check the termination criteria every this many iterations. A check costs about as much
    as an iteration (~12 us at N_p = 60), so checking every 5th is cheaper than every one even
    though up to 4 iterations are wasted."""
    check_dualgap: bool = False
    """OSQP 1.x duality-gap test; off, as in 0.6, since the residual tests suffice for MPC."""
    scaling: int = 10
    """Ruiz equilibration iterations."""
    polishing: bool = False
    """Solution polishing (an extra factorisation per solve; not worth it here)."""
    warm_start: str = "shift"
    """Warm start of each solve: 'shift' (previous solution shifted by one step), 'previous'
    (OSQP's own: the unshifted previous solution) or 'none'."""

    def __post_init__(self) -> None:
        if self.warm_start not in ("shift", "previous", "none"):
            raise ConfigError(f"warm_start must be 'shift', 'previous' or 'none', got {self.warm_start!r}")
        if self.check_termination < 1 or self.adaptive_rho_interval < 1:
            raise ConfigError("check_termination and adaptive_rho_interval must be >= 1")

    def osqp_settings(self) -> dict[str, Any]:
        return {
            "rho": self.rho,
            "sigma": self.sigma,
            "alpha": self.alpha,
            "adaptive_rho": int(self.adaptive_rho),
            "adaptive_rho_interval": int(self.adaptive_rho_interval),
            "adaptive_rho_tolerance": self.adaptive_rho_tolerance,
            "check_termination": int(self.check_termination),
            "check_dualgap": int(self.check_dualgap),
            "scaling": int(self.scaling),
            "polishing": int(self.polishing),
            "warm_starting": int(self.warm_start != "none"),
            "verbose": False,
        }


@dataclass(frozen=True)
class MPCSettings:
    """Tuning and constraints of the linear MPC (all in plant units, deviation variables)."""

    N_p: int
    """Prediction horizon, in samples."""
    N_u: int
    """Control horizon, in samples (1 <= N_u <= N_p); inputs after it are held."""
    Ts: float
    """Sample time, s."""
    q_y: tuple[float, ...]
    """Diagonal of the output weight Q_y (also the terminal weight)."""
    q_du: float
    """Weight of the input increments."""
    eps_abs: float = 1e-3
    """OSQP absolute tolerance."""
    eps_rel: float = 1e-3
    """OSQP relative tolerance."""
    u_max: tuple[float, ...] = (10.0,)
    """Hard bound |u_i| <= u_max_i, per input."""
    du_rate: tuple[float, ...] = (100.0,)
    """Hard rate bound per input in units per second: |du| <= du_rate Ts per step."""
    y_max: tuple[float, ...] = (1.0, math.inf)
    """Soft bound |y_i| <= y_max_i per output (inf: no bound)."""
    slack_weight: float = 1e3
    """Quadratic weight of the soft-bound slacks."""
    max_iter: int = 4000
    """OSQP iteration cap (the loop lowers it to the count that would exceed 2 Ts)."""
    accept_inaccurate: bool = True
    """Count OSQP's 'solved inaccurate' (the iteration cap reached with only the 10x looser
    tolerances met) as solved. The authors' code stopped the experiment on any status but
    'solved'."""
    formulation: str = "calib"
    """'calib' (the QP of this module's docstring) or 'pympc' (the QP of the authors' pyMPC,
    :func:`build_qp_pympc`). Both have the same optimum up to the bug noted there, but OSQP
    stopped after a few tens of iterations lands on different points of the two."""
    osqp: OSQPOptions = field(default_factory=OSQPOptions)
    """Solver settings."""

    def __post_init__(self) -> None:
        if not (isinstance(self.N_p, (int, np.integer)) and self.N_p >= 1):
            raise ConfigError(f"N_p must be a positive integer, got {self.N_p!r}")
        if not (isinstance(self.N_u, (int, np.integer)) and 1 <= self.N_u <= self.N_p):
            raise ConfigError(f"N_u must be an integer in [1, N_p={self.N_p}], got {self.N_u!r}")
        if not self.Ts > 0:
            raise ConfigError(f"Ts must be positive, got {self.Ts!r}")
        for name in ("eps_abs", "eps_rel"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.formulation not in ("calib", "pympc"):
            raise ConfigError(f"formulation must be 'calib' or 'pympc', got {self.formulation!r}")
        if self.max_iter < 1:
            raise ConfigError(f"max_iter must be >= 1, got {self.max_iter!r}")
        for name in ("q_y", "u_max", "du_rate", "y_max"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        if len(self.y_max) != len(self.q_y):
            raise ConfigError(f"y_max has {len(self.y_max)} entries but q_y has {len(self.q_y)}")
        if len(self.du_rate) != len(self.u_max):
            raise ConfigError(f"du_rate has {len(self.du_rate)} entries but u_max has {len(self.u_max)}")
        object.__setattr__(self, "N_p", int(self.N_p))
        object.__setattr__(self, "N_u", int(self.N_u))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class QPStructure:
    """Symbolic QP of one structure (N_p, N_u, nx, nu, ny, soft outputs), built once per process."""

    N_p: int
    N_u: int
    nx: int
    nu: int
    soft: tuple[int, ...]
    n: int
    m: int
    matrices: Any
    """CasADi function p_exp -> (P upper triangle, A, Gq, lbg, ubg)."""
    G_bounds: sp.csr_matrix
    """Constant map of the per-step data to both bounds (l = lbg + G d, u = ubg + G d)."""
    z_shift: np.ndarray
    """Index map that shifts a primal solution by one step."""
    y_shift: np.ndarray
    """Index map that shifts a dual solution by one step."""
    u_index: np.ndarray
    """Positions of u_0 in z."""
    nd: int
    """Length of the per-step data vector d = [x_hat, u_prev, r_1 .. r_Np]."""


def _dm_to_csc(dm) -> sp.csc_matrix:
    """CasADi sparse matrix to scipy, keeping structural zeros (the sparsity must stay fixed)."""
    nrow, ncol = dm.shape
    colind, row = dm.sparsity().get_ccs()
    return sp.csc_matrix((np.array(dm.nonzeros(), dtype=float), np.array(row), np.array(colind)), shape=(nrow, ncol))


@lru_cache(maxsize=32)
def qp_structure(N_p: int, N_u: int, nx: int, nu: int, C_key: tuple, soft: tuple[int, ...]) -> QPStructure:
    """Formulate the MPC QP symbolically for one structure and cache it for the process."""
    import casadi as ca

    C = np.array(C_key, dtype=float).reshape(-1, nx)
    ny = C.shape[0]
    ns = len(soft)
    Ad = ca.SX.sym("Ad", nx, nx)
    Bd = ca.SX.sym("Bd", nx, nu)
    qy = ca.SX.sym("qy", ny)
    qdu = ca.SX.sym("qdu")
    wslack = ca.SX.sym("wslack")
    umax = ca.SX.sym("umax", nu)
    dumax = ca.SX.sym("dumax", nu)
    ymax = ca.SX.sym("ymax", max(ns, 1))
    p_exp = ca.vertcat(ca.vec(Ad), ca.vec(Bd), qy, qdu, wslack, umax, dumax, ymax)

    X = ca.SX.sym("X", nx, N_p + 1)
    U = ca.SX.sym("U", nu, N_u)
    E = ca.SX.sym("E", ns, N_p) if ns else ca.SX(0, N_p)
    z = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(E))

    x_hat = ca.SX.sym("x_hat", nx)
    u_prev = ca.SX.sym("u_prev", nu)
    R = ca.SX.sym("R", ny, N_p)
    d = ca.vertcat(x_hat, u_prev, ca.vec(R))

    # Whole-horizon matrix expressions (not a Python loop per step): a structure with N_p = 300
    # builds in a few ms instead of ~0.1 s, which matters when every x has its own horizon.
    hold = np.zeros((N_u, N_p))
    hold[np.minimum(np.arange(N_p), N_u - 1), np.arange(N_p)] = 1.0  # inputs after N_u held
    U_h = ca.mtimes(U, ca.DM(hold))
    Xn = X[:, 1:]
    err = ca.mtimes(ca.DM(C), Xn) - R
    cost = ca.dot(qy, ca.sum2(err * err))
    dU = ca.horzcat(U[:, 0] - u_prev, U[:, 1:] - U[:, :-1]) if N_u > 1 else U[:, 0] - u_prev
    cost += qdu * ca.sumsqr(dU)
    # Rows in blocks of one step each, so a dual solution shifts by whole blocks.
    dyn = ca.horzcat(X[:, 0] - x_hat, Xn - (ca.mtimes(Ad, X[:, :-1]) + ca.mtimes(Bd, U_h)))
    g = [ca.vec(dyn), ca.vec(U), ca.vec(dU)]
    lb = [ca.DM.zeros(nx * (N_p + 1)), ca.repmat(-umax, N_u, 1), ca.repmat(-dumax, N_u, 1)]
    ub = [ca.DM.zeros(nx * (N_p + 1)), ca.repmat(umax, N_u, 1), ca.repmat(dumax, N_u, 1)]
    if ns:
        Y = ca.mtimes(ca.DM(C[list(soft), :]), Xn)
        cost += wslack * ca.sumsqr(E)
        # No eps >= 0 rows: a negative slack only tightens the bound and costs eps^2, so the
        # optimum never uses one; leaving them out saves N_p rows of every OSQP iteration.
        g.append(ca.vec(ca.vertcat(Y - E, Y + E)))
        inf = ca.DM.ones(ns) * OSQP_INFTY
        lb.append(ca.repmat(ca.vertcat(-inf, -ymax[:ns]), N_p, 1))
        ub.append(ca.repmat(ca.vertcat(ymax[:ns], inf), N_p, 1))
    g = ca.vertcat(*g)
    lbg = ca.vertcat(*lb)
    ubg = ca.vertcat(*ub)

    H = ca.hessian(cost, z)[0]
    grad0 = ca.substitute(ca.gradient(cost, z), z, ca.DM.zeros(z.shape[0]))
    Gq = ca.jacobian(grad0, d)
    A = ca.jacobian(g, z)
    matrices = ca.Function(
        "mpc_qp", [p_exp], [ca.triu(H), A, Gq, lbg, ubg], ["p_exp"], ["P", "A", "Gq", "lbg", "ubg"]
    )
    # Constraints read lbg <= A z + (g - A z) <= ubg, and g - A z = -G d is affine in d only.
    G = -ca.jacobian(g, d)
    G_bounds = _dm_to_csc(ca.evalf(G)).tocsr()

    n, m = int(z.shape[0]), int(g.shape[0])
    # Shift maps: each block of per-step quantities moves one step earlier, the last repeats.
    def blocks(start, count, width):
        return [np.arange(start + k * width, start + (k + 1) * width) for k in range(count)]

    def shifted(bl):
        return [bl[min(k + 1, len(bl) - 1)] for k in range(len(bl))]

    zb_x = blocks(0, N_p + 1, nx)
    zb_u = blocks(nx * (N_p + 1), N_u, nu)
    zb_e = blocks(nx * (N_p + 1) + nu * N_u, N_p, ns) if ns else []
    z_shift = np.concatenate(shifted(zb_x) + shifted(zb_u) + (shifted(zb_e) if ns else []))
    yb_dyn = blocks(0, N_p + 1, nx)
    off = nx * (N_p + 1)
    yb_u = blocks(off, N_u, nu)
    yb_du = blocks(off + nu * N_u, N_u, nu)
    yb_soft = blocks(off + 2 * nu * N_u, N_p, 2 * ns) if ns else []
    y_shift = np.concatenate(shifted(yb_dyn) + shifted(yb_u) + shifted(yb_du) + (shifted(yb_soft) if ns else []))
    assert len(z_shift) == n and len(y_shift) == m
    return QPStructure(
        N_p=N_p, N_u=N_u, nx=nx, nu=nu, soft=soft, n=n, m=m, matrices=matrices, G_bounds=G_bounds,
        z_shift=z_shift, y_shift=y_shift, u_index=np.arange(nx * (N_p + 1), nx * (N_p + 1) + nu), nd=int(d.shape[0]),
    )


@dataclass(frozen=True)
class QPData:
    """Numerical QP of one experiment: matrices fixed, vectors affine in the per-step data."""

    P: sp.csc_matrix
    A: sp.csc_matrix
    Gq: sp.csr_matrix
    lbg: np.ndarray
    ubg: np.ndarray
    G: sp.csr_matrix

    def __post_init__(self) -> None:
        # Every row of Gq and G holds at most one entry, and the entries lie on a few strided
        # lines (one per reference output, one per state of x_hat, ...). Each line is one
        # multiply of a strided view of d into a strided view of a buffer whose other entries
        # never change: a handful of ufunc calls per step instead of gathers and scatters
        # (this runs every step). The views are made once, on a buffer d is copied into.
        #
        # A row with several entries (outputs that share a state, C = [[1, 0], [1, 1]], put two
        # references into one gradient entry) is split into layers of at most one entry per
        # row: the first layer writes its rows, each further layer adds into rows it shares
        # with the first, so C = I pays nothing for it.
        q_layers, g_layers = _layers(sp.coo_matrix(self.Gq)), _layers(sp.coo_matrix(self.G))
        d = np.zeros(self.Gq.shape[1])
        q = np.zeros(self.Gq.shape[0])
        # l and u are the rows of one array, so one add shifts a run of both bounds.
        bounds = np.vstack([self.lbg, self.ubg])
        q_ops = tuple((d[cols], vals, q[rows]) for rows, cols, vals in _strided_runs(q_layers[0]))
        # A bound shifted by d itself (x_0 = x_hat, the rate bound on u_0 - u_prev) skips the
        # multiply by ones, which changes nothing.
        g_ops = tuple(
            (d[cols], None if np.all(vals == 1.0) else vals, np.empty(len(vals)), bounds[:, rows].copy(), bounds[:, rows])
            for rows, cols, vals in _strided_runs(g_layers[0])
        )
        # The whole update as one flat list of ufunc calls with positional outputs.
        calls = [(np.multiply, d_run, vals, q_run) for d_run, vals, q_run in q_ops]
        for d_run, vals, shift, base, bounds_run in g_ops:
            if vals is not None:
                calls.append((np.multiply, d_run, vals, shift))
            calls.append((np.add, base, d_run if vals is None else shift, bounds_run))
        for layers, target in ((q_layers, q), (g_layers, bounds)):
            for layer in layers[1:]:
                for rows, cols, vals in _strided_runs(layer):
                    tmp = np.empty(len(vals))
                    out = target[rows] if target is q else target[:, rows]
                    calls.append((np.multiply, d[cols], vals, tmp))
                    calls.append((np.add, out, tmp, out))
        object.__setattr__(self, "_d", d)
        object.__setattr__(self, "_calls", tuple(calls))
        object.__setattr__(self, "_bufs", (q, bounds[0], bounds[1]))

    def vectors(self, *parts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, l, u) for the per-step data d = [x_hat, u_prev, vec(R)], given whole or as the
        1-d parts that concatenate to it (which saves building d).

        The arrays are buffers reused by the next call: copy them to keep them.
        """
        np.concatenate(parts, out=self._d)
        for ufunc, a, b, out in self._calls:
            ufunc(a, b, out)
        return self._bufs


def _layers(M: sp.coo_matrix) -> list[sp.coo_matrix]:
    """M as a sum of maps with at most one entry per row: the k-th entry of each row goes to layer k."""
    order = np.lexsort((M.col, M.row))
    rows, cols, vals = M.row[order], M.col[order], M.data[order]
    rank = np.zeros(len(rows), dtype=np.int64)
    if len(rows):
        starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
        rank = np.arange(len(rows)) - np.repeat(starts, np.diff(np.r_[starts, len(rows)]))
    n_layers = max(1, int(rank.max()) + 1 if len(rank) else 1)
    return [sp.coo_matrix((vals[rank == k], (rows[rank == k], cols[rank == k])), shape=M.shape) for k in range(n_layers)]


def _strided_runs(M: sp.coo_matrix) -> list[tuple[slice, slice, np.ndarray]]:
    """The entries of a map with one entry per row as runs (row slice, column slice, values)
    along which both indices advance by constant positive steps, in row order."""
    order = np.argsort(M.row, kind="stable")
    rows, cols, vals = M.row[order], M.col[order], M.data[order]
    runs = []
    i, n = 0, len(rows)
    while i < n:
        j = i + 1
        if j < n and cols[j] > cols[i]:
            dr, dc = rows[j] - rows[i], cols[j] - cols[i]
            while j + 1 < n and rows[j + 1] - rows[j] == dr and cols[j + 1] - cols[j] == dc:
                j += 1
            j += 1
        else:
            dr = dc = 1
        runs.append((slice(rows[i], rows[j - 1] + 1, dr), slice(cols[i], cols[j - 1] + 1, dc), vals[i:j].copy()))
        i = j
    return runs


def build_qp(settings: MPCSettings, Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray) -> tuple[QPStructure, QPData]:
    """Evaluate the cached symbolic QP for one model, tuning and sample time."""
    nx, nu = Bd.shape
    ny = C.shape[0]
    if len(settings.q_y) != ny:
        raise ConfigError(f"q_y has {len(settings.q_y)} entries but the model has {ny} outputs")
    if len(settings.u_max) != nu:
        raise ConfigError(f"u_max has {len(settings.u_max)} entries but the model has {nu} inputs")
    soft = tuple(i for i, v in enumerate(settings.y_max) if math.isfinite(v))
    structure = qp_structure(settings.N_p, settings.N_u, nx, nu, tuple(np.asarray(C, float).ravel()), soft)
    ymax = [settings.y_max[i] for i in soft] or [0.0]
    p_exp = np.concatenate(
        [
            np.asarray(Ad, float).ravel(order="F"),
            np.asarray(Bd, float).ravel(order="F"),
            settings.q_y,
            [settings.q_du, settings.slack_weight],
            settings.u_max,
            np.asarray(settings.du_rate) * settings.Ts,
            ymax,
        ]
    )
    P, A, Gq, lbg, ubg = structure.matrices(p_exp)
    data = QPData(
        P=_dm_to_csc(P),
        A=_dm_to_csc(A),
        Gq=_dm_to_csc(Gq).tocsr(),
        lbg=np.clip(np.array(lbg, dtype=float).ravel(), -OSQP_INFTY, OSQP_INFTY),
        ubg=np.clip(np.array(ubg, dtype=float).ravel(), -OSQP_INFTY, OSQP_INFTY),
        G=structure.G_bounds,
    )
    return structure, data


def build_qp_pympc(settings: MPCSettings, Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray) -> tuple[QPStructure, QPData]:
    """The QP as the authors' pyMPC builds it, for ``profile=authors`` (scipy.sparse, no CasADi).

    z = [x_0 .. x_Np, u_0 .. u_{Nu-1}, e_0 .. e_Np] with a slack e_j per state (not only per
    bounded output), cost 1/2 (sum_{j=0}^{Np} x_j' Qx x_j + Q_du dU' dU + w_eps e' e) + q' z with
    Qx = C' diag(q_y) C (x_0 included, though it is fixed), rows [-x_{j+1} + Ad x_j + Bd u = 0,
    x_min <= x + e <= x_max, u bounds, du bounds]. Their du block ends with the row -u_{Nu-1},
    so it also bounds |u_{Nu-1}| <= du_max: kept, as it is what ran. Reference row j of the
    preview weighs x_j (j >= 1); x_0's linear term is left out since x_0 is fixed.
    """
    nx, nu = Bd.shape
    ny = C.shape[0]
    Np, Nu = settings.N_p, settings.N_u
    if len(settings.q_y) != ny:
        raise ConfigError(f"q_y has {len(settings.q_y)} entries but the model has {ny} outputs")
    C = np.asarray(C, float)
    Qx = C.T @ np.diag(settings.q_y) @ C
    iDu = 2 * np.eye(Nu) - np.eye(Nu, k=1) - np.eye(Nu, k=-1)
    iDu[Nu - 1, Nu - 1] = 1
    n_e = (Np + 1) * nx
    P = sp.block_diag([sp.kron(sp.eye(Np + 1), Qx), sp.kron(iDu, settings.q_du * np.eye(nu)),
                       settings.slack_weight * sp.eye(n_e)], format="csc")
    Ax = sp.kron(sp.eye(Np + 1), -sp.eye(nx)) + sp.kron(sp.eye(Np + 1, k=-1), Ad)
    iBu = sp.vstack([sp.csc_matrix((1, Nu)), sp.eye(Nu)])
    if Nu < Np:
        iBu = sp.vstack([iBu, sp.hstack([sp.csc_matrix((Np - Nu, Nu - 1)), np.ones((Np - Nu, 1))])])
    Bu = sp.kron(iBu, Bd)
    zeros_e = sp.csc_matrix((Ax.shape[0], n_e))
    A_dyn = sp.hstack([Ax, Bu, zeros_e])
    A_x = sp.hstack([sp.eye(n_e), sp.csc_matrix((n_e, Nu * nu)), sp.eye(n_e)])
    A_u = sp.hstack([sp.csc_matrix((Nu * nu, n_e)), sp.eye(Nu * nu), sp.csc_matrix((Nu * nu, n_e))])
    first = sp.hstack([sp.csc_matrix((nu, n_e)), sp.eye(nu, Nu * nu), sp.csc_matrix((nu, n_e))])
    rest = sp.hstack([sp.csc_matrix((Nu * nu, n_e)), -sp.eye(Nu * nu) + sp.eye(Nu * nu, k=nu), sp.csc_matrix((Nu * nu, n_e))])
    A = sp.vstack([A_dyn, A_x, A_u, first, rest], format="csc")
    x_max = np.full(nx, OSQP_INFTY)
    for i, v in enumerate(settings.y_max):
        if math.isfinite(v):
            x_max[np.flatnonzero(C[i])] = v
    u_max = np.asarray(settings.u_max, float)
    du_max = np.asarray(settings.du_rate, float) * settings.Ts
    lbg = np.concatenate([np.zeros(n_e), np.tile(-x_max, Np + 1), np.tile(-u_max, Nu), np.tile(-du_max, Nu + 1)])
    ubg = np.concatenate([np.zeros(n_e), np.tile(x_max, Np + 1), np.tile(u_max, Nu), np.tile(du_max, Nu + 1)])
    n, m = P.shape[0], A.shape[0]
    nd = nx + nu + ny * Np
    # Per-step data d = [x_hat, u_prev, r_1 .. r_Np]: -x_0 = -x_hat, u_0 - u_prev within du_max,
    # q(x_j) = -Qx x_ref_j (x_ref_j = C' r_j for a selection C), q(u_0) = -Q_du u_prev.
    G = sp.lil_matrix((m, nd))
    for i in range(nx):
        G[i, i] = -1.0
    du0 = n_e + n_e + Nu * nu
    for i in range(nu):
        G[du0 + i, nx + i] = 1.0
    Gq = sp.lil_matrix((n, nd))
    for j in range(1, Np + 1):
        for o in range(ny):
            for s_ in np.flatnonzero(C[o]):
                Gq[j * nx + s_, nx + nu + (j - 1) * ny + o] = -settings.q_y[o] * C[o, s_]
    for i in range(nu):
        Gq[n_e + i, nx + i] = -settings.q_du
    data = QPData(P=sp.triu(P, format="csc"), A=A, Gq=Gq.tocsr(), lbg=lbg, ubg=ubg, G=G.tocsr())
    identity_n, identity_m = np.arange(n), np.arange(m)
    structure = QPStructure(
        N_p=Np, N_u=Nu, nx=nx, nu=nu, soft=(), n=n, m=m, matrices=None, G_bounds=data.G,
        z_shift=identity_n, y_shift=identity_m, u_index=np.arange(n_e, n_e + nu), nd=nd,
    )
    return structure, data


@lru_cache(maxsize=1)
def _osqp_algebra() -> str:
    """OSQP's default linear-algebra backend, looked up once per process: ``osqp.OSQP()`` looks
    it up by importing each candidate, and the failing imports cost ~70 us per experiment."""
    from osqp.interface import default_algebra

    return default_algebra()


@dataclass(slots=True)
class QPResult:
    """Outcome of one MPC step."""

    u: np.ndarray
    """First free input u_0 of the solution (zeros if not solved)."""
    status: str
    """OSQP status string ('solved', 'maximum iterations reached', ...)."""
    iterations: int
    solve_time: float
    """OSQP's own solve time (its wall clock), s."""
    accept_inaccurate: bool = True
    """Whether 'solved inaccurate' counts as solved (:attr:`MPCSettings.accept_inaccurate`)."""

    @property
    def solved(self) -> bool:
        return self.status == "solved" or (self.accept_inaccurate and self.status == "solved inaccurate")


class MPCController:
    """One OSQP workspace for one experiment; :meth:`step` solves the QP for new data."""

    def __init__(self, settings: MPCSettings, Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray):
        import osqp

        self.settings = settings
        builder = build_qp_pympc if settings.formulation == "pympc" else build_qp
        self.structure, self.data = builder(settings, Ad, Bd, C)
        self._solver = osqp.OSQP(algebra=_osqp_algebra())
        q, l, u = self.data.vectors(np.zeros(self.structure.nd))
        self._solver.setup(
            self.data.P, q, self.data.A, l, u,
            eps_abs=settings.eps_abs, eps_rel=settings.eps_rel, max_iter=int(settings.max_iter),
            **settings.osqp.osqp_settings(),
        )
        # The compiled solver object of the osqp wrapper, called directly: the wrapper's
        # update() re-clips bounds that are already finite and its solve() copies 20 info
        # fields into a namespace, together ~50 us per step outside OSQP's own solve.
        self._ext = self._solver._solver
        self._shift = (self.structure.z_shift, self.structure.y_shift) if settings.osqp.warm_start == "shift" else None
        self._z: np.ndarray | None = None
        self._y: np.ndarray | None = None
        self.solve_time_total = 0.0
        """OSQP's own solve time summed over every :meth:`step` of this workspace, s."""
        self.run_time_total = 0.0
        """OSQP's run time (its vector updates and warm starts plus the solves), summed likewise, s."""

    @property
    def n_var(self) -> int:
        """Number of QP variables (enters the timing model)."""
        return self.structure.n

    def set_max_iter(self, max_iter: int) -> None:
        self._solver.update_settings(max_iter=int(max_iter))

    def step(self, x_hat: np.ndarray, u_prev: np.ndarray, ref: np.ndarray) -> QPResult:
        """Solve for initial state x_hat, last applied input u_prev and the reference preview
        ``ref``, a float array of shape (N_p, ny) with one row per predicted sample, or its
        row-major flattening (a slice of a C-contiguous array is free either way)."""
        ext = self._ext
        ext.update_data_vec(*self.data.vectors(x_hat, u_prev, ref.ravel()))
        if self._shift is not None and self._z is not None:
            z_shift, y_shift = self._shift
            ext.warm_start(self._z[z_shift], self._y[y_shift])
        ext.solve()
        info = ext.info
        self.solve_time_total += info.solve_time
        self.run_time_total += info.run_time
        status = info.status
        if status == "solved" or status == "solved inaccurate":
            sol = ext.solution
            self._z, self._y = sol.x, sol.y
            u0 = self._z[self.structure.u_index]
        else:
            self._z = self._y = None
            u0 = np.zeros(self.structure.nu)
        return QPResult(u=u0, status=status, iterations=info.iter, solve_time=info.solve_time,
                        accept_inaccurate=self.settings.accept_inaccurate)
