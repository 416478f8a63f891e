"""The reality gap between the simulated robot and the controller's model (docs/platforms.md).

Each option is named, seeded and switchable (:class:`RealityGap`):

- ``parameter_error``: every body's mass and rotational inertia of the *simulated* plant
  are scaled by ``1 ± parameter_error`` (sign drawn per body and quantity from ``seed``),
  through the plant context's parameters (``RigidBody.SetSpatialInertiaInBodyFrame``);
  ``com_error`` scales each centre-of-mass offset by ``1 ± com_error`` the same way.
- ``coulomb_*``, ``viscous_*``: joint friction ``τ_f = −F_c sat(q̇ / v_s) − b q̇``. In the
  closed loop the Coulomb term drives the plant's ``applied_generalized_force`` port
  (:class:`CoulombFriction`, two C++ primitives; regularised linearly below
  ``v_s = friction_velocity``) and the viscous term is added to the joints' damping in
  the plant context (:func:`viscous_damping`); :class:`JointFriction` is the unfolded
  form of both (docs/simulation.md#friction).
- ``encoder_counts``: position quantisation to ``2π / counts`` rad (revolute joints) or
  ``1e-5 m`` per count-equivalent for prismatic joints (``linear_resolution``).
- ``noise_std``: Gaussian position noise (rad or m), seeded.
- ``delay_steps``: control periods of measurement delay.

Presets ``none``, ``mild``, ``hardware`` (:func:`gap_preset`); the default of every
experiment is ``mild``. Friction magnitudes are per robot, read from its description file
(``friction``, docs/robots.md#schema; generic defaults for a robot without one).
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, RotationalInertia, SpatialInertia
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, MatrixGain, Saturation

from .errors import ConfigurationError
from .robots import Partition


@dataclasses.dataclass
class RealityGap:
    """Options of the reality gap (all off by default = preset ``none``).

    Attributes
    ----------
    parameter_error : float
        Fraction by which every body's mass and rotational inertia are scaled, ``1 ± e``.
    com_error : float
        Fraction by which every centre-of-mass offset is scaled, ``1 ± e``.
    coulomb_actuated, coulomb_unactuated : float
        Coulomb friction ``F_c`` of actuated / unactuated joints (N m, or N for prismatic).
    viscous_actuated, viscous_unactuated : float
        Viscous friction ``b`` of actuated / unactuated joints (N m s/rad or N s/m),
        on top of the URDF damping that the model knows.
    friction_velocity : float
        ``v_s``: Coulomb friction is linear below this speed (rad/s or m/s).
    encoder_counts : int
        Counts per revolution of revolute joints (0: no quantisation).
    linear_resolution : float
        Quantisation step of prismatic joints (m) when ``encoder_counts > 0``.
    noise_std : float
        Standard deviation of the Gaussian position noise (rad or m).
    delay_steps : int
        Control periods of measurement delay.
    """

    parameter_error: float = 0.0
    com_error: float = 0.0
    coulomb_actuated: float = 0.0
    coulomb_unactuated: float = 0.0
    viscous_actuated: float = 0.0
    viscous_unactuated: float = 0.0
    friction_velocity: float = 0.01
    encoder_counts: int = 0
    linear_resolution: float = 1e-5
    noise_std: float = 0.0
    delay_steps: int = 0

    def validate(self):
        """Raise :class:`ConfigurationError` for a negative or non-finite option."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not np.isfinite(value) or value < 0:
                raise ConfigurationError(f"reality gap option '{field.name}' must be finite and >= 0, got {value}")
        if self.parameter_error >= 1 or self.com_error >= 1:
            raise ConfigurationError("parameter_error and com_error must be below 1 (a fraction)")
        if self.friction_velocity <= 0:
            raise ConfigurationError("friction_velocity must be > 0")
        return self

    @property
    def has_friction(self) -> bool:
        return any(getattr(self, k) > 0 for k in
                   ("coulomb_actuated", "coulomb_unactuated", "viscous_actuated", "viscous_unactuated"))


