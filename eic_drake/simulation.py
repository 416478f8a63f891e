"""Run a closed loop with Drake's ``Simulator``: ``AdvanceTo`` in chunks, the bounds checked on the log.

The integrator is set by a Drake ``SimulatorConfig`` (``ApplySimulatorConfig``; steps
never exceed the control period). The run advances in chunks of whole control periods
(:data:`CHECK_INTERVAL`) that end on sample times, so the integrator takes the steps of
one ``AdvanceTo(duration)``. After each chunk the plant states the ``state`` logger
recorded are checked (:class:`~eic_drake.monitor.RunCheck`, docs/simulation.md#monitor);
the log ends at the first sample past a bound, with status

- ``"diverged"``: a non-finite plant state, an unactuated coordinate beyond
  ``unactuated_bound`` (balance lost) or an actuated one beyond ``actuated_bound``; also
  a non-finite input refused by ``MultibodyPlant``;
- ``"wall_limit"``: the wall clock passed ``wall_limit`` seconds (an unstable sampled
  loop can make an error-controlled integrator crawl);
- ``"interrupted"``: a ``KeyboardInterrupt`` (Ctrl-C) during the run;

otherwise ``"ok"``. The loggers keep everything up to the stop. The impact disturbance
is a block of the diagram (:class:`~eic_drake.push.PushForce`), not a step of this loop.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Optional

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from .closed_loop import ClosedLoop
from .monitor import RunCheck
from . import interrupts
from .errors import ConfigurationError
from .push import Impact
from .schema import check_simulate_inputs

__all__ = ["Impact", "RunLog", "STATUSES", "WALL_LIMIT", "simulate", "make_simulator", "fixed_step_rk2"]

#: Wall-clock seconds after which a run stops with status ``wall_limit`` (not scaled by duration).
WALL_LIMIT = 600.0

#: Simulated seconds between two checks of the logged samples (rounded to whole control periods).
CHECK_INTERVAL = 0.05

#: Every status a run can end with (``unbalanced`` is set by the analysis of a finished run).
STATUSES = ("ok", "diverged", "wall_limit", "interrupted", "unbalanced")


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
        ``"ok"``, ``"diverged"``, ``"wall_limit"`` or ``"interrupted"`` (:data:`STATUSES`).
    diverged_at : float or None
        Time the run stopped early (any status but ``ok``).
    reason : str
        Why it stopped (empty when ok).
    wall_s : float
        Wall-clock seconds of the simulation.
    integrator_stats : dict
        The run's integrator and simulator counts: ``steps``, ``derivative_evaluations``,
        ``error_control_shrinkages`` (step cuts), ``publishes``, ``discrete_updates``
        (docs/simulation.md#speed).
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
    integrator_stats: dict = dataclasses.field(default_factory=dict)


def fixed_step_rk2() -> SimulatorConfig:
    """Fixed-step RK2 at the control period: the default of the shipped platforms' experiments.

    ``SimulatorConfig(integration_scheme="runge_kutta2", use_error_control=False)``; the
    step is the control period because :func:`make_simulator` caps ``max_step_size`` at
    it. The evidence (one-period error 56–9900× below the encoder step, errors of the
    README rows unchanged over 5 seeds) is in docs/simulation.md#integrator.

    Returns
    -------
    SimulatorConfig
    """
    return SimulatorConfig(integration_scheme="runge_kutta2", use_error_control=False)


def make_simulator(loop: ClosedLoop, context, config: Optional[SimulatorConfig] = None) -> Simulator:
    """A ``Simulator`` of the loop with ``config`` applied; steps capped at the control period.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop.
    context : Context
        Its root context (:meth:`ClosedLoop.create_context`).
    config : SimulatorConfig, optional
        Drake's integrator settings (default ``SimulatorConfig()``: error-controlled RK3,
        accuracy 1e-4); ``max_step_size`` is lowered to the control period when larger;
        ``start_time`` is not used (the run starts at the context's time).

    Returns
    -------
    Simulator
    """
    config = SimulatorConfig() if config is None else config
    simulator = Simulator(loop.diagram, context)
    start = context.get_time()
    ApplySimulatorConfig(config, simulator)
    # ApplySimulatorConfig also sets the time to ``start_time``; a run starts where its
    # context is (0 for a new run, t for a clone taken at t).
    simulator.get_mutable_context().SetTime(start)
    integrator = simulator.get_mutable_integrator()
    integrator.set_maximum_step_size(min(float(config.max_step_size), loop.period))
    if config.use_error_control:
        integrator.request_initial_step_size_target(integrator.get_maximum_step_size() / 2)
    return simulator


def simulate(loop: ClosedLoop, duration: float, q0, v0, *, impact: Optional[Impact] = None,
             unactuated_bound: float = 1.2, actuated_bound: Optional[float] = None,
             wall_limit: Optional[float] = None, progress: bool = False,
             bem_guess=None, label: str = "", fixed_step: bool = False,
             simulator_config: Optional[SimulatorConfig] = None, upright=None) -> RunLog:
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
        Must be ``None`` or the loop's own push: the push is a block of the diagram, given
        to :func:`~eic_drake.closed_loop.build_closed_loop` (``impact=``).
    unactuated_bound : float
        Balance is lost when an unactuated controller coordinate exceeds this (rad).
    actuated_bound : float, optional
        Also stop when an actuated coordinate exceeds this.
    wall_limit : float, optional
        Wall-clock seconds before the run stops with status ``wall_limit`` (default
        :data:`WALL_LIMIT`, whatever the duration).
    progress : bool
        Print a progress line to stderr every simulated second.
    bem_guess : (m,) array_like, optional
        Initial BEM warm start (controller coordinates).
    label : str
        Name shown in the progress lines.
    fixed_step : bool
        Shortcut: fixed steps (``use_error_control = False``) with the given or default config.
    simulator_config : SimulatorConfig, optional
        Integrator settings (:func:`make_simulator`).
    upright : (N,) array_like, optional
        The balanced configuration (plant order) the bounds are measured from (default 0,
        docs/robots.md#upright).

    Returns
    -------
    RunLog
        Logs up to the end or to the stop, with the status.
    """
    if impact is not None and impact != loop.impact:
        raise ConfigurationError("the push is a block of the diagram: build the loop with impact=... "
                                 "(build_closed_loop) instead of passing it to simulate()")
    wall_limit = WALL_LIMIT if wall_limit is None else wall_limit
    # Lengths, finite values and ranges before anything reaches C++ (docs/errors.md#validation).
    q0, v0, bem_guess = check_simulate_inputs(loop, duration, q0, v0, bem_guess, wall_limit)
    wall_limit = float(wall_limit)
    # The encoder's noise is drawn before the run: up to its end (docs/simulation.md#the-pre-drawn-noise).
    loop.sensor.cover_noise(duration)
    context = loop.create_context(q0, v0)
    controller = loop.controller
    if bem_guess is not None:
        controller.initial_bem_guess(controller.GetMyMutableContextFromRoot(context), bem_guess)
    controller.profiler.reset()
    if fixed_step:
        config = SimulatorConfig() if simulator_config is None else simulator_config
        simulator_config = SimulatorConfig(**{f.name: getattr(config, f.name) for f in SimulatorConfig.__fields__})
        simulator_config.use_error_control = False
    simulator = make_simulator(loop, context, simulator_config)

    T = controller.model.coordinates.T
    n = loop.partition.n
    N = len(loop.partition.joint_names)
    q_up = np.zeros(N) if upright is None else np.asarray(upright, float)
    bounds = RunCheck(T[n:], T[:n], q_up, unactuated_bound, actuated_bound)
    state = {"status": "ok", "reason": "", "next_mark": 1.0, "printed": -1.0}
    start = time.perf_counter()
    period = loop.period
    chunk = max(1, int(round(CHECK_INTERVAL / period)))
    state_sink = loop.loggers["state"]
    checked = 0
    cut = None  # samples kept when a bound was crossed (the crossing sample included)

    def scan():
        # The samples the state logger recorded since the last look, in order.
        nonlocal checked, cut
        log = state_sink.FindLog(context)
        total = log.num_samples()
        hit = bounds.first_violation(log.data(), checked, total)
        checked = total
        if hit is None:
            return False
        cut = hit[0] + 1
        state["status"], state["reason"], state["at"] = "diverged", hit[1], float(log.sample_times()[hit[0]])
        return True

    # A Ctrl-C is counted as well as raised (interrupts.recorded): if the KeyboardInterrupt is
    # lost on its way through Drake's C++ (raised where Python can only print it), the check
    # after the chunk stops the run.
    pending = interrupts.pending
    try:
        with interrupts.recorded():
            simulator.Initialize()
            k = 0
            while True:
                k += chunk
                # Chunk ends are sample times, k T exactly as Drake computes its periodic
                # event times, so the steps are those of one AdvanceTo(duration).
                target = k * period
                final = not target < duration
                simulator.AdvanceTo(duration if final else target)
                if scan():
                    break
                if pending():
                    state["status"], state["reason"] = "interrupted", "interrupted (signal)"
                    break
                t = context.get_time()
                wall = time.perf_counter() - start
                if wall > wall_limit:
                    state["status"], state["reason"] = "wall_limit", f"wall-clock limit ({wall_limit:g} s) reached"
                    break
                if progress and not final and t >= state["next_mark"] - 1e-12:
                    # The next progress mark is computed, not taken from a stored list.
                    print(f"  {label} t = {t:5.1f} / {duration:g} s  ({wall:5.1f} s wall)", file=sys.stderr, flush=True)
                    state["next_mark"] = math.floor(t + 1e-12) + 1.0
                    state["printed"] = t
                if final:
                    break
    except KeyboardInterrupt:
        if not scan():
            state["status"], state["reason"] = "interrupted", "interrupted (KeyboardInterrupt)"
    except RuntimeError as exc:
        # A bound crossed earlier in the chunk ends the run there (the check once per period
        # would have stopped it before this error).
        if not scan():
            # MultibodyPlant refuses a NaN actuation (or applied force) before the check
            # sees it: the run diverged here; keep the log up to this time.
            if "NaN" not in str(exc):
                raise
            state["status"] = "diverged"
            state["reason"] = f"non-finite input: {str(exc).strip().splitlines()[0]}"
            state["refused"] = True
    except Exception:
        if not scan():
            raise
    wall = time.perf_counter() - start
    stopped = state["status"] != "ok"
    if progress and not stopped and state["printed"] < duration - 1e-9:
        print(f"  {label} t = {duration:5.1f} / {duration:g} s  ({wall:5.1f} s wall)", file=sys.stderr, flush=True)
    logs = {k: sink.FindLog(context) for k, sink in loop.loggers.items()}
    if state.get("refused"):
        # A NaN input refused by the plant: publish the final state (the updated input
        # included), so the log shows the input that stopped the run.
        loop.diagram.ForcedPublish(context)
    # An interrupt can land between two loggers' publishes: keep the samples every logger has.
    keep = min(log.num_samples() for log in logs.values()) if state["status"] == "interrupted" else None
    if cut is not None:
        keep = cut
    data = {k: log.data()[:, :keep].T for k, log in logs.items()}
    t = logs["state"].sample_times()[:keep]
    extra = {k: data[k] for k in data if k not in ("state", "estimate", "u", "reference", "diagnostics")}
    diverged_at = state.get("at", float(context.get_time())) if stopped else None
    return RunLog(t=t, state=data["state"], estimate=data["estimate"],
                  u=data["u"], reference=data["reference"],
                  diagnostics=data["diagnostics"], extra=extra,
                  status=state["status"], diverged_at=diverged_at,
                  reason=state["reason"], wall_s=wall, integrator_stats=_stats(simulator))


def _stats(simulator) -> dict:
    ig = simulator.get_integrator()
    return {"steps": int(ig.get_num_steps_taken()),
            "derivative_evaluations": int(ig.get_num_derivative_evaluations()),
            "error_control_shrinkages": int(ig.get_num_step_shrinkages_from_error_control()),
            "publishes": int(simulator.get_num_publishes()),
            "discrete_updates": int(simulator.get_num_discrete_updates())}
