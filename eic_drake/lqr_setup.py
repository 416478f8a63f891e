"""Scenario and closed-loop builder of the LQR baseline experiments."""

import dataclasses

import numpy as np

from .controllers.lqr import LqrController
from .eic_setup import physical_model
from .experiment import Setup, closed_loop_setup, reference_terms
from .motor import DcMotorParameters
from .scenario import Scenario


@dataclasses.dataclass
class LqrWeights:
    """Diagonal LQR weights: ``q`` for ``[q; q̇]`` (controller coordinates), ``r`` per input.

    Attributes
    ----------
    q : list of float
        2N state weights, ``[q; q̇]`` in controller coordinates.
    r : list of float
        n input weights.
    feedforward : str
        ``regulator`` (output regulation for the reference's frequencies, default) or
        ``steady_state`` (see docs/baselines.md#lqr).
    """

    q: list[float] = dataclasses.field(default_factory=list)
    r: list[float] = dataclasses.field(default_factory=list)
    feedforward: str = "regulator"


@dataclasses.dataclass
class LqrScenario(Scenario):
    """An LQR tracking baseline. ``gains.kp1``/``kd1`` only define the comparison BEM.

    Attributes
    ----------
    lqr : LqrWeights
        The LQR weights.
    coordinates : str
        ``joint`` or ``absolute`` (as :class:`~eic_drake.eic_setup.EicScenario`).
    motor : bool
        DC motor between the amplifier and the robot (``u`` in volts).
    """

    lqr: LqrWeights = dataclasses.field(default_factory=LqrWeights)
    coordinates: str = "joint"
    motor: bool = False


def build_lqr_setup(scenario: LqrScenario, extra=None) -> Setup:
    """Closed loop of the LQR baseline for a scenario (same plant, gap and sensing as EIC).

    Parameters
    ----------
    scenario : LqrScenario
        The scenario.
    extra : callable, optional
        Passed to :func:`~eic_drake.closed_loop.build_closed_loop`.

    Returns
    -------
    Setup
    """
    motor = DcMotorParameters(voltage_limit=scenario.input_limit) if scenario.motor else None
    model = physical_model(scenario, motor)

    def factory(partition):
        return LqrController(model, scenario.rate, scenario.lqr.q, scenario.lqr.r,
                             bem_gains=(scenario.gains.kp1, scenario.gains.kd1),
                             reference_terms=reference_terms(scenario, model.partition),
                             feedforward=scenario.lqr.feedforward)

    return closed_loop_setup(scenario, factory, model, motor=motor, extra=extra)


@dataclasses.dataclass
class TvlqrScenario(LqrScenario):
    """Time-varying LQR along a feasible trajectory (docs/baselines.md#tvlqr).

    Attributes
    ----------
    trajectory_from : str
        Experiment whose closed loop, run on the controller's own model (gap ``none``, no
        push, same robot, reference, initial state and duration), gives the nominal
        trajectory: a simulation of the model, so dynamically feasible for it.
    """

    trajectory_from: str = ""


def feasible_trajectory(scenario: TvlqrScenario) -> tuple:
    """``(t, x0, u0)`` of the model's rollout (plant order; ``u0[i]`` held over ``[t_i, t_{i+1})``).

    Parameters
    ----------
    scenario : TvlqrScenario
        Its ``trajectory_from``, robot, reference, initial state, duration and seed.

    Raises
    ------
    ConfigurationError
        If the source experiment is unknown, or its rollout does not stay balanced.
    """
    from .errors import ConfigurationError
    from .experiment import get_experiment, log_arrays, make_scenario
    from .simulation import simulate

    over = {"robot": scenario.robot, "gap": "none", "gap_options": {}, "disturbance": None,
            "reference": dict(scenario.reference), "initial_state": dict(scenario.initial_state),
            "initial_velocity": dict(scenario.initial_velocity), "duration": scenario.duration,
            "seed": scenario.seed, "rate": scenario.rate}
    source = make_scenario(scenario.trajectory_from, over)
    setup = get_experiment(scenario.trajectory_from).build(source)
    log = simulate(setup.loop, source.duration, setup.q0, setup.v0, unactuated_bound=setup.unactuated_bound,
                   actuated_bound=setup.actuated_bound, bem_guess=setup.bem_guess,
                   label=f"{scenario.trajectory_from} (nominal trajectory)")
    if log.status != "ok":
        raise ConfigurationError(f"nominal trajectory from '{scenario.trajectory_from}' {log.status} "
                                 f"at {log.diverged_at} s: not a trajectory to track")
    arrays = log_arrays(setup.loop, log)
    x0 = np.hstack([arrays["q"], arrays["v"]])
    u = np.asarray(arrays["u"], float)
    u0 = np.vstack([u[1:], u[-1:]])  # the logger at t_{k+1} holds the input applied over [t_k, t_{k+1})
    return np.asarray(arrays["t"], float), x0, u0


def build_tvlqr_setup(scenario: TvlqrScenario, extra=None) -> Setup:
    """Closed loop of the TVLQR baseline (same plant, gap and sensing as the EIC rows).

    Parameters
    ----------
    scenario : TvlqrScenario
        The scenario.
    extra : callable, optional
        Passed to :func:`~eic_drake.closed_loop.build_closed_loop`.

    Returns
    -------
    Setup
    """
    from .controllers.lqr import TvlqrController
    from .robots import make_plant

    motor = DcMotorParameters(voltage_limit=scenario.input_limit) if scenario.motor else None
    model = physical_model(scenario, motor)
    t, x0, u0 = feasible_trajectory(scenario)

    def factory(partition):
        return TvlqrController(model, scenario.rate, scenario.lqr.q, scenario.lqr.r, t, x0, u0,
                               make_plant(scenario.robot), bem_gains=(scenario.gains.kp1, scenario.gains.kd1))

    return closed_loop_setup(scenario, factory, model, motor=motor, extra=extra)
