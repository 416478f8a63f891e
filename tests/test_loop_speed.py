"""The fast loop (docs/simulation.md#speed): the once-per-period monitor, the integrator
default, and the folded motor and friction against their unfolded forms."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource

from eic_drake.closed_loop import add_joint_damping
from eic_drake.gap import friction_system, gap_preset, unfolded_friction_system, viscous_damping
from eic_drake.motor import DcMotor, DcMotorParameters, MotorGain, motor_damping
from eic_drake.robots import add_robot, partition_of


def _setup(name="furuta-eic", **over):
    from eic_drake.experiment import get_experiment, make_scenario

    scenario = make_scenario(name, over)
    return scenario, get_experiment(name).build(scenario)


def test_monitor_stops_a_falling_run_at_the_first_sample_past_the_bound_and_keeps_its_log():
    from eic_drake.simulation import simulate

    _, setup = _setup(disturbance=None)
    loop = setup.loop
    loop.plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -9.81])
    q0 = np.array([0.0, 0.03])  # the pendulum tilted; with a zero bound of 0.04 rad it crosses soon
    # No controller help: the law balances, so tilt fast instead (0.5 rad/s away from upright).
    v0 = np.array([0.0, 0.5])
    bound = 0.04
    log = simulate(loop, 2.0, q0, v0, unactuated_bound=bound)
    assert log.status == "diverged" and "balance lost" in log.reason
    T = loop.period
    k = round(log.diverged_at / T)
    assert log.diverged_at == pytest.approx(k * T, abs=1e-12)  # a sample time
    assert log.t[-1] == pytest.approx(log.diverged_at, abs=1e-12)  # the log reaches the stop
    assert np.all(np.diff(log.t) > 0)  # no sample published twice
    Tu = loop.controller.model.coordinates.T[loop.partition.n:]
    dev = np.abs(log.state[:, :2] @ Tu.T).max(axis=1)
    assert dev[-1] > bound and np.all(dev[:-1] <= bound)  # stopped within one period of the crossing


def test_monitor_checks_once_per_control_period_whatever_the_integrator_steps():
    from eic_drake.simulation import make_simulator

    _, setup = _setup(disturbance=None)
    loop = setup.loop
    for config in (SimulatorConfig(), SimulatorConfig(integration_scheme="runge_kutta2", use_error_control=False)):
        ctx = loop.create_context(setup.q0, setup.v0)
        sim = make_simulator(loop, ctx, config)
        times = []
        loop.monitor.arm(lambda t, x: times.append(t) or EventStatus.Succeeded())
        try:
            sim.Initialize()
            sim.AdvanceTo(0.25)
        finally:
            loop.monitor.arm(None)
        assert len(times) == round(0.25 / loop.period) + 1  # samples 0, T, ..., 0.25
        assert np.allclose(np.diff(times), loop.period)
        if config.use_error_control:
            # the error-controlled integrator takes more steps than periods, the check does not follow it
            assert sim.get_integrator().get_num_steps_taken() > len(times) - 1
    assert not loop.monitor.armed


@pytest.mark.parametrize("name", ["furuta-eic", "leg3-peic", "leg3-neic", "cart3-ceic-tuned"])
def test_shipped_platforms_default_to_fixed_step_rk2_one_step_per_period(name):
    from eic_drake.simulation import make_simulator

    scenario, setup = _setup(name)
    cfg = scenario.simulator_config
    assert cfg.integration_scheme == "runge_kutta2" and not cfg.use_error_control
    loop = setup.loop
    sim = make_simulator(loop, loop.create_context(setup.q0, setup.v0), cfg)
    sim.Initialize()
    sim.AdvanceTo(0.1)
    ig = sim.get_integrator()
    assert type(ig).__name__ == "RungeKutta2Integrator" and ig.get_fixed_step_mode()
    assert ig.get_num_steps_taken() == round(0.1 / loop.period)  # one step per control period


def test_a_robot_without_evidence_keeps_error_controlled_rk3():
    from eic_drake.experiment import make_scenario

    cfg = make_scenario("eic").simulator_config
    assert cfg.integration_scheme == "runge_kutta3" and cfg.use_error_control


def _plant_diagram(robot, folded, gap, motor=None):
    """The plant with friction (and the motor) folded or not; ``u`` fixed later."""
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", MultibodyPlant(0.0))
    add_robot(plant, robot)
    plant.Finalize()
    part = partition_of(plant)
    N = plant.num_positions()
    vel_idx = [plant.GetJointByName(nm).velocity_start() for nm in part.actuator_joint_order]
    src = builder.AddNamedSystem("u", ConstantVectorSource(np.zeros(len(vel_idx))))
    damping = viscous_damping(part, gap)
    if motor is None:
        builder.Connect(src.get_output_port(), plant.get_actuation_input_port())
    elif folded:
        gain = builder.AddSystem(MotorGain(motor, len(vel_idx)))
        builder.Connect(src.get_output_port(), gain.get_input_port())
        builder.Connect(gain.get_output_port(), plant.get_actuation_input_port())
        damping = damping + motor_damping(motor, N, vel_idx)
    else:
        dc = builder.AddSystem(DcMotor(motor, N, vel_idx))
        builder.Connect(src.get_output_port(), dc.GetInputPort("voltage"))
        builder.Connect(plant.get_state_output_port(), dc.GetInputPort("plant_state"))
        builder.Connect(dc.GetOutputPort("torque"), plant.get_actuation_input_port())
    fr = friction_system(part, gap) if folded else unfolded_friction_system(part, gap)
    fr = builder.AddSystem(fr)
    fr.connect(builder, plant.get_state_output_port(), plant.get_applied_generalized_force_input_port())
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    if folded:
        add_joint_damping(plant, plant.GetMyMutableContextFromRoot(ctx), damping)
    return diagram, plant, src, ctx


@pytest.mark.parametrize("robot,preset,motor", [("furuta", "hardware", DcMotorParameters()),
                                                ("leg3", "hardware", None), ("triple_cart", "mild", None)])
def test_folded_motor_and_friction_equal_the_unfolded_blocks(robot, preset, motor):
    gap = gap_preset(preset, robot)
    a = _plant_diagram(robot, True, gap, motor)
    b = _plant_diagram(robot, False, gap, motor)
    rng = np.random.default_rng(4)
    N = a[1].num_positions()
    worst, scale = 0.0, 0.0
    for _ in range(40):
        q = rng.uniform(-1, 1, N)
        # velocities on both sides of the regularisation velocity v_s
        v = rng.choice([1e-3, 3e-3, 0.3, 3.0], N) * rng.choice([-1, 1], N)
        u = rng.uniform(-5, 5, a[1].num_actuators())
        xdot = []
        for diagram, plant, src, ctx in (a, b):
            pc = plant.GetMyMutableContextFromRoot(ctx)
            plant.SetPositions(pc, q)
            plant.SetVelocities(pc, v)
            src.get_mutable_source_value(src.GetMyMutableContextFromRoot(ctx)).SetFromVector(u)
            xdot.append(diagram.EvalTimeDerivatives(ctx).CopyToVector())
        worst = max(worst, float(np.abs(xdot[0] - xdot[1]).max()))
        scale = max(scale, float(np.abs(xdot[1]).max()))
    assert scale > 1.0  # the forces are not trivially zero
    assert worst <= 1e-12 * scale, (worst, scale)


def test_primitive_quantizer_equals_the_python_quantizer_bit_for_bit():
    from eic_drake.sensors import PrimitiveQuantizer, Quantizer

    step = np.array([2 * np.pi / 4096, 1e-5, 2 * np.pi / 1000])
    prim, ref = PrimitiveQuantizer(step), Quantizer(step)
    pc, rc = prim.CreateDefaultContext(), ref.CreateDefaultContext()
    rng = np.random.default_rng(11)
    for scale in (1e-4, 1e-2, 1.0, 30.0):
        for _ in range(300):
            q = rng.normal(size=3) * scale
            prim.get_input_port(0).FixValue(pc, q)
            y = prim.get_output_port(0).Eval(pc)
            assert np.array_equal(y, ref.quantize(q)), q
            assert np.all(np.abs(y - q) <= step / 2 * (1 + 1e-12))
    from eic_drake.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="finite and > 0"):
        PrimitiveQuantizer([1e-3, 0.0])
