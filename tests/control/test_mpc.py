import math

import casadi as ca
import numpy as np
import pytest

from calib.control.linear import zoh
from calib.control.mpc import OSQP_INFTY, MPCController, MPCSettings, OSQPOptions, build_qp
from calib.errors import ConfigError


def _exact_solution(data, d):
    """The same QP solved by qpOASES (active set, exact to machine precision) through CasADi."""
    q, l, u = data.vectors(d)
    P = data.P + data.P.T - __import__("scipy.sparse", fromlist=["diags"]).diags(data.P.diagonal())
    H = ca.DM(P.toarray())
    A = ca.DM(data.A.toarray())
    solver = ca.conic("exact", "qpoases", {"h": H.sparsity(), "a": A.sparsity()}, {"printLevel": "none"})
    inf = lambda v: np.where(v >= OSQP_INFTY, np.inf, np.where(v <= -OSQP_INFTY, -np.inf, v))
    sol = solver(h=H, g=q, a=A, lba=inf(l), uba=inf(u))
    return np.array(sol["x"]).ravel(), float(sol["cost"])


@pytest.mark.parametrize("N_p,N_u", [(5, 5), (8, 3), (12, 6)])
def test_osqp_matches_qpoases_on_short_horizons(cartpole_linear, N_p, N_u):
    A, B, C = cartpole_linear
    Ts = 0.02
    Ad, Bd = zoh(A, B, Ts)
    s = MPCSettings(N_p=N_p, N_u=N_u, Ts=Ts, q_y=(1.0, 0.5), q_du=0.1, eps_abs=1e-7, eps_rel=1e-7,
                    osqp=OSQPOptions(polishing=True), max_iter=20000)
    ctrl = MPCController(s, Ad, Bd, C)
    # A state far enough out that the input bound, the rate bound and the soft |p| <= 1 bind.
    x_hat = np.array([0.95, 0.8, 0.15, 0.3])
    u_prev = np.array([9.5])
    ref = np.vstack([np.linspace(0.8, 1.2, N_p), np.zeros(N_p)])
    res = ctrl.step(x_hat, u_prev, ref.T)
    assert res.status == "solved"
    d = np.concatenate([x_hat, u_prev, ref.ravel(order="F")])
    z_exact, _ = _exact_solution(ctrl.data, d)
    u_index = ctrl.structure.u_index
    np.testing.assert_allclose(res.u, z_exact[u_index], atol=1e-5)
    # Check the constraints really bind, so the comparison is not of an unconstrained LQ problem.
    U = z_exact[u_index[0] : u_index[0] + N_u]
    assert abs(U[0] - u_prev[0]) >= 100 * Ts - 1e-6 or np.max(np.abs(U)) >= 10 - 1e-6


def _condensed_mpc(Ad, Bd, C, x0, u_prev, R, N_p, N_u, q_y, q_du, u_max, du_max, p_max, w_eps):
    """The MPC of REFERENCE.md section 2 condensed by hand (states eliminated), decision
    vector [u_0 .. u_{Nu-1}, eps_1 .. eps_Np], solved exactly by qpOASES through CasADi."""
    nx = Ad.shape[0]
    # x_{j+1} = Ad^{j+1} x0 + sum_i Ad^{j-i} Bd u_{min(i, Nu-1)}
    Phi = np.zeros((N_p, nx, nx))
    Gam = np.zeros((N_p, nx, N_u))
    Aj = np.eye(nx)
    for j in range(N_p):
        Aj = Ad @ Aj
        Phi[j] = Aj
        for i in range(j + 1):
            Gam[j][:, min(i, N_u - 1)] += (np.linalg.matrix_power(Ad, j - i) @ Bd)[:, 0]
    Y0 = np.array([C @ Phi[j] @ x0 for j in range(N_p)])          # (N_p, ny)
    YU = np.array([C @ Gam[j] for j in range(N_p)])               # (N_p, ny, N_u)
    n = N_u + N_p
    H = np.zeros((n, n))
    g = np.zeros(n)
    Q = np.diag(q_y)
    for j in range(N_p):
        H[:N_u, :N_u] += 2 * YU[j].T @ Q @ YU[j]
        g[:N_u] += 2 * YU[j].T @ Q @ (Y0[j] - R[:, j])
    D = np.eye(N_u) - np.eye(N_u, k=-1)                           # increments, first against u_prev
    H[:N_u, :N_u] += 2 * q_du * D.T @ D
    g[:N_u] += -2 * q_du * u_prev * D.T @ np.eye(N_u)[0]
    H[N_u:, N_u:] += 2 * w_eps * np.eye(N_p)
    rows, lo, hi = [], [], []
    for j in range(N_p):                                           # -p_max - eps <= p <= p_max + eps
        a = np.zeros(n)
        a[:N_u] = YU[j][0]
        a[N_u + j] = -1
        rows.append(a), lo.append(-np.inf), hi.append(p_max - Y0[j][0])
        b = a.copy()
        b[N_u + j] = 1
        rows.append(b), lo.append(-p_max - Y0[j][0]), hi.append(np.inf)
    for j in range(N_u):
        rows.append(np.concatenate([D[j], np.zeros(N_p)]))
        shift = u_prev if j == 0 else 0.0
        lo.append(-du_max + shift), hi.append(du_max + shift)
    A = np.array(rows)
    lbx = np.concatenate([-u_max * np.ones(N_u), np.zeros(N_p)])
    ubx = np.concatenate([u_max * np.ones(N_u), np.inf * np.ones(N_p)])
    solver = ca.conic("condensed", "qpoases", {"h": ca.DM(H).sparsity(), "a": ca.DM(A).sparsity()}, {"printLevel": "none"})
    sol = solver(h=H, g=g, a=A, lba=lo, uba=hi, lbx=lbx, ubx=ubx)
    return np.array(sol["x"]).ravel()


