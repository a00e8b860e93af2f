"""MISO RLS/ELS (companion.ident.els) against analytic least squares and known ARMAX systems."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.ident.els import FORGETTING_MODES, ElsConfig, MisoBank, MisoEstimator, batch_least_squares


def _arx_data(n=400, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 4))
    theta = np.array([0.5, -1.25, 2.0, 0.1])
    Y = X @ theta + 0.05 * rng.normal(size=n)
    return X, Y, theta


def test_rls_no_forgetting_equals_batch_least_squares():
    X, Y, _ = _arx_data()
    est = MisoEstimator(4, ElsConfig(lam=1.0, nc=0, p0=1e8, forgetting="exponential", reset_cond=0))
    for x, y in zip(X, Y):
        est.update(x, y)
    # RLS with P0 = p0 I is exact LS with ridge 1/p0 (negligible here).
    np.testing.assert_allclose(est.theta, batch_least_squares(X, Y), rtol=0, atol=1e-7)
    # and P is the inverse information matrix
    np.testing.assert_allclose(est.P, np.linalg.inv(X.T @ X), rtol=1e-6)


def test_weighted_least_squares_with_forgetting():
    X, Y, _ = _arx_data(300, seed=4)
    lam = 0.98
    est = MisoEstimator(4, ElsConfig(lam=lam, nc=0, p0=1e9, forgetting="exponential", reset_cond=0))
    for x, y in zip(X, Y):
        est.update(x, y)
    w = lam ** np.arange(len(Y))[::-1]
    sw = np.sqrt(w)
    np.testing.assert_allclose(est.theta, batch_least_squares(X * sw[:, None], Y * sw), atol=1e-6)


@pytest.mark.parametrize("mode", FORGETTING_MODES)
def test_all_modes_converge_noise_free(mode):
    X, _, theta = _arx_data(1500, seed=2)
    Y = X @ theta
    est = MisoEstimator(4, ElsConfig(lam=0.99, nc=0, forgetting=mode))
    for x, y in zip(X, Y):
        est.update(x, y)
    np.testing.assert_allclose(est.theta, theta, atol=1e-6)
    assert est.n_divergences == 0


def _armax(n, a=0.7, b=1.0, c=0.8, sigma=0.3, seed=3):
    """y[k] = a y[k-1] + b u[k-1] + e[k] + c e[k-1]: coloured noise biases RLS, not ELS."""
    rng = np.random.default_rng(seed)
    u = np.sign(rng.normal(size=n))
    e = sigma * rng.normal(size=n)
    y = np.zeros(n)
    for k in range(1, n):
        y[k] = a * y[k - 1] + b * u[k - 1] + e[k] + c * e[k - 1]
    return y, u


def test_els_removes_armax_bias_that_rls_has():
    a, b, c = 0.7, 1.0, 0.8
    y, u = _armax(8000, a, b, c, sigma=1.0)
    rls = MisoEstimator(2, ElsConfig(lam=1.0, nc=0, forgetting="exponential", reset_cond=0))
    els = MisoEstimator(2, ElsConfig(lam=1.0, nc=1, forgetting="exponential", reset_cond=0))
    for k in range(1, len(y)):
        x = np.array([y[k - 1], u[k - 1]])
        rls.update(x, y[k])
        els.update(x, y[k])
    # Analytic RLS asymptote for a is biased upwards by the MA term; ELS is consistent.
    assert abs(rls.theta[0] - a) > 0.05
    assert abs(els.theta[0] - a) < 0.3 * abs(rls.theta[0] - a)
    assert abs(els.theta[1] - b) < 0.05
    assert abs(els.theta[2] - c) < 0.05


def test_exponential_windup_and_directional_bounded():
    """Constant regressor (no excitation): eq. 3.58 grows P as lam^-k, directional stays put."""
    lam = 0.99
    x = np.array([0.0, 0.0, 1.0])
    ex = MisoEstimator(3, ElsConfig(lam=lam, nc=0, forgetting="exponential", reset_cond=0))
    df = MisoEstimator(3, ElsConfig(lam=lam, nc=0, forgetting="directional", reset_cond=0))
    th = MisoEstimator(3, ElsConfig(lam=lam, nc=0, forgetting="directional_thesis", reset_cond=0))
    for _ in range(1000):
        for est in (ex, df, th):
            est.update(x, 1.0)
    # unexcited diagonal entries: p0 / lam^1000
    assert ex.P[0, 0] == pytest.approx(5000.0 / lam ** 1000, rel=1e-9)
    assert df.P[0, 0] == pytest.approx(5000.0) and th.P[0, 0] == pytest.approx(5000.0, rel=1e-6)
    # along the repeated direction phi'P phi -> (1 - lam)/lam (Bittanti form's fixed point)
    assert float(x @ df.P @ x) == pytest.approx((1 - lam) / lam, rel=1e-3)


def test_conditional_updating_skips_unexcited_data():
    est = MisoEstimator(2, ElsConfig(lam=0.99, nc=0, conditional=True, forgetting="exponential"))
    for k in range(200):
        est.update(np.array([np.sin(0.3 * k), 1.0]), 2.0 * np.sin(0.3 * k) + 1.0)
    n0, s0 = est.n_updates, est.n_skipped
    P0 = est.P.copy()
    for _ in range(500):
        est.update(np.array([0.0, 1e-3]), 1e-3)      # phi'P phi << 2(1 - lam)
    assert est.n_updates == n0 and est.n_skipped == s0 + 500
    np.testing.assert_array_equal(est.P, P0)
    np.testing.assert_allclose(est.theta, [2.0, 1.0], atol=1e-4)


def test_reset_when_ill_conditioned():
    # lam = 1: P shrinks along the repeated regressor, so cond(P) grows as k; + 10 I caps it.
    est = MisoEstimator(3, ElsConfig(lam=1.0, nc=0, forgetting="exponential", reset_cond=0.5e6,
                                     check_every=1))
    for _ in range(2000):
        est.update(np.array([0.0, 0.0, 1.0]), 1.0)
    assert est.n_resets > 0 and est.cond <= 0.5e6 * 1.01


def test_divergence_is_detected_and_nothing_non_finite_escapes():
    est = MisoEstimator(2, ElsConfig(lam=0.5, nc=2, forgetting="exponential", reset_cond=0))
    for _ in range(3000):  # lam = 0.5 and no excitation: P overflows within ~1000 steps
        est.update(np.array([0.0, 1.0]), 1.0)
        assert np.isfinite(est.theta).all() and np.isfinite(est.P).all()
    assert est.n_divergences > 0
    assert est.update(np.array([np.nan, 1.0]), 1.0) != est.update(np.array([np.nan, 1.0]), 1.0)
    assert est.n_rejected == 2


def test_warm_start_roundtrip():
    X, Y, theta = _arx_data(200)
    est = MisoEstimator(4, ElsConfig(nc=2))
    for x, y in zip(X, Y):
        est.update(x, y)
    import json
    d = json.loads(json.dumps(est.to_dict()))
    est2 = MisoEstimator.from_dict(d)
    np.testing.assert_array_equal(est2.theta, est.theta)
    np.testing.assert_allclose(est2.P, est.P)
    assert est2.predict(X[0]) == est.predict(X[0])


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.lists(finite, min_size=4, max_size=4), finite), min_size=1, max_size=60),
       st.sampled_from(FORGETTING_MODES), st.booleans(), st.sampled_from([0.9, 0.99, 1.0]))
def test_P_stays_symmetric_positive_definite(data, mode, conditional, lam):
    est = MisoEstimator(4, ElsConfig(lam=lam, nc=2, forgetting=mode, conditional=conditional,
                                     check_every=1))
    for x, y in data:
        est.update(np.array(x), y)
        assert np.isfinite(est.theta).all() and np.isfinite(est.P).all()
        np.testing.assert_array_equal(est.P, est.P.T)
        assert np.linalg.eigvalsh(est.P)[0] > 0.0


@pytest.mark.parametrize("mode", FORGETTING_MODES)
def test_tiny_regressor_is_a_regressor(mode):
    """A regressor so small that (phi'phi)^2 underflows (a tiny residual carried into the ELS
    noise columns; hypothesis found it) updates like any other: eq. 3.62 used to divide by
    zero, the directional form to overflow in (1 - lam)/r (a needless divergence reset)."""
    est = MisoEstimator(4, ElsConfig(nc=2, forgetting=mode, check_every=1))
    for x, y in [([0.0] * 4, 1e-170), ([1e-100, 0.0, 0.0, 0.0], 1.0), ([0.0] * 4, 1e-165),
                 ([1e-160, 1e-161, 0.0, 0.0], 1e-160), ([1e-157, 0.0, 0.0, 0.0], 1.0),
                 ([1.0, 2.0, 3.0, 4.0], 1.0)]:
        assert math.isfinite(est.update(np.array(x), y))
        assert np.isfinite(est.P).all() and np.linalg.eigvalsh(est.P)[0] > 0.0
        np.testing.assert_array_equal(est.P, est.P.T)
    assert est.n_divergences == 0


@pytest.mark.parametrize("mode", FORGETTING_MODES)
@pytest.mark.parametrize("conditional", [False, True])
def test_bank_is_its_members_bit_for_bit(mode, conditional):
    """MisoBank (the lateral estimators as one stacked update) leaves each member exactly where
    its own update would, on good data and through rejected, unexcited and tiny points."""
    rng = np.random.default_rng(7)
    cfg = ElsConfig(lam=0.99, nc=5, forgetting=mode, conditional=conditional)
    solo = [MisoEstimator(7, cfg) for _ in range(3)]
    banked = [MisoEstimator(7, cfg) for _ in range(3)]
    bank = MisoBank()
    X = rng.normal(size=(400, 7)) * rng.choice([1e-3, 1.0, 1e3], size=(400, 1))
    Y = X @ rng.normal(size=(3, 7)).T + 0.1 * rng.normal(size=(400, 3))
    X[50], Y[60, 1], X[100:160], X[200], X[201] = np.nan, np.inf, X[100], 0.0, 1e-200
    for x, ys in zip(X, Y):
        for est, y in zip(solo, ys):
            est.update(x, y)
        bank.update(banked, x, list(ys))
    for a, b in zip(solo, banked):
        for name in ("theta", "P", "eps"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert (a.n_updates, a.n_skipped, a.n_rejected, a.n_resets, a.n_divergences, a.status, a.resid_var) \
            == (b.n_updates, b.n_skipped, b.n_rejected, b.n_resets, b.n_divergences, b.status, b.resid_var)
    assert solo[0].n_updates > 300
