"""Outputs that share a state (C = [[1, 0], [1, 1]]): the per-step QP data is still exact."""

from __future__ import annotations

import math

import numpy as np

from calib.control.linear import zoh
from calib.control.mpc import MPCController, MPCSettings, build_qp


def _sparse_vectors(data, d):
    shift = data.G @ d
    return data.Gq @ d, data.lbg + shift, data.ubg + shift


def test_vectors_equal_the_sparse_maps_when_outputs_share_a_state(cartpole_linear):
    A, B, _ = cartpole_linear
    C = np.array([[1.0, 0, 0, 0], [1.0, 0, 1.0, 0], [0.5, 0.2, 1.0, 0]])  # p, p + psi, a mix of three
    s = MPCSettings(N_p=6, N_u=3, Ts=0.02, q_y=(1.0, 2.0, 0.5), q_du=0.3, y_max=(1.0, math.inf, 2.0))
    structure, data = build_qp(s, *zoh(A, B, 0.02), C)
    assert np.diff(data.Gq.tocsr().indptr).max() > 1  # rows with several entries: the case at hand
    rng = np.random.default_rng(5)
    for _ in range(3):
        d = rng.standard_normal(structure.nd)
        for got, want in zip(data.vectors(d), _sparse_vectors(data, d)):
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


def test_mpc_tracks_with_an_output_that_sums_two_states():
    Ad, Bd = zoh(np.array([[0.0, 1.0], [-4.0, -0.8]]), np.array([[0.0], [1.0]]), 0.02)
    C = np.array([[1.0, 0.0], [1.0, 1.0]])
    mpc = MPCController(MPCSettings(N_p=20, N_u=20, Ts=0.02, q_y=(1.0, 1e-6), q_du=1e-3), Ad, Bd, C)
    x, u = np.zeros(2), np.zeros(1)
    r = np.tile([1.0, 1.0], 20)
    for _ in range(300):
        res = mpc.step(x, u, r)
        assert res.solved
        u = res.u
        x = Ad @ x + Bd @ u
    assert abs(x[0] - 1.0) < 1e-2
