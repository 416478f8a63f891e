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
        # All terms stacked, with a matrix summing each coordinate's terms: one vectorised
        # evaluation per sample.
        stacked = np.vstack([T for T in self._terms if len(T)]) if any(len(T) for T in self._terms) \
            else np.zeros((0, 3))
        self._A, self._w, self._phi = stacked[:, 0], stacked[:, 1], stacked[:, 2]
        self._sum = np.zeros((self._n, len(stacked)))
        k = 0
        for j, T in enumerate(self._terms):
            self._sum[j, k:k + len(T)] = 1.0
            k += len(T)
        self._gains = np.vstack([self._A, self._A * self._w, -self._A * self._w ** 2])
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
        arg = self._w * t + self._phi
        s, c = np.sin(arg), np.cos(arg)
        return (self._gains * np.vstack([s, c, s])) @ self._sum.T

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self.evaluate(context.get_time()).ravel())
