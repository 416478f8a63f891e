"""DC motor block (docs/platforms.md#rotary-pendulum): stall torque, no-load speed, saturation before it."""

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Saturation

from eic_drake.motor import DcMotor, DcMotorParameters


def torque(params, volts, speed, limit=None):
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource([volts]))
    motor = builder.AddSystem(DcMotor(params, 2, [0]))
    if limit is None:
        builder.Connect(src.get_output_port(), motor.GetInputPort("voltage"))
    else:
        sat = builder.AddSystem(Saturation([-limit], [limit]))
        builder.Connect(src.get_output_port(), sat.get_input_port())
        builder.Connect(sat.get_output_port(), motor.GetInputPort("voltage"))
    state = builder.AddSystem(ConstantVectorSource([0.0, 0.0, speed, 0.0]))
    builder.Connect(state.get_output_port(), motor.GetInputPort("plant_state"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    return motor.GetOutputPort("torque").Eval(motor.GetMyContextFromRoot(ctx))[0]


def test_stall_torque_and_no_load_speed_follow_the_formula():
    p = DcMotorParameters()
    expected_stall = p.eta_g * p.K_g * p.eta_m * p.k_t * 5.0 / p.R_m
    assert np.isclose(torque(p, 5.0, 0.0), expected_stall, rtol=1e-12)
    assert np.isclose(expected_stall, p.stall_torque(5.0))
    w0 = p.no_load_speed(5.0)
    assert np.isclose(w0, 5.0 / (p.K_g * p.k_m))
    assert abs(torque(p, 5.0, w0)) < 1e-12            # no torque at the no-load speed
    assert torque(p, 5.0, 2 * w0) < 0                 # back-EMF brakes beyond it


def test_saturation_shows_in_the_torque():
    p = DcMotorParameters()
    assert np.isclose(torque(p, 25.0, 0.0, limit=10.0), p.stall_torque(10.0))
    assert torque(p, 25.0, 0.0) > torque(p, 25.0, 0.0, limit=10.0)


def test_actuator_map_inverts_the_motor():
    p = DcMotorParameters()
    amap = p.actuator_map()
    tau = amap.force(np.array([3.0]), np.array([1.5]))
    assert np.isclose(tau[0], torque(p, 3.0, 1.5))
    assert np.allclose(amap.input(tau, np.array([1.5])), [3.0])
