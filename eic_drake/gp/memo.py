"""The answers to the last few queries of a pure function of ``(q, q̇)`` (docs/gp-speed.md#parametric-part).

A control period asks a GP's terms at the measured state twice (the estimator, then the
law's model after its BEM candidates): the second answer is the first. The memo is a cache,
not simulation state: an answer depends only on its query and on the ``token`` it was
stored under (a model's coefficients, or the part it wraps); a new token forgets every
answer.
"""

from __future__ import annotations

import numpy as np

#: Queries a :class:`QueryMemo` keeps (a control period makes about four).
MEMO_QUERIES = 8


class QueryMemo:
    """The last :data:`MEMO_QUERIES` answers, keyed by the bytes of ``(q, q̇)``."""

    def __init__(self):
        self._answers = {}
        self._token = None

    @staticmethod
    def key(q: np.ndarray, v: np.ndarray) -> bytes:
        """The key of a query (the exact bits of ``q`` and ``q̇``).

        Parameters
        ----------
        q, v : ndarray
            Positions and velocities (float arrays).
        """
        return q.tobytes() + v.tobytes()

    def clear(self) -> None:
        """Forget every answer."""
        self._answers.clear()

    def _under(self, token) -> None:
        if token is not self._token and token != self._token:
            self._answers.clear()
            self._token = token

    def get(self, key: bytes, token=None):
        """The answer stored for ``key`` under ``token``, or ``None`` (a new token forgets all).

        Parameters
        ----------
        key : bytes
            :meth:`key` of the query.
        token : object, optional
            What the answers depend on besides the query (compared by identity, then by ``==``).
        """
        self._under(token)
        return self._answers.get(key)

    def put(self, key: bytes, answer, token=None) -> None:
        """Store an answer under ``token`` (the oldest answers are forgotten when full).

        Parameters
        ----------
        key : bytes
            :meth:`key` of the query.
        answer : object
            The answer (kept as it is: callers return copies).
        token : object, optional
            As in :meth:`get`.
        """
        self._under(token)
        if len(self._answers) >= MEMO_QUERIES:
            self._answers.clear()
        self._answers[key] = answer
