"""LQR tracking baseline: a discrete LQR on the linearised upright plant.

Design (:func:`design_lqr`): with the controller's model ``D(q) q̈ + H(q, q̇) = [I; 0] τ``
and its input map ``τ_a = g ⊙ u − c ⊙ q̇_a`` (a DC motor's, or the identity), the
continuous dynamics ``ẋ = f(x, u)``, ``x = [q; q̇]`` (controller coordinates), are
linearised by central differences at the upright ``x* = 0`` with the input ``u*`` that
holds it (gravity of the actuated links), discretised with a zero-order hold at the control
period (``scipy.linalg.expm`` of the augmented matrix) and Drake's
``DiscreteTimeLinearQuadraticRegulator`` gives ``K``.

Law (:class:`LqrController`): tracking by the steady-state map — every upright state with
``q_u = 0`` and any actuated position is an equilibrium of the robots here (free yaw, free
cart), so the reference state is ``x_ref = [q_a^d; 0; q̇_a^d; 0]`` and

    u = u* − K (x − x_ref).

For comparison with the EIC family the diagnostics also report the BEM the EIC law would
track under the same actuated error (``v_ext = q̈_a^d − k_p1 e_a − k_d1 ė_a``), so
``metrics.json`` gives ``|q_u − q_u^e|`` for LQR runs too; it does not enter the control.
"""

from __future__ import annotations

import math
import time
from typing import Optional, Sequence

import numpy as np
import scipy.linalg
from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator
from pydrake.systems.framework import LeafSystem

from ..bem import solve_bem
from ..dynamics import DynamicsModel
from ..errors import ConfigurationError
from .base import ControllerContract, DiagnosticsLayout, StepProfiler


def _qdd(model: DynamicsModel, q, v, u):
    D, H = model.dynamics(q, v)
    n = model.n
    tau = np.zeros(n + model.m)
    tau[:n] = model.force_from_input(u, v[:n])
    return np.linalg.solve(D, tau - H)


def equilibrium_input(model: DynamicsModel) -> np.ndarray:
    """Input ``u*`` holding the upright ``q = 0, q̇ = 0`` (its actuated gravity load).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.

    Raises
    ------
    ModelError
        If the unactuated rows are not balanced at ``q = 0`` (not an equilibrium).
    """
    from ..errors import ModelError

    N = model.n + model.m
    _, H = model.dynamics(np.zeros(N), np.zeros(N))
    if np.max(np.abs(H[model.n:]), initial=0.0) > 1e-9 * max(1.0, np.abs(H).max()):
        raise ModelError(f"q = 0 is not an equilibrium of the unactuated rows (H_u = {H[model.n:].tolist()})")
    return model.input_from_force(H[:model.n], np.zeros(model.n))


def linearize_model(model: DynamicsModel, eps: float = 1e-6):
    """Continuous ``(A, B)`` of ``ẋ = f(x, u)`` at the upright (controller coordinates).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.
    eps : float
        Central-difference step.
    """
    n, N = model.n, model.n + model.m
    u0 = equilibrium_input(model)
    A = np.zeros((2 * N, 2 * N))
    B = np.zeros((2 * N, n))
    A[:N, N:] = np.eye(N)
    z = np.zeros(N)
    for j in range(N):
        dq = np.zeros(N)
        dq[j] = eps
        A[N:, j] = (_qdd(model, dq, z, u0) - _qdd(model, -dq, z, u0)) / (2 * eps)
        A[N:, N + j] = (_qdd(model, z, dq, u0) - _qdd(model, z, -dq, u0)) / (2 * eps)
    for k in range(n):
        du = np.zeros(n)
        du[k] = eps
        B[N:, k] = (_qdd(model, z, z, u0 + du) - _qdd(model, z, z, u0 - du)) / (2 * eps)
    return A, B, u0


def discretize(A, B, period: float):
    """Zero-order-hold discretisation ``(A_d, B_d)``.

    Parameters
    ----------
    A : (k, k) ndarray
        Continuous state matrix.
    B : (k, p) ndarray
        Continuous input matrix.
    period : float
        Sampling period (s).
    """
    nx, nu = B.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx] = A
    M[:nx, nx:] = B
    E = scipy.linalg.expm(M * period)
    return E[:nx, :nx], E[:nx, nx:]


