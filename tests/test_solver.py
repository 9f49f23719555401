"""The one least-squares engine (core.solver) on problems with a closed-form answer.

A linear loop g(phi, theta) = A(theta) phi: NLS must give the ordinary least-squares
solution and covariance sigma^2 (A^T A)^-1; a prior must give the ridge (MAP) solution and
its posterior covariance; joint noise must be propagated as the effective variance.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from planecal.core.solver import LoopProblem, solve


def _linear(m: int, N: int, rng: np.random.Generator):
    A = rng.normal(size=(m, N))

    def g(phi, theta):  # theta (m, 1) scales each row: dg/dtheta = A phi
        rows = A * (1.0 + theta[:, :1])
        return (rows @ phi)[:, None], rows[:, None, :], (A @ phi)[:, None, None]

    return A, g


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.integers(3, 6))
def test_nls_is_ordinary_least_squares(seed, N):
    rng = np.random.default_rng(seed)
    m = 4 * N
    A, g = _linear(m, N, rng)
    y = rng.normal(size=m)
    pb = LoopProblem(g=g, phi_bar=np.zeros(N), free=np.arange(N), theta_bar=np.zeros((m, 1)),
                     y_bar=y[:, None], sigma_theta=np.zeros(1), sigma_y=np.array([0.5]),
                     prior_std=np.full(N, np.inf))
    sol = solve(pb)
    ref = np.linalg.lstsq(A, y, rcond=None)[0]
    assert sol.converged
    assert np.allclose(sol.phi, ref, atol=1e-9)
    assert np.allclose(sol.covariance, 0.25 * np.linalg.inv(A.T @ A), rtol=1e-8)
    r = y - A @ ref
    assert np.isclose(sol.chi2, r @ r / 0.25, rtol=1e-8)


def test_prior_gives_the_map_solution():
    rng = np.random.default_rng(1)
    m, N = 30, 4
    A, g = _linear(m, N, rng)
    y = rng.normal(size=m)
    phi_bar = rng.normal(size=N)
    s_y, s_p = 0.3, np.array([0.1, 1.0, np.inf, 0.5])
    pb = LoopProblem(g=g, phi_bar=phi_bar, free=np.arange(N), theta_bar=np.zeros((m, 1)),
                     y_bar=y[:, None], sigma_theta=np.zeros(1), sigma_y=np.array([s_y]),
                     prior_std=s_p)
    sol = solve(pb)
    P = np.diag(np.where(np.isfinite(s_p), 1.0 / s_p**2, 0.0))
    H = A.T @ A / s_y**2 + P
    ref = np.linalg.solve(H, A.T @ y / s_y**2 + P @ phi_bar)
    assert np.allclose(sol.phi, ref, atol=1e-9)
    assert np.allclose(sol.covariance, np.linalg.inv(H), rtol=1e-7)


def test_joint_noise_is_the_effective_variance():
    """g is linear in theta here, so eliminating the corrected joints exactly leaves the
    effective-variance objective sum (y_i - c_i)^2 / (s_y^2 + c_i^2 s_t^2), c_i = a_i phi:
    the Gauss-Helmert solution is its minimum."""
    rng = np.random.default_rng(2)
    m, N = 40, 3
    A, g = _linear(m, N, rng)
    phi_true = rng.normal(size=N)
    y = A @ phi_true + rng.normal(scale=0.05, size=m)
    s_y, s_t = 0.05, 0.2
    pb = LoopProblem(g=g, phi_bar=np.zeros(N), free=np.arange(N), theta_bar=np.zeros((m, 1)),
                     y_bar=y[:, None], sigma_theta=np.array([s_t]), sigma_y=np.array([s_y]),
                     prior_std=np.full(N, np.inf))
    sol = solve(pb)

    def objective(phi):
        c = A @ phi
        return np.sum((y - c) ** 2 / (s_y**2 + c**2 * s_t**2))

    ref = minimize(objective, sol.phi + 0.05, method="BFGS", options={"gtol": 1e-12}).x
    assert sol.converged
    assert np.allclose(sol.phi, ref, atol=1e-6)
    assert np.isclose(sol.chi2, objective(sol.phi), rtol=1e-6)


def test_singular_vectors_have_one_sign():
    """``signed_rows``: each right singular vector with its largest entry positive, so the SVD
    of a matrix and of its triangular factor (or of -A) give the same vectors."""
    from planecal.core.solver import signed_rows, svd_values_vectors

    rng = np.random.default_rng(2)
    A = rng.normal(size=(300, 7))
    R = np.linalg.qr(A, mode="r")
    s1, v1 = svd_values_vectors(A)
    s2, v2 = svd_values_vectors(R)
    s3, v3 = svd_values_vectors(-A)
    np.testing.assert_allclose(s2, s1, rtol=1e-12)
    np.testing.assert_allclose(v2, v1, atol=1e-10)
    np.testing.assert_allclose(v3, v1, atol=1e-10)
    lead = v1[np.arange(7), np.argmax(np.abs(v1), axis=1)]
    assert np.all(lead > 0)
    assert np.array_equal(signed_rows(v1), v1) and signed_rows(np.zeros((0, 7))).shape == (0, 7)