@pytest.mark.parametrize("N_p,N_u", [(6, 6), (10, 4), (15, 8)])
def test_osqp_matches_an_independent_condensed_formulation(cartpole_linear, N_p, N_u):
    A, B, C = cartpole_linear
    Ts = 0.02
    Ad, Bd = zoh(A, B, Ts)
    s = MPCSettings(N_p=N_p, N_u=N_u, Ts=Ts, q_y=(1.0, 0.3), q_du=0.05, eps_abs=1e-7, eps_rel=1e-7,
                    osqp=OSQPOptions(polishing=True), max_iter=20000)
    ctrl = MPCController(s, Ad, Bd, C)
    x_hat = np.array([0.95, 1.5, 0.15, 0.3])
    u_prev = np.array([9.5])
    R = np.vstack([np.linspace(0.9, 1.3, N_p), np.zeros(N_p)])
    res = ctrl.step(x_hat, u_prev, R.T)
    assert res.status == "solved"
    z = _condensed_mpc(Ad, Bd, C, x_hat, u_prev[0], R, N_p, N_u, (1.0, 0.3), 0.05, 10.0, 100 * Ts, 1.0, 1e3)
    U_osqp = ctrl._z[4 * (N_p + 1) : 4 * (N_p + 1) + N_u]
    np.testing.assert_allclose(U_osqp, z[:N_u], atol=1e-4)
    # Some hard bound is active and the soft position bound is violated (a positive slack), so
    # the comparison exercises the constraints, not just an unconstrained LQ problem.
    U = z[:N_u]
    du = np.diff(np.concatenate([u_prev, U]))
    assert np.abs(U).max() >= 10 - 1e-6 or np.abs(du).max() >= 100 * Ts - 1e-6
    assert z[N_u:].max() > 1e-4


def test_qp_cost_matches_the_formula(cartpole_linear):
    """1/2 z'Pz + q'z equals the MPC cost written out by hand, up to its constant."""
    A, B, C = cartpole_linear
    Ad, Bd = zoh(A, B, 0.01)
    N_p, N_u = 4, 2
    s = MPCSettings(N_p=N_p, N_u=N_u, Ts=0.01, q_y=(2.0, 3.0), q_du=0.7)
    structure, data = build_qp(s, Ad, Bd, C)
    rng = np.random.default_rng(1)
    z = rng.standard_normal(structure.n)
    x_hat, u_prev = rng.standard_normal(4), rng.standard_normal(1)
    R = rng.standard_normal((2, N_p))
    d = np.concatenate([x_hat, u_prev, R.ravel(order="F")])
    q, _, _ = data.vectors(d)
    Pfull = (data.P + data.P.T).toarray() - np.diag(data.P.diagonal())
    qp_value = 0.5 * z @ Pfull @ z + q @ z
    X = z[: 4 * (N_p + 1)].reshape(N_p + 1, 4)
    U = z[4 * (N_p + 1) : 4 * (N_p + 1) + N_u]
    E = z[4 * (N_p + 1) + N_u :]
    hand = sum((C @ X[j + 1] - R[:, j]) @ np.diag([2.0, 3.0]) @ (C @ X[j + 1] - R[:, j]) for j in range(N_p))
    hand += 0.7 * ((U[0] - u_prev[0]) ** 2 + (U[1] - U[0]) ** 2) + 1e3 * np.sum(E**2)
    const = sum(R[:, j] @ np.diag([2.0, 3.0]) @ R[:, j] for j in range(N_p)) + 0.7 * u_prev[0] ** 2
    assert qp_value == pytest.approx(hand - const, rel=1e-10)