def design_lqr(model: DynamicsModel, period: float, Q_diag: Sequence[float], R_diag: Sequence[float]):
    """Discrete LQR gain ``K`` (n × 2N) and ``u*`` for a model at a control period.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model (controller coordinates).
    period : float
        Control period (s).
    Q_diag : sequence of float
        State weights, ``2N`` values for ``[q; q̇]`` (controller coordinates).
    R_diag : sequence of float
        Input weights, ``n`` values (controller input units).

    Returns
    -------
    K : ndarray
    u_star : ndarray
    Ad, Bd : ndarray
        The discretised linearisation.
    """
    N = model.n + model.m
    Q = np.diag(np.asarray(Q_diag, float))
    R = np.diag(np.asarray(R_diag, float))
    if Q.shape != (2 * N, 2 * N) or np.any(np.diag(Q) < 0) or not np.all(np.isfinite(Q)):
        raise ConfigurationError(f"LQR state weights need {2 * N} non-negative values, got {list(Q_diag)}")
    if R.shape != (model.n, model.n) or np.any(np.diag(R) <= 0) or not np.all(np.isfinite(R)):
        raise ConfigurationError(f"LQR input weights need {model.n} positive values, got {list(R_diag)}")
    if not (period > 0):
        raise ConfigurationError(f"control period must be positive, got {period}")
    A, B, u0 = linearize_model(model)
    Ad, Bd = discretize(A, B, period)
    K, _ = DiscreteTimeLinearQuadraticRegulator(Ad, Bd, Q, R)
    return K, u0, Ad, Bd


class LqrController(ControllerContract, LeafSystem):
    """Discrete LQR tracking controller, periodic at ``rate`` Hz (ports as the EIC family).

    Parameters
    ----------
    model : DynamicsModel
        Model used for the design (and for the comparison BEM in the diagnostics).
    rate : float
        Control rate (Hz).
    Q_diag, R_diag : sequence of float
        LQR weights (see :func:`design_lqr`).
    bem_gains : (kp1, kd1), optional
        Tracking gains of the comparison BEM in the diagnostics (default (10, 3)).
    """

    def __init__(self, model: DynamicsModel, rate: float, Q_diag, R_diag,
                 bem_gains: Optional[tuple] = None):
        LeafSystem.__init__(self)
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        self.model = model
        self.period = 1.0 / rate
        self.profiler = StepProfiler()
        self.K, self.u_star, self.Ad, self.Bd = design_lqr(model, self.period, Q_diag, R_diag)
        n, m = model.n, model.m
        self.n, self.m, self.N = n, m, n + m
        self.bem_gains = (10.0, 3.0) if bem_gains is None else tuple(float(g) for g in bem_gains)
        names = model.coordinate_names
        self.diagnostics_layout = DiagnosticsLayout([("q_bem", names[n:]), ("e_a", names[:n]), ("e_u", names[n:]),
                                                     ("bem_converged", None)])
        self._coords = model.coordinates
        self._input_order = self._coords.input_order
        self.DeclareVectorInputPort("estimated_state", 2 * self.N)
        self.DeclareVectorInputPort("reference", 3 * n)
        self._u = self.DeclareDiscreteState(self._input_order @ self.u_star)
        self._diag = self.DeclareDiscreteState(len(self.diagnostics_names))
        self._mem = self.DeclareDiscreteState(m + m * m + 1)  # BEM warm start, Jacobian, samples
        self.DeclareStateOutputPort("u", self._u)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def _update(self, context, discrete_state):
        start = time.perf_counter()
        n, m, N = self.n, self.m, self.N
        c = self._coords
        x = self.get_input_port(0).Eval(context)
        ref = self.get_input_port(1).Eval(context)
        q, v = c.to_model(x[:N]), c.to_model(x[N:])
        x_ref = np.zeros(2 * N)
        x_ref[:n] = ref[:n]
        x_ref[N:N + n] = ref[n:2 * n]
        u = self.u_star - self.K @ (np.concatenate([q, v]) - x_ref)
        if not math.isfinite(float(u @ u)):
            u = context.get_discrete_state(self._u).CopyToVector()
        # Comparison BEM (not used by the control).
        mem = context.get_discrete_state(self._mem).CopyToVector()
        kp1, kd1 = self.bem_gains
        e_a = q[:n] - ref[:n]
        v_ext = ref[2 * n:] - kp1 * e_a - kd1 * (v[:n] - ref[n:2 * n])
        guess = mem[:m] if mem[-1] > 0 else q[n:]
        jac = mem[m:m + m * m] if mem[-1] > 0 else None
        bem = solve_bem(self.model, q[:n], v[:n], v_ext, guess, jac)
        if math.isfinite(float(bem.jacobian.sum())):
            mem[m:m + m * m] = bem.jacobian.ravel()
        mem[:m] = bem.q_u
        mem[-1] = 1.0
        diag = np.concatenate([bem.q_u, e_a, q[n:] - bem.q_u,
                               (float(bem.converged),)])
        self.profiler.samples.append(time.perf_counter() - start)
        discrete_state.get_mutable_vector(self._u).SetFromVector(self._input_order @ u)
        discrete_state.get_mutable_vector(self._diag).SetFromVector(diag)
        discrete_state.get_mutable_vector(self._mem).SetFromVector(mem)

    def analysis_excluded_states(self) -> dict:
        """Stored outputs and solver memory are not dynamics."""
        return {int(self._diag): list(range(len(self.diagnostics_names))),
                int(self._mem): list(range(self.m + self.m * self.m + 1))}
