"""The state estimator's position-to-acceleration filter applied to logged signals (docs/gp.md#data)."""

import numpy as np

from ..estimator import observer_matrices


def filter_like_acceleration(u: np.ndarray, period: float, bandwidth: float) -> np.ndarray:
    """The signal ``u`` (T × k) passed through the estimator's position→acceleration filter.

    Each column is taken as a piecewise-constant acceleration, integrated exactly twice
    to sampled "positions" ``s_k`` and fed to the same α-β-γ filter as the state estimator
    (:func:`eic_drake.estimator.observer_matrices`); the filter's acceleration output is
    returned. For ``u = D q̈ + H`` with slowly varying ``D, H``, ``ũ ≈ D q̂̈ + H``.

    Parameters
    ----------
    u : (T, k) ndarray
        The sampled signal.
    period : float
        Sampling period (s).
    bandwidth : float
        The estimator's bandwidth (rad/s).
    """
    u = np.asarray(u, float)
    if u.ndim == 1:
        u = u[:, None]
    T = float(period)
    A, B, C, D = observer_matrices(1, T, bandwidth)
    k = u.shape[1]
    s = np.zeros(k)
    w = np.zeros(k)
    x = np.zeros((3, k))
    out = np.empty_like(u)
    ca, da = C[2], D[2, 0]
    b = B[:, 0]
    for i in range(u.shape[0]):
        out[i] = ca @ x + da * s
        x = A @ x + np.outer(b, s)
        s, w = s + T * w + 0.5 * T * T * u[i], w + T * u[i]
    return out
