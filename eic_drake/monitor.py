"""The run monitor: one check of the plant state per control period (docs/simulation.md#monitor).

:class:`RunMonitor` is a block of every closed loop. Its periodic publish event, at the
control period and offset 0 (the loggers' sample times), calls the check that
:func:`eic_drake.simulation.simulate` arms for the length of a run and returns that
check's ``EventStatus``: ``ReachedTermination`` ends ``Simulator.AdvanceTo`` at that
sample, after the loggers have published it. Unarmed, the event does nothing. Compared
with a ``Simulator`` monitor (called after every integrator step), the check runs once
per period whatever the integrator does between samples.
"""

from __future__ import annotations

from typing import Callable, Optional

from pydrake.systems.framework import EventStatus, LeafSystem


class RunMonitor(LeafSystem):
    """Periodic publish at the control rate that hands ``(t, x)`` to an armed check.

    Input ``plant_state`` ([q; q̇], plant order). No state, no output.

    Parameters
    ----------
    num_states : int
        Size of the plant state (2N).
    period : float
        Control period (s): the check runs at ``t_k = k T``.
    """

    def __init__(self, num_states: int, period: float):
        super().__init__()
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
            plant state. Armed by ``simulate`` before ``AdvanceTo`` and disarmed after it,
            so the check is configuration of a run, never changed during one.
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