def test_dynamics_and_held_inputs_in_constraints(cartpole_linear):
    A, B, C = cartpole_linear
    Ad, Bd = zoh(A, B, 0.02)
    s = MPCSettings(N_p=6, N_u=2, Ts=0.02, q_y=(1.0, 1.0), q_du=0.1, eps_abs=1e-8, eps_rel=1e-8)
    ctrl = MPCController(s, Ad, Bd, C)
    x_hat = np.array([0.1, 0.0, 0.05, 0.0])
    ctrl.step(x_hat, np.zeros(1), np.zeros((6, 2)))
    z = ctrl._z
    X = z[: 4 * 7].reshape(7, 4)
    U = z[28:30]
    np.testing.assert_allclose(X[0], x_hat, atol=1e-6)
    for j in range(6):
        np.testing.assert_allclose(X[j + 1], Ad @ X[j] + Bd[:, 0] * U[min(j, 1)], atol=1e-5)


def test_infinite_bounds_are_clipped(cartpole_linear):
    A, B, C = cartpole_linear
    Ad, Bd = zoh(A, B, 0.02)
    _, data = build_qp(MPCSettings(N_p=5, N_u=5, Ts=0.02, q_y=(1, 1), q_du=0.1), Ad, Bd, C)
    assert np.all(np.isfinite(data.lbg)) and np.all(np.isfinite(data.ubg))
    assert data.ubg.max() == OSQP_INFTY and data.lbg.min() == -OSQP_INFTY


def test_structure_is_fixed_and_reused(cartpole_linear):
    A, B, C = cartpole_linear
    s1 = MPCSettings(N_p=20, N_u=10, Ts=0.02, q_y=(1, 1), q_du=0.1)
    s2 = MPCSettings(N_p=20, N_u=10, Ts=0.005, q_y=(1e-16, 1e-16), q_du=1e-16)
    st1, d1 = build_qp(s1, *zoh(A, B, 0.02), C)
    st2, d2 = build_qp(s2, *zoh(A, B, 0.005), C)
    assert st1 is st2
    # Tiny weights keep their structural entries: OSQP's sparsity never changes.
    np.testing.assert_array_equal(d1.P.indices, d2.P.indices)
    np.testing.assert_array_equal(d1.A.indptr, d2.A.indptr)


def test_tolerances_reach_osqp_the_right_way_round(cartpole_linear):
    A, B, C = cartpole_linear
    s = MPCSettings(N_p=5, N_u=5, Ts=0.02, q_y=(1, 1), q_du=0.1, eps_abs=1e-7, eps_rel=1e-1)
    ctrl = MPCController(s, *zoh(A, B, 0.02), C)
    assert ctrl._solver.settings.eps_abs == pytest.approx(1e-7)
    assert ctrl._solver.settings.eps_rel == pytest.approx(1e-1)


def test_iterations_are_reproducible(cartpole_linear):
    A, B, C = cartpole_linear
    Ad, Bd = zoh(A, B, 0.02)
    s = MPCSettings(N_p=30, N_u=30, Ts=0.02, q_y=(1, 1), q_du=0.1)

    def run():
        ctrl = MPCController(s, Ad, Bd, C)
        x = np.array([0.0, 0.0, 0.17, 0.0])
        u = np.zeros(1)
        its = []
        for k in range(30):
            res = ctrl.step(x, u, np.zeros((30, 2)))
            its.append(res.iterations)
            x = Ad @ x + Bd @ u
            u = res.u
        return its, x

    a, b = run(), run()
    assert a[0] == b[0]
    np.testing.assert_array_equal(a[1], b[1])


