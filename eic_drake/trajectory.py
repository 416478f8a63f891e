"""Reference trajectories: sums of sinusoids per actuated joint (SPEC.md 5).

``q_d(t) = Σ_i A_i sin(ω_i t + φ_i)`` with its first two derivatives. Output
``reference`` = ``[q_d; q̇_d; q̈_d]`` (3n), one entry per coordinate in the order given.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from .errors import ConfigurationError


def _terms(spec):
    """``spec`` (list of ``[A, ω]`` or ``[A, ω, φ]``) as an array of ``[A, ω, φ]`` rows."""
    rows = []
    for term in spec:
        values = np.atleast_1d(np.asarray(term, dtype=float)) if np.ndim(term) <= 1 else None
        if values is None or values.size not in (2, 3) or not np.all(np.isfinite(values)):
            raise ConfigurationError(
                f"reference term {term!r} must be [amplitude, frequency_rad_per_s] or [amplitude, frequency, phase]")
        rows.append(np.append(values, 0.0) if values.size == 2 else values)
    return np.array(rows).reshape(-1, 3)


class SumOfSinusoids(LeafSystem):
    """Trajectory source. ``terms[j]`` lists ``[A, ω]`` (or ``[A, ω, φ]``) for coordinate ``j``.

    Output port ``reference``: ``[q_d; q̇_d; q̈_d]`` (3n).

    Parameters
    ----------
    terms : list of list of [float, float] or [float, float, float]
        Per coordinate, its terms ``[amplitude, ω (rad/s)]`` or ``[amplitude, ω, phase (rad)]``;
        an empty list is a zero reference.
    """

    def __init__(self, terms):
        super().__init__()
        self._terms = [_terms(t) for t in terms]
        self._n = len(self._terms)
        self.DeclareVectorOutputPort("reference", 3 * self._n, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    def evaluate(self, t):
        """``(q_d, q̇_d, q̈_d)`` at time ``t``.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        (3, n) ndarray
            Rows ``q_d``, ``q̇_d``, ``q̈_d``.
        """
        out = np.zeros((3, self._n))
        for j, T in enumerate(self._terms):
            if len(T):
                A, w, phi = T[:, 0], T[:, 1], T[:, 2]
                s, c = np.sin(w * t + phi), np.cos(w * t + phi)
                out[0, j] = A @ s
                out[1, j] = (A * w) @ c
                out[2, j] = -(A * w * w) @ s
        return out

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self.evaluate(context.get_time()).ravel())
