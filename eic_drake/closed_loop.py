"""Assemble a closed loop from the library's blocks with ``DiagramBuilder``.

::

    reference ─────────────────────────────┐
                                           ▼
    plant ──state──► EncoderSensor ──► StateEstimator ──► controller ──u──► Saturation ─┬─► plant
      ▲  (with the reality gap's            (α-β-γ filter)   (periodic)                 │  (or MotorGain ─► plant)
      │   parameter errors and the viscous                                               │
      │   friction / back-EMF as joint damping)                                          │
      ├──── Coulomb friction (Drake primitives) ◄── state                                │
      └──── push (PushForce, when the scenario has a disturbance) ◄── state

The run's bounds are checked by :func:`~eic_drake.simulation.simulate` on the logged
states (docs/simulation.md#monitor), not by a block of the loop.

Blocks and their equations: docs/architecture.md#blocks-of-a-closed-loop and
docs/simulation.md.

Logged (one ``VectorLogSink`` behind a ``Multiplexer``, at the control period): true
plant state, estimated state, ``u`` after saturation, reference, controller diagnostics
and any extra signal; :attr:`ClosedLoop.loggers` gives each one's rows.

The controller follows the contract of :mod:`eic_drake.controllers.base`
(docs/controllers.md#the-controller-contract): input ports ``estimated_state`` and
``reference`` (optionally ``estimated_acceleration``, ``variance``), output ports ``u``
(plant actuation-input order, the controller's units) and ``diagnostics``. Extra blocks
(a GP estimator, say) are wired by an ``extra`` callback.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointIndex
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Multiplexer, Saturation, VectorLogSink

from .errors import ConfigurationError
from .estimator import StateEstimator
from .gap import RealityGap, apply_parameter_errors, friction_system, quantization_steps, viscous_damping
from .monitor import RunMonitor
from .motor import DcMotorParameters, MotorGain, motor_damping
from .push import Impact, PushForce
from .robots import Partition, add_robot, finalize_plant, partition_of
from .sensors import EncoderSensor
from .trajectory import SumOfSinusoids


class SignalLog:
    """The rows of one logged signal in a ``VectorLog`` (what :meth:`LoggedSignal.FindLog` returns).

    Parameters
    ----------
    log : VectorLog
        The loop's log (all signals stacked).
    start, stop : int
        The signal's rows.
    """

    def __init__(self, log, start: int, stop: int):
        self._log, self._rows = log, slice(start, stop)

    def data(self) -> np.ndarray:
        """The signal's samples, one column per sample time (a view of the log's rows)."""
        return self._log.data()[self._rows]

    def sample_times(self) -> np.ndarray:
        """The sample times (s)."""
        return self._log.sample_times()

    def num_samples(self) -> int:
        """How many samples were logged."""
        return self._log.num_samples()


@dataclasses.dataclass
class LoggedSignal:
    """One logged signal: rows ``[start, stop)`` of the loop's ``VectorLogSink``.

    ``FindLog(context)`` works as ``VectorLogSink.FindLog`` does for a sink of its own
    (docs/simulation.md#loggers).

    Attributes
    ----------
    sink : VectorLogSink
        The loop's one logger.
    start, stop : int
        Rows of this signal in the logged vector.
    """

    sink: object
    start: int
    stop: int

    def FindLog(self, context) -> SignalLog:  # noqa: N802 (Drake's name)
        """This signal's part of the log in ``context`` (the root context).

        Parameters
        ----------
        context : Context
            The diagram's root context.
        """
        return SignalLog(self.sink.FindLog(context), self.start, self.stop)


@dataclasses.dataclass
class ClosedLoop:
    """Handles of a built closed loop (see :func:`build_closed_loop`).

    Attributes
    ----------
    diagram : pydrake.systems.framework.Diagram
        The whole closed loop (named ``closed_loop``).
    plant : MultibodyPlant
        The simulated robot (continuous, ``time_step = 0``).
    partition : Partition
        Actuated and unactuated joints of the robot.
    controller : LeafSystem
        The controller block (ports ``estimated_state``, ``reference``, ``u``, ``diagnostics``).
    sensor : EncoderSensor
        Quantised, noisy, delayed position measurements.
    estimator : StateEstimator
        α-β-γ filter: estimated state and acceleration.
    reference : SumOfSinusoids
        The reference source.
    loggers : dict
        :class:`LoggedSignal` per logged signal (``state``, ``estimate``, ``u``,
        ``reference``, ``diagnostics`` and any extra): its rows of the loop's one
        ``VectorLogSink`` (named ``log``), sampled at the control period.
    period : float
        Control period (s).
    gap : RealityGap
        The reality gap of the simulated robot.
    seed : int
        Seed of the gap's draws and the sensor noise.
    input_limit : (n,) ndarray
        Saturation of ``u`` (controller units).
    parameter_factors : dict
        The parameter errors drawn by :meth:`create_context` (body -> factors).
    extra : dict
        Handles returned by the ``extra`` callback.
    push : PushForce or None
        The impact block (when the loop was built with an ``impact``).
    monitor : RunMonitor or None
        ``None``: the loop has no monitor block; ``simulate`` checks the logged states
        (docs/simulation.md#monitor).
    joint_damping : (N,) ndarray or None
        Viscous damping added to the URDF's per plant velocity (the gap's viscous
        friction and the motor's back-EMF), set in the plant context by
        :meth:`create_context` (docs/simulation.md#friction).
    """

    diagram: object
    plant: MultibodyPlant
    partition: Partition
    controller: object
    sensor: EncoderSensor
    estimator: StateEstimator
    reference: SumOfSinusoids
    loggers: dict
    period: float
    gap: RealityGap
    seed: int
    input_limit: np.ndarray
    parameter_factors: dict = dataclasses.field(default_factory=dict)
    extra: dict = dataclasses.field(default_factory=dict)
    push: Optional[PushForce] = None
    monitor: Optional[RunMonitor] = None
    joint_damping: Optional[np.ndarray] = None

    @property
    def impact(self) -> Optional[Impact]:
        """The push applied by the diagram's :class:`~eic_drake.push.PushForce` (``None``: none)."""
        return self.push.impact if self.push is not None else None

    def create_context(self, q0, v0):
        """A diagram context with the reality gap's parameters and the initial state set.

        Parameters
        ----------
        q0, v0 : (N,) array_like
            Initial plant positions and velocities (plant joint order); the estimator and
            the encoders start from them too.
        """
        context = self.diagram.CreateDefaultContext()
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        self.parameter_factors = apply_parameter_errors(self.plant, plant_context, self.gap, self.seed)
        if self.joint_damping is not None and np.any(self.joint_damping != 0):
            add_joint_damping(self.plant, plant_context, self.joint_damping)
        self.plant.SetPositions(plant_context, q0)
        self.plant.SetVelocities(plant_context, v0)
        self.estimator.set_initial_state(self.estimator.GetMyMutableContextFromRoot(context), q0, v0)
        sensor_context = self.sensor.GetMyMutableContextFromRoot(context)
        self.sensor.seed_noise(sensor_context, self.seed)
        self.sensor.set_initial_positions(sensor_context, q0)
        return context


def add_joint_damping(plant: MultibodyPlant, plant_context, extra) -> None:
    """Add ``extra`` (per plant velocity) to the joints' damping in ``plant_context``.

    ``MultibodyPlant`` applies joint damping as ``τ = −d q̇``: the same force as a viscous
    friction or back-EMF block, with no block to evaluate.

    Parameters
    ----------
    plant : MultibodyPlant
        The simulated plant (finalized).
    plant_context : Context
        Its context (joint damping is a parameter there).
    extra : (N,) array_like
        Damping to add per generalized velocity (N m s/rad or N s/m).
    """
    extra = np.asarray(extra, float)
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        nv = joint.num_velocities()
        if nv == 0:
            continue
        add = extra[joint.velocity_start():joint.velocity_start() + nv]
        if np.any(add != 0):
            joint.SetDampingVector(plant_context, joint.GetDampingVector(plant_context) + add)


def build_closed_loop(robot: str, controller_factory: Callable, *, rate: float, gap: RealityGap, seed: int,
                      reference_terms, input_limit, estimator_bandwidth: float,
                      motor: Optional[DcMotorParameters] = None,
                      extra: Optional[Callable] = None, impact: Optional[Impact] = None,
                      weld: str = "") -> ClosedLoop:
    """Build the closed-loop diagram.

    Parameters
    ----------
    robot : str
        Shipped robot name or URDF path (the *simulated* robot).
    controller_factory : callable
        ``controller_factory(partition) -> LeafSystem`` (see module docstring for ports).
    rate : float
        Control rate (Hz): sensor, estimator, controller and loggers run at ``1/rate``.
    gap : RealityGap
        The reality gap (parameter errors are applied in :meth:`ClosedLoop.create_context`).
    seed : int
        Seed of the gap's draws and the sensor noise.
    reference_terms : list
        Sum-of-sinusoid terms per actuated coordinate (partition order).
    input_limit : float or (n,) array_like
        Saturation of ``u`` (controller units: V with a motor, else N m or N).
    estimator_bandwidth : float
        Bandwidth of the state estimator (rad/s).
    motor : DcMotorParameters, optional
        Put a DC motor between the saturation and the plant (``u`` in volts).
    extra : callable, optional
        ``extra(builder, handles) -> dict`` to add and wire more blocks; ``handles`` has
        ``plant``, ``controller``, ``estimator``, ``sensor``, ``reference``.
    impact : Impact, optional
        A tip push: a :class:`~eic_drake.push.PushForce` block named ``push`` drives the
        plant's ``applied_spatial_force`` input (docs/simulation.md#push).
    weld : str
        Link of a floating-base robot welded to the world (docs/robots.md#weld).
    """
    if not (np.isfinite(rate) and rate > 0):
        raise ConfigurationError(f"control rate must be positive, got {rate}")
    gap.validate()
    period = 1.0 / rate
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", MultibodyPlant(0.0))
    add_robot(plant, robot, weld)
    finalize_plant(plant, robot)  # reliab: a closed kinematic loop is a one-line error
    partition = partition_of(plant, source=str(robot))
    N, n = len(partition.joint_names), partition.n

    controller = builder.AddNamedSystem("controller", controller_factory(partition))
    limit = np.broadcast_to(np.asarray(input_limit, float), (n,)).copy()
    if np.any(~(limit > 0)):
        raise ConfigurationError(f"input limit must be positive, got {limit.tolist()}")
    saturation = builder.AddNamedSystem("saturation", Saturation(-limit, limit))
    builder.Connect(controller.GetOutputPort("u"), saturation.get_input_port())
    # Viscous terms (the gap's viscous friction, the motor's back-EMF) are exact joint
    # damping: added to the URDF's in the plant context (create_context), not blocks
    # evaluated at every derivative (docs/simulation.md#friction).
    damping = viscous_damping(partition, gap)
    if motor is not None:
        vel_idx = [plant.GetJointByName(nm).velocity_start() for nm in partition.actuator_joint_order]
        dc = builder.AddNamedSystem("motor", MotorGain(motor, len(vel_idx)))
        builder.Connect(saturation.get_output_port(), dc.get_input_port())
        builder.Connect(dc.get_output_port(), plant.get_actuation_input_port())
        damping = damping + motor_damping(motor, N, vel_idx)
    else:
        builder.Connect(saturation.get_output_port(), plant.get_actuation_input_port())

    friction = friction_system(partition, gap)
    if friction is not None:
        friction = builder.AddNamedSystem("friction", friction)
        friction.connect(builder, plant.get_state_output_port(), plant.get_applied_generalized_force_input_port())

    sensor = builder.AddNamedSystem("encoders", EncoderSensor(
        N, period, quantization_steps(partition, plant, gap), gap.noise_std, int(gap.delay_steps), seed))
    estimator = builder.AddNamedSystem("estimator", StateEstimator(N, period, estimator_bandwidth))
    reference = builder.AddNamedSystem("reference", SumOfSinusoids(reference_terms))
    builder.Connect(plant.get_state_output_port(), sensor.get_input_port(0))
    builder.Connect(sensor.get_output_port(0), estimator.GetInputPort("measured_positions"))
    builder.Connect(estimator.GetOutputPort("estimated_state"), controller.GetInputPort("estimated_state"))
    if controller.HasInputPort("estimated_acceleration"):
        builder.Connect(estimator.GetOutputPort("estimated_acceleration"),
                        controller.GetInputPort("estimated_acceleration"))
    builder.Connect(reference.get_output_port(0), controller.GetInputPort("reference"))

    push = None
    if impact is not None:
        if partition.m == 0:
            raise ConfigurationError("an impact needs an unactuated joint to push over")
        push = builder.AddNamedSystem("push", PushForce(plant, impact, partition.unactuated_names[-1]))
        builder.Connect(plant.get_state_output_port(), push.get_input_port(0))
        builder.Connect(push.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port())

    handles = dict(plant=plant, controller=controller, estimator=estimator, sensor=sensor, reference=reference)
    extra_handles = extra(builder, handles) if extra is not None else {}

    # One VectorLogSink behind a Multiplexer logs every signal (docs/simulation.md#loggers):
    # each logged signal is a row range of it (LoggedSignal).
    signals = [("state", plant.get_state_output_port()),
               ("estimate", estimator.GetOutputPort("estimated_state")),
               ("u", saturation.get_output_port()),
               ("reference", reference.get_output_port(0)),
               ("diagnostics", controller.GetOutputPort("diagnostics"))]
    signals += list(extra_handles.get("log_ports", {}).items())
    sizes = [port.size() for _, port in signals]
    wired = [(key, port) for key, port in signals if port.size() > 0]
    sink = builder.AddNamedSystem("log", VectorLogSink(sum(sizes), period))
    if len(wired) == 1:
        builder.Connect(wired[0][1], sink.get_input_port())
    elif wired:
        mux = builder.AddNamedSystem("log_signals", Multiplexer([port.size() for _, port in wired]))
        for i, (_, port) in enumerate(wired):
            builder.Connect(port, mux.get_input_port(i))
        builder.Connect(mux.get_output_port(0), sink.get_input_port())
    loggers, start = {}, 0
    for (key, _), size in zip(signals, sizes):
        loggers[key] = LoggedSignal(sink, start, start + size)
        start += size

    diagram = builder.Build()
    diagram.set_name("closed_loop")
    return ClosedLoop(diagram, plant, partition, controller, sensor, estimator, reference, loggers,
                      period, gap, seed, limit, extra=extra_handles, push=push,
                      joint_damping=damping)
