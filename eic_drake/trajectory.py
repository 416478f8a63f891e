"""Reference trajectories: sums of sinusoids per actuated joint (docs/simulation.md#reference).

``q_d(t) = Σ_i A_i sin(ω_i t + φ_i)`` with its first two derivatives. Output
``reference`` = ``[q_d; q̇_d; q̈_d]`` (3n), one entry per coordinate in the order given.
The block is a sub-diagram of Drake primitives: one ``Sine`` with every term (its three
outputs are the value and the two derivatives), a ``Multiplexer`` and a ``MatrixGain``
``diag(S, S, S)`` whose 0/1 matrix ``S`` sums each coordinate's terms (left out when every
coordinate has one term: ``S = I``, docs/simulation.md#reference).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, Multiplexer, Sine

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


class SumOfSinusoids(Diagram):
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
        builder = DiagramBuilder()
        K = len(stacked)
        if K:
            sine = builder.AddNamedSystem("sines", Sine(self._A, self._w, self._phi, True))
            mux = builder.AddNamedSystem("stack", Multiplexer([K, K, K]))
            for i in range(3):
                builder.Connect(sine.get_output_port(i), mux.get_input_port(i))
            if self._sum.shape == (K, K) and np.array_equal(self._sum, np.eye(K)):
                # One term per coordinate: the sum is the identity (exact), no block for it.
                builder.ExportOutput(mux.get_output_port(0), "reference")
            else:
                total = builder.AddNamedSystem("sum_terms", MatrixGain(np.kron(np.eye(3), self._sum)))
                builder.Connect(mux.get_output_port(0), total.get_input_port())
                builder.ExportOutput(total.get_output_port(), "reference")
        else:
            zero = builder.AddNamedSystem("zero", ConstantVectorSource(np.zeros(3 * self._n)))
            builder.ExportOutput(zero.get_output_port(), "reference")
        builder.BuildInto(self)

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
