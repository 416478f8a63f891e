"""DC motor with gearbox (Quanser SRV02; docs/simulation.md#motor).

Torque at the joint from the motor voltage and the joint speed,

    τ = η_g K_g η_m k_t (V_m − K_g k_m θ̇) / R_m,

a static map (the electrical time constant L_m / R_m ≈ 70 µs is far below the 2.5 ms
control period and is neglected). :class:`DcMotor` is a Drake diagram of C++ primitives
(no Python in the integrator loop): input ports ``voltage`` and ``plant_state``, output
``torque``.

The closed loop uses the map folded (docs/simulation.md#motor): :class:`MotorGain`, the
stall term ``a V`` (``a = η_g K_g η_m k_t / R_m``, one ``Gain``), drives the plant, and the
back-EMF term ``− c θ̇`` (``c = a K_g k_m``) is viscous damping added to the motor joint's
damping in the plant context (:func:`motor_damping`). The two forms agree to rounding.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Gain, MatrixGain, Multiplexer

from .dynamics import ActuatorMap


@dataclasses.dataclass(frozen=True)
class DcMotorParameters:
    """SRV02 motor and gearbox parameters (SI units).

    Attributes
    ----------
    R_m : float
        Armature resistance (Ω).
    k_t : float
        Torque constant (N m / A).
    k_m : float
        Back-EMF constant (V s / rad).
    K_g : float
        Gear ratio.
    eta_g, eta_m : float
        Gearbox and motor efficiencies.
    voltage_limit : float
        Amplifier limit (V).
    """

    R_m: float = 2.6          # armature resistance, Ω
    k_t: float = 7.68e-3      # torque constant, N m / A
    k_m: float = 7.68e-3      # back-EMF constant, V s / rad
    K_g: float = 70.0         # gear ratio
    eta_g: float = 0.90       # gearbox efficiency
    eta_m: float = 0.69       # motor efficiency
    voltage_limit: float = 10.0  # amplifier limit, V

    @property
    def torque_per_volt(self) -> float:
        """``η_g K_g η_m k_t / R_m`` (N m / V): the stall torque per volt."""
        return self.eta_g * self.K_g * self.eta_m * self.k_t / self.R_m

    @property
    def back_emf_damping(self) -> float:
        """``η_g K_g² η_m k_t k_m / R_m`` (N m s / rad): the back-EMF viscous term."""
        return self.torque_per_volt * self.K_g * self.k_m

    def stall_torque(self, voltage: float) -> float:
        """Torque at zero speed.

        Parameters
        ----------
        voltage : float
            Motor voltage (V).

        Returns
        -------
        float
            Joint torque (N m).
        """
        return self.torque_per_volt * voltage

    def no_load_speed(self, voltage: float) -> float:
        """Joint speed at which the torque vanishes, ``V / (K_g k_m)``.

        Parameters
        ----------
        voltage : float
            Motor voltage (V).

        Returns
        -------
        float
            Joint speed (rad/s).
        """
        return voltage / (self.K_g * self.k_m)

    def actuator_map(self) -> ActuatorMap:
        """The map ``τ = a V − c θ̇`` for a controller that outputs volts."""
        return ActuatorMap(np.array([self.torque_per_volt]), np.array([self.back_emf_damping]), "V")


class DcMotor(Diagram):
    """Voltage → joint torque for the motors driving ``joint_velocity_indices``.

    Parameters
    ----------
    params : DcMotorParameters
        Motor and gearbox constants.
    num_positions : int
        Plant positions (the ``plant_state`` input has ``2 * num_positions`` entries).
    joint_velocity_indices : sequence of int
        Plant velocity index of each motor's joint (one motor per voltage entry).
    """

    def __init__(self, params: DcMotorParameters, num_positions: int, joint_velocity_indices):
        super().__init__()
        idx = list(joint_velocity_indices)
        k = len(idx)
        builder = DiagramBuilder()
        mux = builder.AddNamedSystem("mux", Multiplexer([k, 2 * num_positions]))
        D = np.zeros((k, k + 2 * num_positions))
        for row, vi in enumerate(idx):
            D[row, row] = params.torque_per_volt
            D[row, k + num_positions + vi] = -params.back_emf_damping
        gain = builder.AddNamedSystem("torque_map", MatrixGain(D))
        builder.Connect(mux.get_output_port(0), gain.get_input_port())
        builder.ExportInput(mux.get_input_port(0), "voltage")
        builder.ExportInput(mux.get_input_port(1), "plant_state")
        builder.ExportOutput(gain.get_output_port(), "torque")
        builder.BuildInto(self)
        self.params = params


class MotorGain(Gain):
    """The stall term of the folded motor, ``τ = a V`` (``a`` = :attr:`DcMotorParameters.torque_per_volt`).

    One C++ ``Gain``; the back-EMF term is joint damping (:func:`motor_damping`).
    Input ``voltage`` (k), output ``torque`` (k).

    Parameters
    ----------
    params : DcMotorParameters
        Motor and gearbox constants.
    num_motors : int
        Number of motors k (one voltage entry each).
    """

    def __init__(self, params: DcMotorParameters, num_motors: int):
        super().__init__(params.torque_per_volt, int(num_motors))
        self.params = params


def motor_damping(params: DcMotorParameters, num_velocities: int, joint_velocity_indices) -> np.ndarray:
    """Back-EMF damping per plant velocity: ``c = η_g K_g² η_m k_t k_m / R_m`` at each motor joint.

    Parameters
    ----------
    params : DcMotorParameters
        Motor and gearbox constants.
    num_velocities : int
        Plant velocities N.
    joint_velocity_indices : sequence of int
        Plant velocity index of each motor's joint.

    Returns
    -------
    (N,) ndarray
        ``c`` at the motor joints, 0 elsewhere (N m s / rad).
    """
    d = np.zeros(int(num_velocities))
    for vi in joint_velocity_indices:
        d[int(vi)] += params.back_emf_damping
    return d
