"""Discrete-time finite-horizon LQR along a sampled trajectory (docs/baselines.md#tvlqr).

Per knot ``t_k`` of the nominal trajectory, Drake's ``Linearize`` of the continuous plant at
``(x0(t_k), u0(t_k))`` and Drake's ``DiscreteTimeApproximation`` of that ``LinearSystem``
(zero-order hold at the control period ``T``) give ``(A_k, B_k)``; the Riccati difference
equation, backward from ``P_K = Q_f``,

    K_k = (R + B_kᵀ P_{k+1} B_k)⁻¹ B_kᵀ P_{k+1} A_k,
    P_k = Q + A_kᵀ P_{k+1} (A_k − B_k K_k),

gives the gains of ``u_k = u0_k − K_k (x_k − x0_k)``. On the triple cart, Drake's
``FiniteHorizonLinearQuadraticRegulator`` fails both ways: the continuous Riccati
integration diverges (``|K|`` ≈ 1e165), and its discrete-time path (on
``DiscreteTimeApproximation`` of the plant) returns gains whose cart-position entries
become exactly 0 within two seconds backwards, while this recursion on the same
linearisations stays at the stationary LQR gain.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import DiscreteTimeApproximation
from pydrake.systems.primitives import Linearize

from ..errors import ConfigurationError


def discrete_tvlqr(system, t, x0, u0, Q, R, Qf, period: float) -> np.ndarray:
    """Gains ``K_k`` (k, n, 2N) of the discrete finite-horizon LQR (module docstring).

    Parameters
    ----------
    system : System
        Continuous plant behind its input map (input ``u``, state ``x``), e.g.
        :func:`~eic_drake.controllers.lqr.actuated_plant`.
    t : (k,) ndarray
        Knot times, one control period apart.
    x0 : (k, 2N) ndarray
        Nominal state at the knots.
    u0 : (k, n) ndarray
        Nominal input held over ``[t_k, t_{k+1})``.
    Q, R, Qf : ndarray
        Running state and input costs per step and the final cost.
    period : float
        Control period T (s).
    """
    t = np.asarray(t, float)
    if len(t) < 2 or not np.allclose(np.diff(t), period, rtol=1e-6, atol=1e-12):
        raise ConfigurationError("the nominal trajectory's knots must be one control period apart")
    context = system.CreateDefaultContext()
    port = system.get_input_port(0)
    K = np.zeros((len(t), np.asarray(R).shape[0], np.asarray(Q).shape[0]))
    P = np.asarray(Qf, float).copy()
    for k in range(len(t) - 1, -1, -1):
        context.SetTime(float(t[k]))
        context.SetContinuousState(x0[k])
        port.FixValue(context, u0[k])
        lin = DiscreteTimeApproximation(Linearize(system, context, equilibrium_check_tolerance=1e300), period)
        A, B = np.asarray(lin.A()), np.asarray(lin.B())
        G = R + B.T @ P @ B
        K[k] = np.linalg.solve(G, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K[k])
        P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(K)):
        raise ConfigurationError("the discrete Riccati recursion produced non-finite gains")
    return K
