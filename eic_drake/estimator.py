"""State estimator: positions → filtered positions, velocities and accelerations.

Per joint, a steady-state constant-acceleration observer (an α-β-γ filter) at the
control rate: with ``F = [[1, T, T²/2], [0, 1, T], [0, 0, 1]]``, ``H = [1, 0, 0]``,

    x⁺_k = (I − K H) F x⁺_{k−1} + K y_k,

``K`` placed (Ackermann) so that the estimation error ``(I − K H) F`` has a triple pole at
``z = exp(−ω_e T)`` (``ω_e`` = ``bandwidth``, rad/s). It is one C++ discrete
``LinearSystem`` (direct feedthrough of ``y_k``: a controller updating at ``t_k`` gets the
estimate that already includes the sample ``y_k``). The paper's "sliding window, then
differentiation" plays the same role; this is its recursive form.

Input ``measured_positions`` (N); outputs ``estimated_state`` ([q̂; q̂̇], 2N) and
``estimated_acceleration`` (q̂̈, N), plant order.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LinearSystem

from .errors import ConfigurationError


def observer_gain(period: float, bandwidth: float) -> np.ndarray:
    """Gain ``K`` (3,) of the α-β-γ filter with a triple error pole at ``exp(−ω T)``.

    Parameters
    ----------
    period : float
        Sampling period T (s).
    bandwidth : float
        ω (rad/s): the error poles sit at ``exp(−ω T)``.
    """
    if not (period > 0 and bandwidth > 0 and np.isfinite(period) and np.isfinite(bandwidth)):
        raise ConfigurationError(f"estimator period and bandwidth must be positive, got {period}, {bandwidth}")
    T = period
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0]]) @ F
    O = np.vstack([C, C @ F, C @ F @ F])
    z = np.exp(-bandwidth * T)
    phi = np.linalg.matrix_power(F, 3) - 3 * z * F @ F + 3 * z * z * F - z ** 3 * np.eye(3)
    return (phi @ np.linalg.solve(O, np.array([0.0, 0.0, 1.0]))).ravel()


def observer_matrices(num_positions: int, period: float, bandwidth: float,
                      acceleration_bandwidth: float | None = None):
    """``(A, B, C, D)`` of the estimator for ``num_positions`` joints.

    State: per joint ``[q, q̇, q̈]`` (joint-major), plus, with ``acceleration_bandwidth``
    ``ω_a``, a first-order low-pass of the acceleration estimate,
    ``ā_k = ā_{k−1} + β (q̂̈_k − ā_{k−1})``, ``β = 1 − exp(−ω_a T)`` (the acceleration of
    quantised positions is noisy). Output ``[q (N); q̇ (N); q̈ (N)]``.

    Parameters
    ----------
    num_positions : int
        Joints N (one filter each).
    period : float
        Sampling period (s).
    bandwidth : float
        Filter bandwidth ω (rad/s), :func:`observer_gain`.
    acceleration_bandwidth : float, optional
        ω_a (rad/s) of the acceleration low-pass (default: none).
    """
    T = period
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    K = observer_gain(period, bandwidth).reshape(3, 1)
    H = np.array([[1.0, 0.0, 0.0]])
    Aj = (np.eye(3) - K @ H) @ F
    Bj = K
    Cj, Dj = Aj.copy(), Bj.copy()
    if acceleration_bandwidth is not None:
        if not (acceleration_bandwidth > 0 and np.isfinite(acceleration_bandwidth)):
            raise ConfigurationError(f"acceleration bandwidth must be positive, got {acceleration_bandwidth}")
        beta = 1.0 - np.exp(-acceleration_bandwidth * T)
        # ā_k = (1 − β) ā_{k−1} + β a_k, with a_k the third row of x⁺_k = Aj s_k + K y_k.
        Aj4 = np.zeros((4, 4))
        Aj4[:3, :3] = Aj
        Aj4[3, :3] = beta * Aj[2]
        Aj4[3, 3] = 1.0 - beta
        Bj4 = np.vstack([K, beta * K[2:3]])
        Aj, Bj = Aj4, Bj4
        Cj = np.vstack([Aj4[0], Aj4[1], Aj4[3]])
        Dj = np.vstack([Bj4[0], Bj4[1], Bj4[3]])
    N = num_positions
    A = np.kron(np.eye(N), Aj)
    B = np.kron(np.eye(N), Bj)
    # Output reorders the joint-major outputs to [q; v; a].
    S = np.zeros((3 * N, 3 * N))
    for j in range(N):
        for k in range(3):
            S[k * N + j, 3 * j + k] = 1.0
    return A, B, S @ np.kron(np.eye(N), Cj), S @ np.kron(np.eye(N), Dj)


class StateEstimator(Diagram):
    """Filtered differentiation of measured positions at the control rate (C++ inside).

    Input ``measured_positions`` (N); outputs ``estimated_state`` ``[q; q̇]`` (2N) and
    ``estimated_acceleration`` (N), plant order; a discrete ``LinearSystem`` per
    :func:`observer_matrices`.

    Parameters
    ----------
    num_positions : int
        Joints N.
    period : float
        Sampling period (s), the control period.
    bandwidth : float
        Filter bandwidth (rad/s).
    acceleration_bandwidth : float, optional
        Low-pass of the acceleration estimate (rad/s; default: none).
    """

    def __init__(self, num_positions: int, period: float, bandwidth: float,
                 acceleration_bandwidth: float | None = None):
        super().__init__()
        A, B, C, D = observer_matrices(num_positions, period, bandwidth, acceleration_bandwidth)
        self._per_joint = A.shape[0] // num_positions
        builder = DiagramBuilder()
        filt = builder.AddNamedSystem("filter", LinearSystem(A, B, C, D, period))
        demux = builder.AddNamedSystem("split", Demultiplexer([2 * num_positions, num_positions]))
        builder.Connect(filt.get_output_port(), demux.get_input_port())
        builder.ExportInput(filt.get_input_port(), "measured_positions")
        builder.ExportOutput(demux.get_output_port(0), "estimated_state")
        builder.ExportOutput(demux.get_output_port(1), "estimated_acceleration")
        builder.BuildInto(self)
        self._filter = filt
        self.num_positions = num_positions
        self.period = period
        self.bandwidth = bandwidth

    def set_initial_state(self, context, q0, v0, a0=None):
        """Start the filter converged at ``(q0, v0, a0)`` (plant order).

        Parameters
        ----------
        context : Context
            This diagram's context.
        q0, v0 : (N,) array_like
            Initial positions and velocities.
        a0 : (N,) array_like, optional
            Initial accelerations (default 0).
        """
        N = self.num_positions
        a0 = np.zeros(N) if a0 is None else a0
        k = self._per_joint
        x = np.zeros(k * N)
        x[0::k], x[1::k], x[2::k] = q0, v0, a0
        if k == 4:
            x[3::k] = a0
        sub = self.GetMutableSubsystemContext(self._filter, context)
        sub.SetDiscreteState(x)
