"""Scenario types and the closed-loop builder shared by the EIC-family experiments.

:func:`build_eic_setup` turns an :class:`EicScenario` into a :class:`~eic_drake.experiment.Setup`:
the simulated robot with the reality gap, encoders, estimator, the reference source, an
EIC/NEIC/PEIC controller on a model (the URDF's physical model by default, optionally
behind a DC motor's input map), saturation and loggers.
"""


import dataclasses
from typing import Callable, Optional

import numpy as np

from .controllers.eic import EicGains, make_eic_family_controller
from .dynamics import DynamicsModel, MultibodyDynamics, absolute_angle_change
from .errors import ConfigurationError
from .experiment import Setup, closed_loop_setup
from .motor import DcMotorParameters
from .robots import make_plant, partition_of
from .scenario import Scenario

@dataclasses.dataclass
class EicScenario(Scenario):
    """An EIC-family experiment."""

    #: ``eic``, ``neic`` or ``peic``.
    controller: str = "eic"
    #: ``joint`` (the URDF's relative angles) or ``absolute`` (absolute link angles for
    #: the unactuated links, a constant coordinate change, docs/findings.md).
    coordinates: str = "joint"
    #: Velocities in the BEM's centrifugal terms: ``measured`` or ``reference`` (docs/findings.md).
    bem_velocity: str = "measured"
    #: Feed filtered BEM derivatives forward (docs/findings.md: destabilising; default off).
    bem_feedforward: bool = False
    #: DC motor between the amplifier and the arm (the Furuta's input is volts).
    motor: bool = False

    def validate(self):
        super().validate()
        if self.controller not in ("eic", "neic", "peic"):
            raise ConfigurationError(f"controller must be eic, neic or peic, got '{self.controller}'")
        if self.coordinates not in ("joint", "absolute"):
            raise ConfigurationError(f"coordinates must be 'joint' or 'absolute', got '{self.coordinates}'")
        if self.bem_velocity not in ("measured", "reference"):
            raise ConfigurationError(f"bem_velocity must be 'measured' or 'reference', got '{self.bem_velocity}'")
        return self


@dataclasses.dataclass
class NeicScenario(EicScenario):
    """NEIC: ``alpha`` weights the null-space tracking term.

    Attributes
    ----------
    controller : str
        ``"neic"``.
    alpha : float
        Weight ``α > 0`` of ``α V_n V_nᵀ v_ext`` (docs/controllers.md).
    """

    controller: str = "neic"
    alpha: float = 1.0

    def validate(self):
        super().validate()
        if not (np.isfinite(self.alpha) and self.alpha > 0):
            raise ConfigurationError(f"alpha must be > 0, got {self.alpha}")
        return self


@dataclasses.dataclass
class PeicScenario(EicScenario):
    """PEIC: ``q_au`` lists the actuated joints that balance (m of them).

    Attributes
    ----------
    controller : str
        ``"peic"``.
    q_au : list of str
        The m actuated joints that solve the unactuated rows (docs/controllers.md); the others track.
    """

    controller: str = "peic"
    q_au: list[str] = dataclasses.field(default_factory=lambda: ["theta2"])

    def validate(self):
        super().validate()
        if not isinstance(self.q_au, list) or not all(isinstance(x, str) for x in self.q_au):
            raise ConfigurationError(f"q_au must be a list of joint names, got {self.q_au!r}")
        return self


def coordinate_change(scenario: EicScenario, partition):
    """``(J, names)`` for the scenario's ``coordinates`` (``(None, None)`` for joint angles).

    Parameters
    ----------
    scenario : EicScenario
        Its ``coordinates`` (``joint`` or ``absolute``) and ``robot``.
    partition : Partition
        The robot's joints.

    Returns
    -------
    J : (N, N) ndarray or None
        ``q_p = J q'`` (absolute link angles of the description's ``absolute_chains``).
    names : list of str or None
        Coordinate names (``theta3_abs`` for an absolute angle).
    """
    from .robot_description import absolute_chains

    if scenario.coordinates == "joint":
        return None, None
    chains = absolute_chains(scenario.robot, getattr(scenario, "description", ""))
    if not chains:
        raise ConfigurationError(
            f"coordinates: absolute needs 'absolute_chains' in the robot's description file "
            f"(docs/robots.md#schema); {scenario.robot} has none: use 'joint'")
    J = absolute_angle_change(partition, chains)
    names = [f"{nm}_abs" if nm in chains else nm for nm in partition.joint_names]
    return J, names


def physical_model(scenario: EicScenario, motor: Optional[DcMotorParameters] = None) -> DynamicsModel:
    """The controller's physical model: the URDF (no gap), the scenario's coordinates, the motor's map.

    Parameters
    ----------
    scenario : EicScenario
        Its ``robot`` and ``coordinates``.
    motor : DcMotorParameters, optional
        Put the motor's voltage-to-torque map in the model (``u`` in volts).

    Returns
    -------
    MultibodyDynamics
    """
    from .robot_description import robot_weld

    plant = make_plant(scenario.robot, weld=robot_weld(scenario))
    J, names = coordinate_change(scenario, partition_of(plant))
    actuator = motor.actuator_map() if motor is not None else None
    return MultibodyDynamics(plant, J, names, actuator=actuator)


def check_motor_joints(scenario) -> None:
    """Refuse the DC motor on a robot whose actuated joints are not all revolute.

    Parameters
    ----------
    scenario : Scenario
        Its ``robot`` (and ``weld``, ``description``).
    """
    from .robot_description import robot_weld

    plant = make_plant(scenario.robot, weld=robot_weld(scenario))
    part = partition_of(plant, source=scenario.robot)
    prismatic = [j for j in part.actuated_names if plant.GetJointByName(j).type_name() != "revolute"]
    if prismatic:
        raise ConfigurationError(
            f"motor: the DC motor drives revolute joints, {', '.join(prismatic)} is "
            f"{plant.GetJointByName(prismatic[0]).type_name()}: set motor=false (direct effort in N)")


def build_eic_setup(scenario: EicScenario, model: Optional[DynamicsModel] = None,
                    variance_gains=None, extra: Optional[Callable] = None) -> Setup:
    """Closed loop of an EIC-family controller for a scenario.

    Parameters
    ----------
    scenario : EicScenario (or NeicScenario, PeicScenario)
    model : DynamicsModel, optional
        Controller model (default: :func:`physical_model`).
    variance_gains : VarianceGains, optional
        Variance-adaptive gains (the ``variance`` input is then wired by ``extra``).
    extra : callable, optional
        Passed to :func:`~eic_drake.closed_loop.build_closed_loop`.
    """
    motor = DcMotorParameters(voltage_limit=scenario.input_limit) if scenario.motor else None
    if motor is not None:
        check_motor_joints(scenario)
    if model is None:
        model = physical_model(scenario, motor)
    g = scenario.gains
    gains = EicGains(g.kp1, g.kd1, g.kp2, g.kd2)
    kwargs = dict(bem_velocity=scenario.bem_velocity, bem_feedforward=scenario.bem_feedforward,
                  variance_gains=variance_gains)

    def factory(partition):
        return make_eic_family_controller(
            scenario.controller, model, gains, scenario.rate,
            alpha=getattr(scenario, "alpha", 1.0), q_au=getattr(scenario, "q_au", None), **kwargs)

    return closed_loop_setup(scenario, factory, model, motor=motor, extra=extra)
