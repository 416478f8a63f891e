"""Balance equilibrium manifold (BEM) solver (docs/controllers.md#the-bem; paper 000 eqs. 4 and 17).

The BEM point ``q_u^e`` solves

    Γ0(q_u) = D_ua(q_a, q_u) v_ext + H_u(q_a, q_u, q̇_a, q̇_u = 0) = 0,

the unactuated rows of the dynamics under the tracking acceleration ``q̈_a = v_ext`` with
the unactuated coordinates at rest (for a learned model the residual is evaluated at
``q̈ = [v_ext; 0]``, paper eq. 17). :func:`solve_bem` runs a warm-started Newton iteration
(:func:`eic_drake.numerics.broyden_solve`; ``Γ0`` is square, m × m) with a forward-difference
Jacobian, a step limit, a bounded
iteration count and a convergence flag. It never returns a non-finite value: on failure
it returns the warm start (the last good value) with ``converged = False``.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np
from pydrake.multibody.tree import MultibodyForces

from .dynamics import DynamicsModel, MultibodyDynamics
from .numerics import broyden_solve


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


class Gamma:
    """``Γ0`` at fixed ``(q_a, q̇_a, v_ext)`` as a function of ``q_u`` (see docs/controllers.md#the-bem).

    :meth:`bind` computes the plant-coordinate velocity, acceleration and actuated part of
    the configuration once per control step; an evaluation then only maps ``q_u`` and runs
    the model's inverse dynamics. For a ``MultibodyPlant`` model with a ``plant_context``
    (the controller's own, :meth:`~eic_drake.controllers.base.ControllerBase.plant_context`)
    the velocities are set once per :meth:`bind` and a candidate sets only the positions;
    :meth:`scalar` is the float path for m = 1.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.
    plant_context : Context, optional
        A context of ``model.plant`` this object may overwrite (multibody models only).
    """

    def __init__(self, model: DynamicsModel, plant_context=None):
        n, m = model.n, model.m
        c = model.coordinates
        self.model, self.n, self.m = model, n, m
        self.c = c
        Ti = c.T_inv
        self.Tu = Ti[:, n:]
        self.Tu0 = Ti[:, n].copy()
        self.rows = Ti[:, n:].T             # unactuated rows of T⁻ᵀ τ_p
        self.row0 = self.rows[0].copy()
        self._z = np.zeros(n + m)
        self.evaluations = 0
        self._fast = isinstance(model, MultibodyDynamics) and model.plain and plant_context is not None
        if self._fast:
            self.plant, self.ctx = model.plant, plant_context
            self.forces = MultibodyForces(model.plant)

    def bind(self, q_a, qdot_a, v_ext):
        """Fix ``(q_a, q̇_a, v_ext)`` for the following evaluations.

        Parameters
        ----------
        q_a, qdot_a, v_ext : (n,) array_like
            Actuated positions, the velocities of the centrifugal terms, the tracking acceleration.
        """
        n, c, z = self.n, self.c, self._z
        q = z.copy()
        q[:n] = q_a
        v = z.copy()
        v[:n] = qdot_a
        vdot = z.copy()
        vdot[:n] = v_ext
        self.q_p0 = c.to_plant(q)           # q_p = q_p0 + T⁻¹[:, n:] q_u
        self.v_p = c.to_plant(v)
        self.vdot_p = c.to_plant(vdot)
        self.v_ext = np.asarray(v_ext, float)
        if self._fast:
            self.plant.SetVelocities(self.ctx, self.v_p)
            self.damping_force = self.model.damping * self.v_p
        return self

    def _force(self, q_p):
        if self._fast:
            plant, ctx = self.plant, self.ctx
            plant.SetPositions(ctx, q_p)
            return plant.CalcInverseDynamics(ctx, self.vdot_p, self.forces) \
                - plant.CalcGravityGeneralizedForces(ctx) + self.damping_force
        return self.model.plant_generalized_force(q_p, self.v_p, self.vdot_p)

    def __call__(self, q_u):
        """``Γ0(q_u)`` (m,).

        Parameters
        ----------
        q_u : (m,) ndarray
            Candidate unactuated positions.
        """
        self.evaluations += 1
        return self.rows @ self._force(self.q_p0 + self.Tu @ q_u)

    def scalar(self, x: float) -> float:
        """``Γ0`` for m = 1 at a float candidate.

        Parameters
        ----------
        x : float
            Candidate unactuated position.
        """
        self.evaluations += 1
        return float(self.row0 @ self._force(self.q_p0 + self.Tu0 * x))

    def jacobian(self, q_u, g, fd_step):
        """Forward-difference ``∂Γ0/∂q_u`` at ``q_u`` where ``Γ0 = g``.

        Parameters
        ----------
        q_u : (m,) array_like
            The point.
        g : (m,) ndarray
            ``Γ0(q_u)``.
        fd_step : float
            Step.
        """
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
    return Gamma(model).bind(q_a, qdot_a, v_ext)(np.asarray(q_u, float))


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
    gamma = Gamma(model).bind(q_a, qdot_a, v_ext)
    return gamma.jacobian(q_u, gamma(q_u), fd_step)


def solve_bem(model: DynamicsModel, q_a, qdot_a, v_ext, q_u0, jacobian0=None, max_iterations: int = 10,
              step_tolerance: float = 2e-5, max_step: float = 0.5, fd_step: float = 1e-6,
              gamma: Optional[Gamma] = None) -> BemResult:
    """Warm-started quasi-Newton solve of ``Γ0(q_u) = 0`` (:func:`eic_drake.numerics.broyden_solve`).

    The iteration starts from ``q_u0`` (the previous solution, or an extrapolation of it)
    and the previous Jacobian ``jacobian0`` (a forward-difference Jacobian when none is
    given or it is singular) and updates the Jacobian by Broyden's rank-one secant rule
    (the secant method for m = 1, in floats), so a warm-started control step costs two or
    three evaluations of ``Γ0``. See docs/controllers.md#the-bem-solver.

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
    gamma : Gamma, optional
        A reusable :class:`Gamma` of ``model`` (a controller's, with its plant context).

    Returns
    -------
    BemResult
        ``q_u`` is the warm start when the iteration fails (non-finite values, singular
        Jacobian or no convergence); ``converged`` says which.
    """
    gamma = (Gamma(model) if gamma is None else gamma).bind(q_a, qdot_a, v_ext)
    x0 = np.array(q_u0, float).reshape(-1)
    m = x0.size
    if m == 1:
        j0 = None if jacobian0 is None else float(np.ravel(jacobian0)[0])
        r = broyden_solve(gamma.scalar, float(x0[0]), j0, max_iterations, step_tolerance, max_step, fd_step)
        return BemResult(np.array([r.x]), r.residual, r.converged, r.iterations, np.array([[r.jacobian]]))
    r = broyden_solve(gamma, x0, jacobian0, max_iterations, step_tolerance, max_step, fd_step)
    return BemResult(r.x, r.residual, r.converged, r.iterations, r.jacobian)
