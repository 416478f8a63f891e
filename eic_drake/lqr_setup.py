"""Scenario and closed-loop builder of the LQR baseline experiments."""

import dataclasses
from typing import Optional

from .closed_loop import build_closed_loop
from .controllers.lqr import LqrController
from .dynamics import MultibodyDynamics
from .eic_setup import coordinate_change
from .experiment import Setup, impact_of, initial_conditions, reference_terms
from .motor import DcMotorParameters
from .robots import make_plant, partition_of
from .scenario import Scenario
from .trajectory import SumOfSinusoids


@dataclasses.dataclass
class LqrWeights:
    """Diagonal LQR weights: ``q`` for ``[q; q̇]`` (controller coordinates), ``r`` per input.

    Attributes
    ----------
    q : list of float
        2N state weights, ``[q; q̇]`` in controller coordinates.
    r : list of float
        n input weights.
    """

    q: list[float] = dataclasses.field(default_factory=list)
    r: list[float] = dataclasses.field(default_factory=list)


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
    plant = make_plant(scenario.robot)
    J, names = coordinate_change(scenario, partition_of(plant))
    model = MultibodyDynamics(plant, J, names, actuator=motor.actuator_map() if motor else None)

    def factory(partition):
        return LqrController(model, scenario.rate, scenario.lqr.q, scenario.lqr.r,
                             bem_gains=(scenario.gains.kp1, scenario.gains.kd1))

    terms = reference_terms(scenario, model.partition)
    loop = build_closed_loop(scenario.robot, factory, rate=scenario.rate, gap=scenario.reality_gap(),
                             seed=scenario.seed, reference_terms=terms, input_limit=scenario.input_limit,
                             estimator_bandwidth=scenario.estimator_bandwidth, motor=motor, extra=extra)
    q0, v0 = initial_conditions(scenario, loop.partition, SumOfSinusoids(terms))
    return Setup(loop=loop, q0=q0, v0=v0, impact=impact_of(scenario, scenario.robot),
                 input_unit="V" if motor is not None else model.actuator.unit,
                 unactuated_bound=scenario.unactuated_bound, actuated_bound=scenario.actuated_bound)
