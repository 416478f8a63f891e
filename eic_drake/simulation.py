"""Run a closed loop with Drake's ``Simulator``: divergence monitor, impact, progress, logs.

A run ends early with status ``"diverged"`` when a ``Simulator`` monitor sees a non-finite
plant state, an unactuated coordinate beyond ``unactuated_bound`` (balance lost), an
actuated coordinate beyond ``actuated_bound``, or the wall-clock guard expire (an unstable
sampled loop can make the integrator crawl, SPEC.md 9). The loggers keep everything up to
that time.

The impact disturbance is a short horizontal force at a tip point of a body (SPEC.md 11:
1 N for 50 ms = 0.05 N s), applied through the plant's ``applied_spatial_force`` input,
fixed for ``[t, t + duration)``; its direction is the horizontal motion of the tip under
the last unactuated joint (it pushes the pendulum over).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Optional

import numpy as np
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from .closed_loop import ClosedLoop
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


@dataclasses.dataclass
class RunLog:
    """What a run recorded (all sampled at the control period).

    Attributes
    ----------
    t : (T,) ndarray
        Sample times (s).
    state : (T, 2N) ndarray
        True plant state ``[q; v]`` (plant joint order).
    estimate : (T, 2N) ndarray
        The estimator's state.
    u : (T, n) ndarray
        Applied input after saturation (controller units).
    reference : (T, 3n) ndarray
        ``[q_a^d, q̇_a^d, q̈_a^d]``.
    diagnostics : (T, k) ndarray
        The controller's ``diagnostics`` output (names in ``controller.diagnostics_names``).
    extra : dict
        Extra logged signals (name -> (T, k) ndarray).
    status : str
        ``"ok"`` or ``"diverged"``.
    diverged_at : float or None
        Time the run stopped, if it diverged.
    reason : str
        Why it stopped (empty when ok).
    wall_s : float
        Wall-clock seconds of the simulation.
    """

    t: np.ndarray
    state: np.ndarray
    estimate: np.ndarray
    u: np.ndarray
    reference: np.ndarray
    diagnostics: np.ndarray
    extra: dict
    status: str
    diverged_at: Optional[float]
    reason: str
    wall_s: float


def _impact_force(loop: ClosedLoop, context, impact: Impact):
    plant = loop.plant
    pc = plant.GetMyContextFromRoot(context)
    body = plant.GetBodyByName(impact.body)
    J = plant.CalcJacobianTranslationalVelocity(
        pc, JacobianWrtVariable.kV, body.body_frame(), np.asarray(impact.point, float),
        plant.world_frame(), plant.world_frame())
    joint = plant.GetJointByName(loop.partition.unactuated_names[-1])
    direction = J[:, joint.velocity_start()].copy()
    direction[2] = 0.0
    norm = np.linalg.norm(direction)
    direction = direction / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
    f = ExternallyAppliedSpatialForce()
    f.body_index = body.index()
    f.p_BoBq_B = np.asarray(impact.point, float)
    f.F_Bq_W = SpatialForce(np.zeros(3), direction * impact.impulse / impact.duration)
    return f


def simulate(loop: ClosedLoop, duration: float, q0, v0, *, impact: Optional[Impact] = None,
             unactuated_bound: float = 1.2, actuated_bound: Optional[float] = None,
             wall_limit: Optional[float] = None, progress: bool = False,
             bem_guess=None, label: str = "", fixed_step: bool = False, upright=None) -> RunLog:
    """Simulate ``duration`` seconds from ``(q0, v0)`` (plant order) and return the log.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop (:func:`~eic_drake.closed_loop.build_closed_loop`).
    duration : float
        Simulated seconds (> 0).
    q0, v0 : (N,) array_like
        Initial plant positions and velocities.
    impact : Impact, optional
        Tip push.
    unactuated_bound : float
        Balance is lost when an unactuated controller coordinate exceeds this (rad).
    actuated_bound : float, optional
        Also stop when an actuated coordinate exceeds this.
    wall_limit : float, optional
        Wall-clock seconds before the run is stopped as diverged (default 60 + 20 × duration).
    progress : bool
        Print a progress line to stderr every simulated second.
    bem_guess : (m,) array_like, optional
        Initial BEM warm start (controller coordinates).
    label : str
        Name shown in the progress lines.
    fixed_step : bool
        Run the integrator in fixed-step mode (one step per control period) instead of
        error control.
    upright : (N,) array_like, optional
        The balanced configuration (plant order) the bounds are measured from (default 0).

    Returns
    -------
    RunLog
        Logs up to the end or to the divergence, with the status.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ConfigurationError(f"duration must be positive, got {duration}")
    q0 = np.asarray(q0, float)
    v0 = np.asarray(v0, float)
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(v0))):
        raise ConfigurationError("initial state is not finite")
    context = loop.create_context(q0, v0)
    controller = loop.controller
    if bem_guess is not None and hasattr(controller, "initial_bem_guess"):
        controller.initial_bem_guess(controller.GetMyMutableContextFromRoot(context), bem_guess)
    plant = loop.plant
    simulator = Simulator(loop.diagram, context)
    integrator = simulator.get_mutable_integrator()
    integrator.set_maximum_step_size(loop.period)
    integrator.request_initial_step_size_target(loop.period / 2)
    if fixed_step:
        integrator.set_fixed_step_mode(True)

    coords = getattr(getattr(controller, "model", None), "coordinates", None)
    T = coords.T if coords is not None else loop.partition.permutation()
    n = loop.partition.n
    N = len(loop.partition.joint_names)
    wall_limit = 60.0 + 20.0 * duration if wall_limit is None else wall_limit
    start = time.perf_counter()
    status = {"reason": ""}

    Tu = T[n:]
    Ta = T[:n]
    q_up = np.zeros(N) if upright is None else np.asarray(upright, float)

    def monitor(root_context):
        x = plant_context.get_continuous_state_vector().CopyToVector()
        if not math.isfinite(float(x @ x)):
            status["reason"] = "non-finite plant state"
            return EventStatus.ReachedTermination(loop.diagram, status["reason"])
        if np.abs(Tu @ (x[:N] - q_up)).max() > unactuated_bound:
            status["reason"] = f"balance lost: |q_u - upright| > {unactuated_bound} rad"
            return EventStatus.ReachedTermination(loop.diagram, status["reason"])
        if actuated_bound is not None and np.abs(Ta @ (x[:N] - q_up)).max() > actuated_bound:
            status["reason"] = f"actuated coordinate beyond {actuated_bound}"
            return EventStatus.ReachedTermination(loop.diagram, status["reason"])
        if time.perf_counter() - start > wall_limit:
            status["reason"] = f"wall-clock guard ({wall_limit:.0f} s) expired"
            return EventStatus.ReachedTermination(loop.diagram, status["reason"])
        return EventStatus.Succeeded()

    plant_context = plant.GetMyMutableContextFromRoot(context)
    simulator.set_monitor(monitor)
    simulator.Initialize()
    marks = sorted(set([float(k) for k in range(1, int(np.ceil(duration)))] + [duration]))
    if impact is not None and 0 <= impact.time < duration:
        marks = sorted(set(marks + [impact.time, min(impact.time + impact.duration, duration)]))
    force_port = plant.get_applied_spatial_force_input_port()
    force_port.FixValue(plant_context, [])
    terminated = False
    for mark in marks:
        try:
            result = simulator.AdvanceTo(mark)
        except RuntimeError as exc:
            # MultibodyPlant refuses a NaN actuation (or applied force) before the monitor
            # sees it: the run diverged here; keep the log up to this time.
            if "NaN" not in str(exc):
                raise
            status["reason"] = f"non-finite input: {str(exc).strip().splitlines()[0]}"
            terminated = True
            break
        if result.reason() == result.ReturnReason.kReachedTerminationCondition:
            terminated = True
            break
        if impact is not None:
            if abs(mark - impact.time) < 1e-12:
                force_port.FixValue(plant_context, [_impact_force(loop, context, impact)])
            elif abs(mark - (impact.time + impact.duration)) < 1e-12:
                force_port.FixValue(plant_context, [])
        if progress:
            print(f"  {label} t = {mark:5.1f} / {duration:g} s  ({time.perf_counter() - start:5.1f} s wall)",
                  file=sys.stderr, flush=True)
    wall = time.perf_counter() - start
    if terminated:
        # Publish the final state so the log reaches the termination time.
        loop.diagram.ForcedPublish(context)
    logs = {k: sink.FindLog(context) for k, sink in loop.loggers.items()}
    t = logs["state"].sample_times()
    extra = {k: logs[k].data().T for k in logs if k not in ("state", "estimate", "u", "reference", "diagnostics")}
    return RunLog(t=t, state=logs["state"].data().T, estimate=logs["estimate"].data().T,
                  u=logs["u"].data().T, reference=logs["reference"].data().T,
                  diagnostics=logs["diagnostics"].data().T, extra=extra,
                  status="diverged" if terminated else "ok",
                  diverged_at=float(context.get_time()) if terminated else None,
                  reason=status["reason"], wall_s=wall)
