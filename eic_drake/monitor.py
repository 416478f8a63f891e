"""The run's bounds checked on the logged plant states (docs/simulation.md#monitor).

:func:`eic_drake.simulation.simulate` advances the ``Simulator`` in chunks of control
periods that end on sample times. After each chunk, :meth:`RunCheck.first_violation`
looks at the plant states the ``state`` logger recorded in that chunk and returns the
first sample past a bound. The run's log ends at that sample, the sample where a check
once per control period would have stopped it. No Python runs per control period for the
check. :class:`RunMonitor` is that older per-period check as a block, for a diagram that
needs the simulation itself stopped at the sample.

The decision on each sample is the same float arithmetic as before (plain Python sums
over the nonzero entries of the coordinate map's rows). A vectorised screen with a
margin only picks the samples that could violate, so the exact test runs on few of them.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem


class RunCheck:
    """Bounds of a run on the plant state ``x = [q; v]`` (plant order).

    Violations: a non-finite state (``sum(x)`` not finite), ``|T_u (q − q_up)| > b_u`` on
    any unactuated row, ``|T_a (q − q_up)| > b_a`` on any actuated row.

    Parameters
    ----------
    Tu : (m, N) array_like
        Unactuated rows of the controller's coordinate map.
    Ta : (n, N) array_like
        Actuated rows.
    upright : (N,) array_like
        The balanced configuration the bounds are measured from.
    unactuated_bound : float
        ``b_u`` (rad or m).
    actuated_bound : float, optional
        ``b_a`` (``None``: no actuated bound).
    """

    def __init__(self, Tu, Ta, upright, unactuated_bound: float, actuated_bound: Optional[float] = None):
        self._q_up = np.asarray(upright, float).ravel()
        self._ql = self._q_up.tolist()
        self._N = self._q_up.size
        Tu = np.asarray(Tu, float).reshape(-1, self._N)
        Ta = np.asarray(Ta, float).reshape(-1, self._N) if actuated_bound is not None else np.zeros((0, self._N))
        self._u_rows = [[(j, float(c)) for j, c in enumerate(row) if c != 0] for row in Tu]
        self._a_rows = [[(j, float(c)) for j, c in enumerate(row) if c != 0] for row in Ta]
        self._Tu, self._Ta = Tu, Ta
        self.unactuated_bound = float(unactuated_bound)
        self.actuated_bound = math.inf if actuated_bound is None else float(actuated_bound)
        self._ub_text = f"{unactuated_bound}"
        self._ab_text = f"{actuated_bound}"

    def violation(self, x) -> Optional[str]:
        """Why sample ``x`` violates a bound (``None``: it does not); exact Python floats.

        Parameters
        ----------
        x : (2N,) array_like
            Plant state.
        """
        xl = list(map(float, x))
        ql = self._ql
        # A NaN or an infinity makes the sum non-finite (inf - inf is NaN).
        if not math.isfinite(sum(xl)):
            return "non-finite plant state"
        ub, ab = self.unactuated_bound, self.actuated_bound
        for row in self._u_rows:
            if not abs(sum(c * (xl[j] - ql[j]) for j, c in row)) <= ub:
                return f"balance lost: |q_u - upright| > {self._ub_text} rad"
        for row in self._a_rows:
            if not abs(sum(c * (xl[j] - ql[j]) for j, c in row)) <= ab:
                return f"actuated coordinate beyond {self._ab_text}"
        return None

    def first_violation(self, X, start: int = 0, stop: Optional[int] = None):
        """The first column of ``X[:, start:stop]`` that violates a bound.

        A vectorised screen keeps the columns within a relative margin of 1e-9 of a bound
        (or with a non-finite or huge entry); :meth:`violation` decides on those, in order.

        Parameters
        ----------
        X : (2N, T) array_like
            Plant states, one sample per column (a ``VectorLog``'s ``data()``).
        start, stop : int
            Columns to look at (default: all).

        Returns
        -------
        (int, str) or None
            Column index in ``X`` and the reason, or ``None``.
        """
        X = np.asarray(X)
        stop = X.shape[1] if stop is None else stop
        if stop <= start:
            return None
        block = X[:, start:stop]
        with np.errstate(all="ignore"):
            d = block[:self._N] - self._q_up[:, None]
            suspect = ~np.all(np.abs(block) < 1e150, axis=0)  # non-finite, or a sum that could overflow
            for M, bound in ((self._Tu, self.unactuated_bound), (self._Ta, self.actuated_bound)):
                if len(M) and math.isfinite(bound):
                    margin = 1e-9 * (1.0 + bound + np.abs(M) @ np.abs(d))
                    suspect |= np.any(np.abs(M @ d) > bound - margin, axis=0)
        for i in np.flatnonzero(suspect):
            reason = self.violation(block[:, i])
            if reason is not None:
                return start + int(i), reason
        return None


class RunMonitor(LeafSystem):
    """Periodic publish at the control rate that hands ``(t, x)`` to an armed check.

    Not part of :func:`~eic_drake.closed_loop.build_closed_loop`'s loops (``simulate``
    checks the logged samples, :class:`RunCheck`): a block for a hand-built diagram that
    must stop *inside* ``AdvanceTo`` at the first sample past a bound. Input
    ``plant_state`` ([q; q̇], plant order). No state, no output.

    Parameters
    ----------
    num_states : int
        Size of the plant state (2N).
    period : float
        Control period (s): the check runs at ``t_k = k T``.
    """

    def __init__(self, num_states: int, period: float):
        super().__init__(_autodiff_converter())  # ToAutoDiffXd: docs/bounds.md#drake-linearize
        self.DeclareVectorInputPort("plant_state", int(num_states))
        self.DeclarePeriodicPublishEvent(float(period), 0.0, self._publish)
        self._check: Optional[Callable] = None
        self.period = float(period)

    def arm(self, check: Optional[Callable]):
        """Set the check of the next run (``None`` disarms it).

        Parameters
        ----------
        check : callable or None
            ``check(t, x) -> EventStatus``; called at every sample with the time and the
            plant state; configuration of a run, never changed during one.
        """
        self._check = check

    @property
    def armed(self) -> bool:
        """Whether a check is set."""
        return self._check is not None

    def _publish(self, context):
        check = self._check
        if check is None:
            return EventStatus.DidNothing()
        return check(context.get_time(), self.get_input_port().Eval(context))


def _autodiff_converter():
    """Scalar conversion to ``AutoDiffXd``: a block with the same input and no event (a check is not dynamics)."""
    from pydrake.autodiffutils import AutoDiffXd
    from pydrake.systems.framework import LeafSystem_, SystemScalarConverter

    def make(source):
        twin = LeafSystem_[AutoDiffXd]()
        twin.DeclareVectorInputPort("plant_state", source.get_input_port().size())
        twin.set_name(source.get_name())
        return twin

    converter = SystemScalarConverter()
    converter._AddConstructor[AutoDiffXd, float](make)
    return converter