PRESETS = ("none", "mild", "hardware")


def gap_preset(name: str, robot: str = "", description: str = "") -> RealityGap:
    """A named preset for a robot.

    ``none``: identical plant and model, exact sensing.
    ``mild``: ±5 % mass/inertia, ¼ of the hardware friction, 4096-count encoders,
    0.5 mrad noise, no delay.
    ``hardware`` (a calibrated guess of a lab robot): ±20 % mass/inertia, ±5 % centre of
    mass, full friction, 4096-count encoders, 1 mrad noise, one period of delay.

    Parameters
    ----------
    name : str
        ``none``, ``mild`` or ``hardware``.
    robot : str
        Shipped robot name, robot file or ``package://`` URL: its description file's
        ``friction`` (calibration notes there); empty or no description: the generic values
        :data:`eic_drake.robot_description.GENERIC_FRICTION`.
    description : str
        Explicit description file (scenario key ``description``).

    Returns
    -------
    RealityGap
    """
    from .robot_description import GENERIC_FRICTION, robot_description

    if name not in PRESETS:
        raise ConfigurationError(f"unknown reality-gap preset '{name}': use one of {', '.join(PRESETS)}")
    values = robot_description(robot, description).friction_values() if robot else GENERIC_FRICTION
    fc_a, fc_u, b_a, b_u = values
    if name == "none":
        return RealityGap()
    if name == "mild":
        return RealityGap(parameter_error=0.05, coulomb_actuated=fc_a / 4, coulomb_unactuated=fc_u / 4,
                          viscous_actuated=b_a / 4, viscous_unactuated=b_u / 4,
                          encoder_counts=4096, noise_std=5e-4, delay_steps=0)
    if name == "hardware":
        return RealityGap(parameter_error=0.20, com_error=0.05, coulomb_actuated=fc_a, coulomb_unactuated=fc_u,
                          viscous_actuated=b_a, viscous_unactuated=b_u,
                          encoder_counts=4096, noise_std=1e-3, delay_steps=1)
    raise ConfigurationError(f"unknown reality-gap preset '{name}': use one of {', '.join(PRESETS)}")


def parameter_factors(plant: MultibodyPlant, gap: RealityGap, seed: int) -> dict:
    """Seeded scale factors ``{body name: (mass, inertia, com)}`` for the robot's bodies.

    Parameters
    ----------
    plant : MultibodyPlant
        The (finalized) simulated plant.
    gap : RealityGap
        Its ``parameter_error`` and ``com_error``.
    seed : int
        Seed of the signs (one draw per body and quantity).
    """
    rng = np.random.default_rng([seed, 7919])
    factors = {}
    for i in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(i))
        if body.default_mass() <= 0:
            continue
        signs = rng.choice([-1.0, 1.0], size=3)
        factors[body.name()] = (1.0 + signs[0] * gap.parameter_error,
                                1.0 + signs[1] * gap.parameter_error,
                                1.0 + signs[2] * gap.com_error)
    return factors


def apply_parameter_errors(plant: MultibodyPlant, plant_context, gap: RealityGap, seed: int) -> dict:
    """Scale masses, inertias and centre-of-mass offsets of ``plant`` in ``plant_context``.

    Returns the factors used (``{body: (mass, inertia, com)}``); with zero errors the
    context is left untouched.

    Parameters
    ----------
    plant : MultibodyPlant
        The simulated plant.
    plant_context : Context
        Its context (the bodies' spatial inertias are parameters there).
    gap : RealityGap
        Its ``parameter_error`` and ``com_error``.
    seed : int
        Seed of the factors (:func:`parameter_factors`).
    """
    if gap.parameter_error == 0 and gap.com_error == 0:
        return {}
    factors = parameter_factors(plant, gap, seed)
    for name, (fm, fj, fc) in factors.items():
        body = plant.GetBodyByName(name)
        M = body.default_spatial_inertia()
        mass = M.get_mass() * fm
        com = M.get_com() * fc
        # Rotational inertia about the centre of mass, scaled.
        I_com = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3() * fj
        rot = RotationalInertia(I_com[0, 0], I_com[1, 1], I_com[2, 2], I_com[0, 1], I_com[0, 2], I_com[1, 2])
        body.SetSpatialInertiaInBodyFrame(plant_context, SpatialInertia.MakeFromCentralInertia(mass, com, rot))
    return factors


