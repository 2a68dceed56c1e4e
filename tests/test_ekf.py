"""EKF of eq. (32)-(33) against closed-form least squares, and its boundedness."""

import numpy as np

from ioc_mujoco.paper.ekf import bound_trace, ekf_update


def run_ekf(H, y, w0, p, r, q=0.0, eta=1.0, trace_max=np.inf):
    w1, w2 = w0
    p11, p12, p22 = p, 0.0, p
    for (h1, h2), yk in zip(H, y, strict=True):
        e = yk - (w1 * h1 + w2 * h2)
        w1, w2, p11, p12, p22, _, _ = ekf_update(w1, w2, p11, p12, p22, h1, h2, e, eta, q, r)
        p11, p12, p22, _ = bound_trace(p11, p12, p22, p, trace_max)
    return np.array([w1, w2]), np.array([[p11, p12], [p12, p22]])


def test_equals_regularized_least_squares():
    rng = np.random.default_rng(0)
    x = rng.normal(size=300)
    H = np.column_stack([np.tanh(x), np.ones_like(x)])  # [S(chi), 1], as in eq. (37)
    y = H @ np.array([0.7, -0.3]) + 0.05 * rng.normal(size=300)
    w0, p, r = np.array([0.2, 0.1]), 3.0, 0.5
    w, P = run_ekf(H, y, w0, p, r)
    closed = np.linalg.solve(H.T @ H / r + np.eye(2) / p, H.T @ y / r + w0 / p)
    np.testing.assert_allclose(w, closed, rtol=1e-10)
    np.testing.assert_allclose(P, np.linalg.inv(H.T @ H / r + np.eye(2) / p), rtol=1e-9)


def test_vectorized_matches_scalar():
    rng = np.random.default_rng(1)
    args = rng.normal(size=(11, 5))
    args[2:5] = np.abs(args[2:5]) + 1  # p11, p12, p22 with a positive definite P
    args[3] = 0.1
    args[10] = np.abs(args[10]) + 0.1  # r
    vec = ekf_update(*args)
    for b in range(5):
        scal = ekf_update(*[float(a[b]) for a in args])
        np.testing.assert_allclose([v[b] for v in vec], scal, rtol=1e-14)


def test_P_stays_symmetric_positive_and_bounded_without_excitation():
    # A constant regressor excites one direction only; Q makes the other grow without the bound.
    H = np.tile([0.5, 1.0], (20000, 1))
    y = np.zeros(20000)
    _, P_free = run_ekf(H, y, (0, 0), p=1e4, r=1e4, q=5e3)
    assert np.trace(P_free) > 1e7  # unbounded growth, ~q per step
    _, P = run_ekf(H, y, (0, 0), p=1e4, r=1e4, q=5e3, trace_max=1e6)
    assert np.trace(P) <= 1e6
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_trace_reset_restores_P0():
    p11, p12, p22, reset = bound_trace(9.0, 2.0, 5.0, 1.0, 10.0)
    assert reset and (p11, p12, p22) == (1.0, 0.0, 1.0)
    p11, p12, p22, reset = bound_trace(4.0, 2.0, 5.0, 1.0, 10.0)
    assert not reset and (p11, p12, p22) == (4.0, 2.0, 5.0)
