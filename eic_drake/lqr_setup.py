"""Scenario and closed-loop builder of the LQR baseline experiments."""

import dataclasses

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