class JointFriction(Diagram):
    """Joint friction ``τ_f = −F_c sat(q̇ / v_s) − b q̇`` from C++ primitives.

    ``sat`` clips to ``[−1, 1]``: Coulomb friction regularised linearly below ``v_s``
    (continuous, so the integrator never sees a jump). Input ``plant_state`` ([q; q̇]),
    output ``generalized_force`` (plant order).

    Parameters
    ----------
    coulomb : (N,) array_like
        ``F_c`` per joint (N m or N), plant order.
    viscous : (N,) array_like
        ``b`` per joint (N m s/rad or N s/m).
    velocity_scale : float
        ``v_s`` (rad/s or m/s).
    """

    def __init__(self, coulomb, viscous, velocity_scale: float):
        super().__init__()
        fc = np.asarray(coulomb, float)
        b = np.asarray(viscous, float)
        N = fc.size
        select = np.hstack([np.zeros((N, N)), np.eye(N)])
        builder = DiagramBuilder()
        scaled = builder.AddNamedSystem("scaled_velocity", MatrixGain(select / velocity_scale))
        sat = builder.AddNamedSystem("sign", Saturation(-np.ones(N), np.ones(N)))
        coul = builder.AddNamedSystem("coulomb", MatrixGain(-np.diag(fc)))
        visc = builder.AddNamedSystem("viscous", MatrixGain(-np.diag(b) @ select))
        add = builder.AddNamedSystem("sum", Adder(2, N))
        builder.Connect(scaled.get_output_port(), sat.get_input_port())
        builder.Connect(sat.get_output_port(), coul.get_input_port())
        builder.Connect(coul.get_output_port(), add.get_input_port(0))
        builder.Connect(visc.get_output_port(), add.get_input_port(1))
        builder.ExportInput(scaled.get_input_port(), "plant_state_scaled")
        builder.ExportInput(visc.get_input_port(), "plant_state_viscous")
        builder.ExportOutput(add.get_output_port(), "generalized_force")
        builder.BuildInto(self)
        self.coulomb, self.viscous, self.velocity_scale = fc, b, velocity_scale

    def connect(self, builder, state_port, force_port):
        """Wire ``state_port`` → this block → ``force_port`` in ``builder``.

        Parameters
        ----------
        builder : DiagramBuilder
            The builder this block was added to.
        state_port : OutputPort
            The plant's state output ``[q; q̇]``.
        force_port : InputPort
            The plant's ``applied_generalized_force`` input.
        """
        builder.Connect(state_port, self.GetInputPort("plant_state_scaled"))
        builder.Connect(state_port, self.GetInputPort("plant_state_viscous"))
        builder.Connect(self.GetOutputPort("generalized_force"), force_port)