def test_bad_settings_are_rejected():
    with pytest.raises(ConfigError, match="N_u"):
        MPCSettings(N_p=5, N_u=6, Ts=0.02, q_y=(1, 1), q_du=0.1)
    with pytest.raises(ConfigError, match="warm_start"):
        OSQPOptions(warm_start="sometimes")
    with pytest.raises(ConfigError, match="Ts"):
        MPCSettings(N_p=5, N_u=5, Ts=0.0, q_y=(1, 1), q_du=0.1)


def _sparse_vectors(data, d):
    """(q, l, u) straight from the sparse per-step maps, for comparison with QPData.vectors."""
    shift = data.G @ d
    return data.Gq @ d, data.lbg + shift, data.ubg + shift


@pytest.mark.parametrize("outputs", [(0, 2), (0, 1, 3)])
def test_vectors_equal_the_sparse_maps(cartpole_linear, outputs):
    # (0, 1, 3) puts the reference entries on irregular rows, so the maps split into many runs.
    A, B, _ = cartpole_linear
    C = np.eye(4)[list(outputs)]
    ny = len(outputs)
    s = MPCSettings(N_p=7, N_u=3, Ts=0.02, q_y=tuple(np.arange(1.0, ny + 1)), q_du=0.3, y_max=(1.0,) + (math.inf,) * (ny - 1))
    structure, data = build_qp(s, *zoh(A, B, 0.02), C)
    rng = np.random.default_rng(3)
    for _ in range(3):
        d = rng.standard_normal(structure.nd)
        expected = _sparse_vectors(data, d)
        for got, want in zip(data.vectors(d), expected):
            np.testing.assert_array_equal(got, want)
        # Given as the parts of d, as MPCController.step passes them.
        for got, want in zip(data.vectors(d[:4], d[4:5], d[5:]), expected):
            np.testing.assert_array_equal(got, want)


def test_vectors_with_a_scaled_bound_map(cartpole_linear):
    A, B, C = cartpole_linear
    s = MPCSettings(N_p=5, N_u=2, Ts=0.02, q_y=(1.0, 0.5), q_du=0.1)
    _, data = build_qp(s, *zoh(A, B, 0.02), C)
    G = data.G.copy()
    G.data = np.linspace(-2.0, 3.0, G.nnz)  # no longer all ones: each run multiplies
    scaled = type(data)(P=data.P, A=data.A, Gq=data.Gq, lbg=data.lbg, ubg=data.ubg, G=G)
    d = np.random.default_rng(4).standard_normal(data.Gq.shape[1])
    for got, want in zip(scaled.vectors(d), _sparse_vectors(scaled, d)):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("N_p,N_u", [(6, 6), (10, 4)])
def test_pympc_formulation_has_the_same_optimum(cartpole_linear, N_p, N_u):
    # pyMPC's QP (slacks on every state, x_0 in the cost, per-state bounds) solved exactly gives
    # the same first input as calib's, where their extra bound |u_{Nu-1}| <= du_max is inactive.
    from calib.control.mpc import build_qp_pympc

    A, B, C = cartpole_linear
    Ts = 0.02
    Ad, Bd = zoh(A, B, Ts)
    s = MPCSettings(N_p=N_p, N_u=N_u, Ts=Ts, q_y=(1.0, 0.5), q_du=0.1)
    x_hat = np.array([0.95, 0.2, 0.02, 0.05])
    u_prev = np.array([0.5])
    ref = np.vstack([np.linspace(0.8, 1.2, N_p), np.zeros(N_p)])
    d = np.concatenate([x_hat, u_prev, ref.ravel(order="F")])
    solutions = []
    for builder in (build_qp, build_qp_pympc):
        structure, data = builder(s, Ad, Bd, C)
        z, _ = _exact_solution(data, d)
        solutions.append(z[structure.u_index[0] : structure.u_index[0] + N_u])
    U_calib, U_pympc = solutions
    assert abs(U_pympc[-1]) < 100 * Ts - 1e-3  # their extra bound is not active here
    np.testing.assert_allclose(U_pympc, U_calib, atol=1e-6)
    assert np.max(np.abs(U_calib)) > 0.1  # and the inputs are not trivially zero
