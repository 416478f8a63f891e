"""The library's numerical core: one warm-started secant/Broyden root finder and one damped inverse.

Every BEM of the library (:mod:`eic_drake.bem`, the EIC family, the CEIC levels, the LQR's
comparison BEM) is found by :func:`broyden_solve`, and every inverse that may lose rank
(``D_ua`` of EIC/NEIC, ``D_ua^u`` of PEIC, ``B_a^(i)`` and ``B^(k+1)`` of CEIC) goes through
:func:`damped_solve` (or its scalar form :func:`damped_divide`). See
docs/controllers.md#the-bem-solver and docs/controllers.md#the-damped-inverse.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np


class Root(NamedTuple):
    """Outcome of :func:`broyden_solve`.

    Attributes
    ----------
    x : float or (s,) ndarray
        The root (the warm start when the iteration failed).
    residual : float
        ``max |f|`` at the last evaluated iterate (on convergence the iterate before the
        final, sub-tolerance step: an upper bound of the residual at ``x``).
    converged : bool
        Whether a step fell below the tolerance with finite values.
    iterations : int
        Steps taken (``max_iterations`` on failure).
    jacobian : float or (s, s) ndarray
        The final slope / Jacobian estimate (NaN if it became non-finite), the warm start of
        the next solve.
    """

    x: object
    residual: float
    converged: bool
    iterations: int
    jacobian: object


def broyden_solve(fun: Callable, x0, jacobian0=None, max_iterations: int = 10, step_tolerance: float = 1e-4,
                  max_step: float = 0.5, fd_step: float = 1e-6) -> Root:
    """Warm-started quasi-Newton solve of ``f(x) = 0``: the secant method for a scalar, Broyden's rank-one update otherwise.

    Starting from ``x0`` and ``jacobian0`` (a forward-difference Jacobian when missing,
    non-finite or singular), each iteration takes ``Δ = −J⁻¹ f(x)`` (norm clipped to
    ``max_step``); a step shorter than ``step_tolerance`` is accepted without a further
    evaluation (its error is second order in the step), otherwise ``f`` is evaluated at
    ``x + Δ`` and ``J ← J + (Δf − J Δ) Δᵀ / ΔᵀΔ``. A singular ``J`` is refreshed by finite
    differences once; halfway through the iterations a stale ``J`` is refreshed too. See
    docs/controllers.md#the-bem-solver.

    A Python ``float`` ``x0`` selects the scalar path (``fun(float) -> float``, no arrays:
    a warm-started control step costs two evaluations and a few microseconds); an array
    selects the vector path (``fun(ndarray) -> ndarray`` of the same size).

    Parameters
    ----------
    fun : callable
        ``f``; a float function for a float ``x0``.
    x0 : float or array_like
        Warm start.
    jacobian0 : float or array_like, optional
        Warm-start slope / Jacobian.
    max_iterations : int
        Steps at most (each one evaluation of ``f``).
    step_tolerance : float
        Converged when the step norm is below this.
    max_step : float
        Largest step norm per iteration.
    fd_step : float
        Forward-difference step of a fresh Jacobian.

    Returns
    -------
    Root
        Never non-finite ``x``: on failure ``x`` is the warm start and ``converged`` False.
    """
    if isinstance(x0, float):
        return _secant(fun, x0, jacobian0, max_iterations, step_tolerance, max_step, fd_step)
    return _broyden(fun, np.array(x0, float).reshape(-1), jacobian0, max_iterations, step_tolerance, max_step,
                    fd_step)


def _secant(f, x0: float, j, max_iterations, tol, max_step, h) -> Root:
    """The scalar path of :func:`broyden_solve` (floats only)."""
    x = x0
    g = f(x)
    refreshed = False
    if j is None or not math.isfinite(j) or j == 0.0:
        j = (f(x + h) - g) / h
        refreshed = True
    for it in range(1, max_iterations + 1):
        if not (math.isfinite(g) and math.isfinite(j)):
            break
        if j == 0.0:
            if refreshed:
                break
            j = (f(x + h) - g) / h
            refreshed = True
            continue
        step = -g / j
        norm = abs(step)
        if norm > max_step:
            step = math.copysign(max_step, step)
        x_new = x + step
        if norm < tol:
            return Root(x_new, abs(g), True, it, j)
        g_new = f(x_new)
        j = (g_new - g) / step
        x, g = x_new, g_new
        if it == max_iterations // 2 and not refreshed:
            j = (f(x + h) - g) / h
            refreshed = True
    return Root(x0, abs(g) if math.isfinite(g) else math.inf, False, max_iterations,
                j if math.isfinite(j) else math.nan)


def _broyden(f, x0: np.ndarray, J, max_iterations, tol, max_step, h) -> Root:
    """The vector path of :func:`broyden_solve`."""
    s = x0.size

    def fd(x, g):
        out = np.empty((s, s))
        for k in range(s):
            xp = x.copy()
            xp[k] += h
            out[:, k] = (f(xp) - g) / h
        return out

    x = x0.copy()
    g = f(x)
    J = None if J is None else np.array(J, float).reshape(s, s)
    refreshed = False
    if J is None or not np.all(np.isfinite(J)) or abs(np.linalg.det(J)) < 1e-14:
        J = fd(x, g)
        refreshed = True
    for it in range(1, max_iterations + 1):
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(J))):
            break
        try:
            step = -np.linalg.solve(J, g)
        except np.linalg.LinAlgError:
            step = None
        if step is None or not np.all(np.isfinite(step)):
            if refreshed:
                break
            J = fd(x, g)
            refreshed = True
            continue
        norm = float(np.linalg.norm(step))
        if norm > max_step:
            step *= max_step / norm
        x_new = x + step
        if norm < tol:
            return Root(x_new, float(np.abs(g).max()), True, it, J)
        g_new = f(x_new)
        J = J + np.outer(g_new - g - J @ step, step) / float(step @ step)
        x, g = x_new, g_new
        if it == max_iterations // 2 and not refreshed:
            J = fd(x, g)
            refreshed = True
    residual = float(np.abs(g).max()) if np.all(np.isfinite(g)) else math.inf
    return Root(x0, residual, False, max_iterations, J if np.all(np.isfinite(J)) else np.full((s, s), np.nan))


def damped_divide(d: float, rhs, tolerance: float):
    """Scalar damped inverse: ``rhs / d`` when ``|d| ≥ tolerance``, else ``d rhs / tolerance²``.

    The 1 × 1 case of :func:`damped_solve` (``d / (d² + λ²)`` with ``λ² = tolerance² − d²``).

    Parameters
    ----------
    d : float
        The divisor (e.g. ``D_ua`` of the Furuta pendulum, ``B^(k+1)`` of a one-input cascade).
    rhs : float or ndarray
        The numerator.
    tolerance : float
        Damping starts when ``|d|`` falls below this.

    Returns
    -------
    x : float or ndarray
    sigma : float
        ``|d|``.
    damped : bool
    """
    s = abs(d)
    if s >= tolerance:
        return rhs / d, s, False
    return rhs * d / (tolerance * tolerance), s, True


def damped_row_solve(row, rhs: float, tolerance: float):
    """Damped right inverse of one row in floats: ``x = rowᵀ rhs / (‖row‖² + λ²)``, ``λ² = max(tolerance² − ‖row‖², 0)``.

    The 1 × c case of :func:`damped_solve` (e.g. ``D_ua`` for one unactuated coordinate).

    Parameters
    ----------
    row : sequence of float
        The row.
    rhs : float
        Right-hand side.
    tolerance : float
        Damping starts when ``‖row‖`` falls below this.

    Returns
    -------
    x : list of float
    sigma : float
        ``‖row‖``.
    damped : bool
    """
    s2 = sum(d * d for d in row)
    lam2 = max(tolerance * tolerance - s2, 0.0)
    w = rhs / (s2 + lam2)
    return [d * w for d in row], math.sqrt(s2), lam2 > 0


def damped_solve(M: np.ndarray, rhs, tolerance: float):
    """``M⁻¹ rhs`` (square), ``M⁺ rhs = Mᵀ (M Mᵀ)⁻¹ rhs`` (wide), damped when ``σ_min(M) < tolerance``.

    Damped least squares: with ``λ² = tolerance² − σ_min²`` the wide (and square) solution
    is ``Mᵀ (M Mᵀ + λ² I)⁻¹ rhs`` and the tall one ``(MᵀM + λ² I)⁻¹ Mᵀ rhs``, so the result
    stays finite and bounded by ``|rhs| / (2 λ)`` at a rank loss. See
    docs/controllers.md#the-damped-inverse.

    Parameters
    ----------
    M : (r, c) ndarray
        Square, wide (r < c) or tall.
    rhs : ndarray
        Right-hand side, ``r`` rows (``np.eye(r)`` gives the damped inverse itself).
    tolerance : float
        Damping starts when ``σ_min(M)`` falls below this.

    Returns
    -------
    x : ndarray
    sigma_min : float
    damped : bool
    """
    r, c = M.shape
    if r == 1 and c == 1:
        return damped_divide(float(M[0, 0]), rhs, tolerance)
    if r == 1:
        s2 = float(M[0] @ M[0])
        s = math.sqrt(s2)
        lam2 = max(tolerance * tolerance - s2, 0.0)
        return M.T @ (np.asarray(rhs, float) / (s2 + lam2)), s, lam2 > 0
    sv = np.linalg.svd(M, compute_uv=False)
    s = float(sv[-1]) if sv.size else 0.0
    lam2 = max(tolerance * tolerance - s * s, 0.0)
    if lam2 == 0.0:
        if r == c:
            return np.linalg.solve(M, rhs), s, False
        if r < c:
            return M.T @ np.linalg.solve(M @ M.T, rhs), s, False
        return np.linalg.lstsq(M, rhs, rcond=None)[0], s, False
    if r <= c:
        return M.T @ np.linalg.solve(M @ M.T + lam2 * np.eye(r), rhs), s, True
    return np.linalg.solve(M.T @ M + lam2 * np.eye(c), M.T @ rhs), s, True


def damped_right_inverse(A: np.ndarray, tolerance: float):
    """The damped right inverse ``Aᵀ (A Aᵀ + λ² I)⁻¹`` of a wide matrix: :func:`damped_solve` with ``rhs = I``.

    Parameters
    ----------
    A : (m, n) ndarray
        A wide matrix (m ≤ n), e.g. ``D_ua``.
    tolerance : float
        Damping starts when ``σ_min(A)`` falls below this.

    Returns
    -------
    A_inv : (n, m) ndarray
    sigma_min : float
    damped : bool
    """
    return damped_solve(np.asarray(A, float), np.eye(A.shape[0]), tolerance)
