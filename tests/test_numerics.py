"""The numerical core (docs/controllers.md#the-bem-solver, #the-damped-inverse) against scipy."""

import math

import numpy as np
import pytest
from scipy.optimize import root

from eic_drake.numerics import broyden_solve, damped_divide, damped_right_inverse, damped_solve


def test_scalar_secant_matches_scipy_root():
    f = lambda x: math.sin(x) + 0.3 * x - 0.4  # noqa: E731
    r = broyden_solve(f, 0.0, None, step_tolerance=1e-12)
    ref = root(lambda x: [f(x[0])], [0.0]).x[0]
    assert r.converged and isinstance(r.x, float)
    assert r.x == pytest.approx(ref, abs=1e-10)
    assert r.jacobian == pytest.approx(math.cos(r.x) + 0.3, rel=1e-4)   # the secant slope is f'


def test_vector_broyden_matches_scipy_root_and_warm_starts_cheaply():
    A = np.array([[3.0, 0.5, 0.0], [0.2, 2.0, 0.3], [0.0, -0.4, 1.5]])

    def f(x):
        return A @ x + 0.2 * np.sin(x) - np.array([1.0, -0.5, 0.25])

    r = broyden_solve(f, np.zeros(3), None, step_tolerance=1e-12)
    ref = root(f, np.zeros(3)).x
    assert r.converged
    np.testing.assert_allclose(r.x, ref, atol=1e-10)
    # warm start at the solution with the final Jacobian: accepted after one evaluation
    calls = []
    warm = broyden_solve(lambda x: calls.append(1) or f(x), r.x, r.jacobian, step_tolerance=1e-8)
    assert warm.converged and warm.iterations == 1 and len(calls) == 1


def test_failure_returns_the_warm_start_and_never_nan():
    r = broyden_solve(lambda x: x * x + 1.0, 0.3, 1.0)           # no real root
    assert not r.converged and r.x == 0.3
    v = broyden_solve(lambda x: np.full(2, np.nan), np.ones(2), None)
    assert not v.converged and np.array_equal(v.x, np.ones(2))


def test_damped_solve_is_exact_away_from_rank_loss_and_bounded_near_it():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(2, 3))
    rhs = rng.normal(size=2)
    x, sigma, damped = damped_solve(M, rhs, 1e-6)
    np.testing.assert_allclose(x, np.linalg.pinv(M) @ rhs, atol=1e-12)
    assert not damped and sigma == pytest.approx(np.linalg.svd(M, compute_uv=False)[-1])
    S = np.array([[1.0, 2.0], [1.0, 2.0 + 1e-12]])                  # numerically singular, square
    x, sigma, damped = damped_solve(S, np.array([1.0, -1.0]), 1e-3)
    assert damped and np.all(np.isfinite(x)) and np.abs(x).max() <= np.sqrt(2) / (2 * np.sqrt(1e-6 - sigma ** 2))
    x, s, d = damped_divide(1e-9, 2.0, 1e-3)
    assert d and x == pytest.approx(2.0 * 1e-9 / 1e-6)
    Ainv, sigma, damped = damped_right_inverse(np.array([[1e-9, 0.0]]), 1e-3)
    assert damped and sigma < 1e-8 and np.abs(Ainv).max() < 1e-2