class CoulombFriction(Diagram):
    """Regularised Coulomb friction ``τ_c = sat_{±F_c}(−(F_c / v_s) q̇)`` from two C++ primitives.

    Equal to ``−F_c sat(q̇ / v_s)`` (the Coulomb term of :class:`JointFriction`) up to
    rounding: a ``MatrixGain`` ``−diag(F_c / v_s) [0 I]`` and a ``Saturation`` at
    ``±F_c``. Input ``plant_state`` ([q; q̇]), output ``generalized_force`` (plant order).

    Parameters
    ----------
    coulomb : (N,) array_like
        ``F_c`` per joint (N m or N), plant order.
    velocity_scale : float
        ``v_s`` (rad/s or m/s).
    """

    def __init__(self, coulomb, velocity_scale: float):
        super().__init__()
        fc = np.asarray(coulomb, float)
        N = fc.size
        gain = np.hstack([np.zeros((N, N)), -np.diag(fc / velocity_scale)])
        builder = DiagramBuilder()
        slope = builder.AddNamedSystem("slope", MatrixGain(gain))
        sat = builder.AddNamedSystem("limit", Saturation(-fc, fc))
        builder.Connect(slope.get_output_port(), sat.get_input_port())
        builder.ExportInput(slope.get_input_port(), "plant_state")
        builder.ExportOutput(sat.get_output_port(), "generalized_force")
        builder.BuildInto(self)
        self.coulomb, self.velocity_scale = fc, velocity_scale

    def connect(self, builder, state_port, force_port):
        """Wire ``state_port`` → this block → ``force_port`` in ``builder``.

        Parameters
        ----------
        builder : DiagramBuilder
            The builder this block was added to.
        state_port : OutputPort
            The plant's state output ``[q; q̇]``.
        force_port : InputPort
            The plant's ``applied_generalized_force`` input.
        """
        builder.Connect(state_port, self.GetInputPort("plant_state"))
        builder.Connect(self.GetOutputPort("generalized_force"), force_port)


def _friction_values(partition: Partition, gap: RealityGap):
    fc = np.array([gap.coulomb_actuated if a else gap.coulomb_unactuated for a in partition.actuated], float)
    b = np.array([gap.viscous_actuated if a else gap.viscous_unactuated for a in partition.actuated], float)
    return fc, b


def friction_system(partition: Partition, gap: RealityGap) -> Optional[CoulombFriction]:
    """The gap's Coulomb friction (plant order), or ``None`` when the gap has none.

    The viscous part is joint damping (:func:`viscous_damping`).

    Parameters
    ----------
    partition : Partition
        Which joints are actuated (they get the actuated friction values).
    gap : RealityGap
        The friction options.
    """
    fc, _ = _friction_values(partition, gap)
    if not np.any(fc > 0):
        return None
    return CoulombFriction(fc, gap.friction_velocity)


def unfolded_friction_system(partition: Partition, gap: RealityGap) -> Optional[JointFriction]:
    """The gap's whole friction as one block, Coulomb and viscous (the unfolded reference form).

    Parameters
    ----------
    partition : Partition
        Which joints are actuated (they get the actuated friction values).
    gap : RealityGap
        The friction options.
    """
    if not gap.has_friction:
        return None
    fc, b = _friction_values(partition, gap)
    return JointFriction(fc, b, gap.friction_velocity)


def viscous_damping(partition: Partition, gap: RealityGap) -> np.ndarray:
    """The gap's viscous friction ``b`` per joint (plant order), applied as joint damping.

    Parameters
    ----------
    partition : Partition
        Which joints are actuated (they get the actuated friction values).
    gap : RealityGap
        The friction options.
    """
    return _friction_values(partition, gap)[1]


def quantization_steps(partition: Partition, plant: MultibodyPlant, gap: RealityGap) -> np.ndarray:
    """Quantisation step per plant position (0 = none).

    Parameters
    ----------
    partition : Partition
        The robot's joints.
    plant : MultibodyPlant
        For the joint types (revolute: ``2π / encoder_counts``; else ``linear_resolution``).
    gap : RealityGap
        Its ``encoder_counts`` and ``linear_resolution``.
    """
    if gap.encoder_counts <= 0:
        return np.zeros(len(partition.joint_names))
    steps = []
    for name in partition.joint_names:
        joint = plant.GetJointByName(name)
        steps.append(2 * np.pi / gap.encoder_counts if joint.type_name() == "revolute" else gap.linear_resolution)
    return np.array(steps)
