"""The pre-filter's written-out Kalman steps against filterpy's KalmanFilter itself: the same
numbers bit for bit (so a replay's predictions do not change), on random chains of both orders."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from companion.filter.prefilter import _Chain, _inv2, _kf_predict, _kf_update, _solve2


@pytest.mark.parametrize("order", [2, 3])
def test_chain_steps_equal_filterpy_bit_for_bit(order):
    rng = np.random.default_rng(order)
    chain = _Chain(order, psd=1e-3, init_var=(1.0,) * order, gate_prob=0.9999)
    ref = KalmanFilter(dim_x=order, dim_z=1)
    n_checked = 0
    for _ in range(300):
        a = rng.normal(size=(order, order))
        x0 = rng.normal(scale=10.0, size=(order, 1))
        P0 = a @ a.T + 1e-3 * np.eye(order)
        chain.kf.x, chain.kf.P = x0.copy(), P0.copy()
        ref.x, ref.P = x0.copy(), P0.copy()
        dt = float(rng.uniform(0.01, 2.0))
        F, Q = chain._F(dt), chain._Q(dt)
        _kf_predict(chain.kf, F, Q)
        ref.predict(F=F, Q=Q)
        i = int(rng.integers(order))
        z = float(ref.x[i, 0] + rng.normal())
        var = float(rng.uniform(1e-6, 1.0))
        chain._update_scalar(i, z, var)
        ref.update(np.array([[z]]), R=var, H=chain._H[i])
        assert chain.kf.x.tobytes() == ref.x.tobytes()
        assert chain.kf.P.tobytes() == ref.P.tobytes()
        n_checked += 1
    assert n_checked == 300


def test_two_dimensional_update_equals_filterpy_bit_for_bit():
    rng = np.random.default_rng(7)
    ours, ref = KalmanFilter(dim_x=4, dim_z=2), KalmanFilter(dim_x=4, dim_z=2)
    H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    for _ in range(300):
        a = rng.normal(size=(4, 4))
        x0, P0 = rng.normal(scale=100.0, size=(4, 1)), a @ a.T + 1e-3 * np.eye(4)
        ours.x, ours.P, ref.x, ref.P = x0.copy(), P0.copy(), x0.copy(), P0.copy()
        F, Q = np.eye(4) + np.diag([0.3, 0, 0.3], 1), 0.01 * np.eye(4)
        _kf_predict(ours, F, Q)
        ref.predict(F=F, Q=Q)
        z, R = rng.normal(scale=100.0, size=(2, 1)), np.eye(2) * rng.uniform(0.1, 10.0)
        _kf_update(ours, z, R, H)
        ref.update(z, R=R, H=H)
        assert ours.x.tobytes() == ref.x.tobytes() and ours.P.tobytes() == ref.P.tobytes()


def test_uncoupled_axes_shortcuts_match_lapack():
    """The position filter's diagonal innovation covariance is solved and inverted by division
    and reciprocals: LAPACK's numbers (bit for bit on the machine the replay hashes were checked
    on; within one ulp wherever its kernels multiply by the reciprocal instead). A coupled S
    goes to numpy itself."""
    rng = np.random.default_rng(11)
    for _ in range(2000):
        s = np.exp(rng.normal(size=2) * 3.0)
        S, y = np.diag(s), rng.normal(size=(2, 1)) * 10.0 ** rng.uniform(-3, 3)
        np.testing.assert_array_max_ulp(_solve2(S, y), np.linalg.solve(S, y), maxulp=1)
        np.testing.assert_array_max_ulp(_inv2(S), np.linalg.inv(S), maxulp=1)
    a = rng.normal(size=(2, 2))
    S, y = a @ a.T + np.eye(2), rng.normal(size=(2, 1))
    assert _solve2(S, y).tobytes() == np.linalg.solve(S, y).tobytes()
    assert _inv2(S).tobytes() == np.linalg.inv(S).tobytes()
