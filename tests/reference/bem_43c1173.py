"""Balance equilibrium manifold (BEM) solver (docs/controllers.md; paper 000 eqs. 4 and 17).

The BEM point ``q_u^e`` solves

    Γ0(q_u) = D_ua(q_a, q_u) v_ext + H_u(q_a, q_u, q̇_a, q̇_u = 0) = 0,

the unactuated rows of the dynamics under the tracking acceleration ``q̈_a = v_ext`` with
the unactuated coordinates at rest (for a learned model the residual is evaluated at
``q̈ = [v_ext; 0]``, paper eq. 17). :func:`solve_bem` runs a warm-started Newton iteration
(Gauss–Newton / least squares when ``Γ0`` has more rows than unknowns is not needed here:
``Γ0`` is square, m × m) with a forward-difference Jacobian, a step limit, a bounded
iteration count and a convergence flag. It never returns a non-finite value: on failure
it returns the warm start (the last good value) with ``converged = False``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from eic_drake.dynamics import DynamicsModel


@dataclasses.dataclass
class BemResult:
    """Outcome of one BEM solve.

    ``jacobian`` is the final estimate of ``∂Γ0/∂q_u``, the warm start of the next solve.

    Attributes
    ----------
    q_u : (m,) ndarray
        The BEM point ``q_u^e`` (controller coordinates), or the warm start on failure.
    residual : float
        ``max |Γ0|`` at the last evaluated iterate: on convergence, the iterate before the
        final (sub-tolerance) step, so an upper bound of the residual at ``q_u``.
    converged : bool
        Whether the step fell below the tolerance with finite values.
    iterations : int
        Iterations (steps) taken.
    jacobian : (m, m) ndarray
        The final Jacobian estimate.
    """

    q_u: np.ndarray
    residual: float
    converged: bool
    iterations: int
    jacobian: np.ndarray


class _Gamma:
    """``Γ0`` at fixed ``(q_a, q̇_a, v_ext)`` as a function of ``q_u``.

    Plant-coordinate velocity, acceleration and the actuated part of the configuration are
    computed once; each evaluation only maps ``q_u`` and runs the model's inverse dynamics.
    """

    def __init__(self, model: DynamicsModel, q_a, qdot_a, v_ext):
        n, m = model.n, model.m
        c = model.coordinates
        self.model, self.n = model, n
        q = np.zeros(n + m)
        q[:n] = q_a
        v = np.zeros(n + m)
        v[:n] = qdot_a
        vdot = np.zeros(n + m)
        vdot[:n] = v_ext
        self.q_p0 = c.to_plant(q)           # q_p = q_p0 + T⁻¹[:, n:] q_u
        self.v_p = c.to_plant(v)
        self.vdot_p = c.to_plant(vdot)
        Ti = c.T_inv
        self.Tu = Ti[:, n:]
        self.rows = Ti[:, n:].T             # unactuated rows of T⁻ᵀ τ_p
        self.v_ext = np.asarray(v_ext, float)
        self.evaluations = 0

    def __call__(self, q_u):
        self.evaluations += 1
        tau_p = self.model.plant_generalized_force(self.q_p0 + self.Tu @ q_u, self.v_p, self.vdot_p)
        return self.rows @ tau_p

    def jacobian(self, q_u, g, fd_step):
        x = np.array(q_u, float)
        J = np.empty((x.size, x.size))
        for j in range(x.size):
            xp = x.copy()
            xp[j] += fd_step
            J[:, j] = (self(xp) - g) / fd_step
        return J


def bem_residual(model: DynamicsModel, q_a, q_u, qdot_a, v_ext):
    """``Γ0(q_u)`` for a model (controller coordinates).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.
    q_a : (n,) array_like
        Actuated positions.
    q_u : (m,) array_like
        Candidate unactuated positions.
    qdot_a : (n,) array_like
        Actuated velocities in the centrifugal terms (``q̇_u = 0``).
    v_ext : (n,) array_like
        Tracking acceleration ``q̈_a``.

    Returns
    -------
    (m,) ndarray
    """
    return _Gamma(model, q_a, qdot_a, v_ext)(q_u)


def bem_jacobian(model: DynamicsModel, q_a, q_u, qdot_a, v_ext, fd_step: float = 1e-6):
    """Forward-difference ``∂Γ0/∂q_u`` (m × m).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.
    q_a, q_u, qdot_a, v_ext : array_like
        As :func:`bem_residual`.
    fd_step : float
        Forward-difference step (rad).
    """
    gamma = _Gamma(model, q_a, qdot_a, v_ext)
    return gamma.jacobian(q_u, gamma(q_u), fd_step)


def solve_bem(model: DynamicsModel, q_a, qdot_a, v_ext, q_u0, jacobian0=None, max_iterations: int = 10,
              step_tolerance: float = 2e-5, max_step: float = 0.5, fd_step: float = 1e-6) -> BemResult:
    """Warm-started quasi-Newton solve of ``Γ0(q_u) = 0``.

    The iteration starts from ``q_u0`` (the previous solution, or an extrapolation of it)
    and the previous Jacobian ``jacobian0`` (a forward-difference Jacobian when none is
    given or it is singular) and updates the Jacobian by Broyden's rank-one secant rule
    (the secant method for m = 1), so a warm-started control step costs two or three
    evaluations of ``Γ0``. Convergence is superlinear: the error after a step below
    ``step_tolerance`` is far below that tolerance.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.
    q_a, qdot_a : (n,) array_like
        Actuated positions and the velocities used in the centrifugal terms.
    v_ext : (n,) array_like
        Tracking acceleration.
    q_u0 : (m,) array_like
        Warm start.
    jacobian0 : (m, m) array_like, optional
        Warm-start Jacobian.
    max_iterations : int
        Iterations at most (each one evaluation of ``Γ0``).
    step_tolerance : float
        Converged when the step norm is below this (rad).
    max_step : float
        Largest step norm per iteration (rad), for robustness far from the solution.
    fd_step : float
        Forward-difference step for a fresh Jacobian.

    Returns
    -------
    BemResult
        ``q_u`` is the warm start when the iteration fails (non-finite values, singular
        Jacobian or no convergence); ``converged`` says which.
    """
    gamma = _Gamma(model, q_a, qdot_a, v_ext)
    x0 = np.array(q_u0, float).reshape(-1)
    m = x0.size
    if m == 1 and jacobian0 is not None:
        return _solve_scalar(gamma, float(x0[0]), float(np.ravel(jacobian0)[0]), max_iterations,
                             step_tolerance, max_step, fd_step)
    x = x0.copy()
    g = gamma(x)
    J = None if jacobian0 is None else np.array(jacobian0, float).reshape(m, m)
    if J is None or not np.all(np.isfinite(J)) or abs(np.linalg.det(J)) < 1e-14:
        J = gamma.jacobian(x, g, fd_step)
        refreshed = True
    else:
        refreshed = False
    scalar = m == 1
    for it in range(1, max_iterations + 1):
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(J))):
            break
        if scalar:
            j = J[0, 0]
            if j == 0.0:
                step = None
            else:
                step = np.array([-g[0] / j])
        else:
            try:
                step = -np.linalg.solve(J, g)
            except np.linalg.LinAlgError:
                step = None
        if step is None:
            if refreshed:
                break
            J = gamma.jacobian(x, g, fd_step)
            refreshed = True
            continue
        norm = abs(step[0]) if scalar else float(np.linalg.norm(step))
        if not np.isfinite(norm):
            break
        if norm > max_step:
            step *= max_step / norm
        x_new = x + step
        if norm < step_tolerance:
            return BemResult(x_new, float(np.abs(g).max()), True, it, J)
        g_new = gamma(x_new)
        # Broyden (secant) update of the Jacobian along the step.
        if scalar:
            J = np.array([[(g_new[0] - g[0]) / step[0]]])
        else:
            J = J + np.outer(g_new - g - J @ step, step) / float(step @ step)
        x, g = x_new, g_new
        if it == max_iterations // 2 and not refreshed:
            J = gamma.jacobian(x, g, fd_step)
            refreshed = True
    residual = float(np.abs(g).max()) if np.all(np.isfinite(g)) else float("inf")
    return BemResult(x0, residual, False, max_iterations,
                     J if np.all(np.isfinite(J)) else np.full((m, m), np.nan))


def _solve_scalar(gamma: _Gamma, x0: float, j: float, max_iterations: int, step_tolerance: float,
                  max_step: float, fd_step: float) -> BemResult:
    """Secant iteration for m = 1 (floats only: a warm-started step costs two evaluations)."""
    x = x0
    g = float(gamma(np.array([x]))[0])
    refreshed = False
    for it in range(1, max_iterations + 1):
        if not (math.isfinite(g) and math.isfinite(j)):
            break
        if j == 0.0:
            if refreshed:
                break
            j = (float(gamma(np.array([x + fd_step]))[0]) - g) / fd_step
            refreshed = True
            continue
        step = -g / j
        norm = abs(step)
        if norm > max_step:
            step = math.copysign(max_step, step)
        x_new = x + step
        if norm < step_tolerance:
            # Superlinear convergence: the step is the error estimate; accept it without a
            # further evaluation (the residual reported is the one before this last step).
            return BemResult(np.array([x_new]), abs(g), True, it, np.array([[j]]))
        g_new = float(gamma(np.array([x_new]))[0])
        j = (g_new - g) / step
        x, g = x_new, g_new
    return BemResult(np.array([x0]), abs(g) if math.isfinite(g) else float("inf"), False, max_iterations,
                     np.array([[j if math.isfinite(j) else np.nan]]))
