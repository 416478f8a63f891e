"""The impact disturbance as a block of the diagram: a horizontal force pulse at a body point.

A push of impulse ``J`` over ``[t0, t0 + Δ)`` applies the spatial force
``F = (J / Δ) d`` at the point ``p_B`` of body ``B`` (docs/simulation.md#push). The unit
direction ``d`` is the horizontal part of the point's velocity Jacobian column of the
last unactuated joint, evaluated at ``t0`` (the push tips the pendulum over) and held
for the pulse. :class:`PushForce` keeps ``d`` and an on/off flag in its discrete state,
set by a periodic event with offset ``t0`` and period ``Δ`` (it fires at ``t0``: on, and
at ``t0 + Δ``, ``t0 + 2Δ``, ...: off), and outputs the list of
``ExternallyAppliedSpatialForce`` for the plant's ``applied_spatial_force`` input.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from .errors import ConfigurationError


@dataclasses.dataclass
class Impact:
    """A force pulse of ``impulse`` N s over ``duration`` s at ``point`` of ``body`` at ``time``.

    Attributes
    ----------
    time : float
        Start of the pulse (s).
    impulse : float
        Impulse (N s); the force is ``impulse / duration``.
    body : str
        Name of the body pushed.
    point : tuple of float
        Point of the push in the body's frame (m).
    duration : float
        Length of the pulse (s).
    """

    time: float
    impulse: float
    body: str
    point: tuple
    duration: float = 0.05


class PushForce(LeafSystem):
    """Force pulse on a plant body. Input ``plant_state``; output ``spatial_forces`` (list).

    Parameters
    ----------
    plant : MultibodyPlant
        The finalized simulated plant (for the body, the Jacobian and its own context).
    impact : Impact
        The pulse.
    joint : str
        The joint whose velocity column of the point's Jacobian gives the direction (the
        last unactuated joint).
    """

    def __init__(self, plant, impact: Impact, joint: str):
        super().__init__()
        if not (impact.duration > 0 and impact.time >= 0 and np.isfinite(impact.impulse)):
            raise ConfigurationError("an impact needs time >= 0, finite impulse and duration > 0")
        if not plant.HasBodyNamed(impact.body):
            raise ConfigurationError(f"impact body '{impact.body}' is not a body of the robot")
        self.impact = impact
        self._plant = plant
        self._body = plant.GetBodyByName(impact.body)
        self._point = np.asarray(impact.point, float).reshape(3)
        self._column = plant.GetJointByName(joint).velocity_start()
        self._force = float(impact.impulse) / float(impact.duration)
        # The plant context this block evaluates its Jacobian in: owned here, written only
        # in the event handler (from the input), never the diagram's plant context.
        self._plant_context = plant.CreateDefaultContext()
        nx = plant.num_positions() + plant.num_velocities()
        self._nq = plant.num_positions()
        self.DeclareVectorInputPort("plant_state", nx)
        # [on, d_x, d_y, d_z]
        self._state = self.DeclareDiscreteState(np.array([0.0, 1.0, 0.0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(float(impact.duration), float(impact.time), self._update)
        self.DeclareAbstractOutputPort("spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
                                       self._calc, prerequisites_of_calc={self.xd_ticket()})

    def direction(self, x) -> np.ndarray:
        """The unit horizontal push direction at plant state ``x`` (``[1, 0, 0]`` if vertical).

        Parameters
        ----------
        x : (nq + nv,) array_like
            Plant state.
        """
        self._plant.SetPositionsAndVelocities(self._plant_context, np.asarray(x, float))
        J = self._plant.CalcJacobianTranslationalVelocity(
            self._plant_context, JacobianWrtVariable.kV, self._body.body_frame(), self._point,
            self._plant.world_frame(), self._plant.world_frame())
        d = J[:, self._column].copy()
        d[2] = 0.0
        norm = np.linalg.norm(d)
        return d / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])

    def _update(self, context, discrete_state):
        start = abs(context.get_time() - self.impact.time) <= 1e-9 * max(1.0, self.impact.time)
        out = discrete_state.get_mutable_vector(self._state)
        if start:
            out.SetFromVector(np.concatenate([[1.0], self.direction(self.get_input_port(0).Eval(context))]))
        else:
            out.SetAtIndex(0, 0.0)

    def _calc(self, context, output):
        s = context.get_discrete_state(self._state).get_value()
        if s[0] < 0.5:
            output.set_value([])
            return
        f = ExternallyAppliedSpatialForce()
        f.body_index = self._body.index()
        f.p_BoBq_B = self._point
        f.F_Bq_W = SpatialForce(np.zeros(3), s[1:] * self._force)
        output.set_value([f])
