"""The fast loop (docs/simulation.md#speed): the bounds checked on the log between AdvanceTo chunks, the integrator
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


def test_chunked_check_stops_where_a_check_after_every_step_stops():
    """A diverging run: simulate's log ends at the sample where a per-step Simulator monitor stops the run."""
    from eic_drake.monitor import RunCheck
    from eic_drake.simulation import make_simulator, simulate

    scenario, setup = _setup(disturbance=None)
    loop = setup.loop
    bound = 0.03
    v0 = np.array([0.0, 0.4])
    log = simulate(loop, 2.0, setup.q0, v0, unactuated_bound=bound, simulator_config=scenario.simulator_config)
    assert log.status == "diverged" and 0 < log.diverged_at < 2.0
    T = loop.controller.model.coordinates.T
    check = RunCheck(T[loop.partition.n:], T[:loop.partition.n], np.zeros(2), bound)
    ctx = loop.create_context(setup.q0, v0)
    sim = make_simulator(loop, ctx, scenario.simulator_config)
    plant_ctx = loop.plant.GetMyContextFromRoot(ctx)
    sim.set_monitor(lambda root: EventStatus.ReachedTermination(loop.diagram, "stop")
                    if check.violation(plant_ctx.get_continuous_state_vector().CopyToVector()) is not None
                    else EventStatus.Succeeded())
    sim.Initialize()
    sim.AdvanceTo(2.0)
    assert ctx.get_time() == log.diverged_at  # the same sample, to the bit
    ref = loop.loggers["state"].FindLog(ctx)
    assert np.array_equal(ref.sample_times(), log.t)
    assert np.array_equal(ref.data().T, log.state)


def test_chunked_run_is_bit_identical_to_one_advance_to():
    """simulate's AdvanceTo chunks end on sample times: the same steps as one AdvanceTo(duration)."""
    from eic_drake.simulation import CHECK_INTERVAL, make_simulator, simulate

    scenario, setup = _setup(disturbance=None)
    loop = setup.loop
    duration = 7 * CHECK_INTERVAL + 0.3 * loop.period  # several chunks and a partial last period
    log = simulate(loop, duration, setup.q0, setup.v0, unactuated_bound=np.inf,
                   simulator_config=scenario.simulator_config)
    ctx = loop.create_context(setup.q0, setup.v0)
    sim = make_simulator(loop, ctx, scenario.simulator_config)
    sim.Initialize()
    sim.AdvanceTo(duration)
    assert log.status == "ok" and len(log.t) == round(duration / loop.period) + 1
    for key in ("state", "estimate", "u", "reference", "diagnostics"):
        assert np.array_equal(loop.loggers[key].FindLog(ctx).data().T, getattr(log, key)), key
    assert log.integrator_stats["steps"] == sim.get_integrator().get_num_steps_taken()


def test_run_check_finds_the_first_violating_sample_like_the_per_sample_check():
    """The vectorised screen never hides a violation the exact per-sample test finds (ties at the bound included)."""
    from eic_drake.monitor import RunCheck

    rng = np.random.default_rng(3)
    Tu = np.array([[1.0, 1.0, 0.0]])
    Ta = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    up = np.array([0.1, -0.1, 0.0])
    check = RunCheck(Tu, Ta, up, 0.3, actuated_bound=2.0)
    X = rng.normal(0.0, 0.1, (6, 4000))
    X[:3, 300:302] = up[:, None]
    # Samples on the bound (within rounding), just past it, a NaN and an infinity.
    X[0, 100], X[1, 100] = 0.1 + 0.15, -0.1 + 0.15
    X[0, 200] = 0.3 + np.nextafter(0.0, 1.0) + 0.1
    X[2, 300] = 2.0
    X[2, 301] = np.nextafter(2.0, 3.0)
    X[4, 500] = np.nan
    X[5, 600] = np.inf
    exact = [i for i in range(X.shape[1]) if check.violation(X[:, i]) is not None]
    assert 301 in exact and 500 in exact and 600 in exact and 300 not in exact
    found, start = [], 0
    while True:
        hit = check.first_violation(X, start)
        if hit is None:
            break
        found.append(hit[0])
        start = hit[0] + 1
    assert found == exact
    assert check.violation(X[:, 500]) == "non-finite plant state"
    assert "actuated coordinate beyond 2.0" == check.violation(X[:, 301])


def test_run_monitor_block_checks_once_per_period():
    """The per-period RunMonitor block (for hand-built diagrams) runs its check at every sample."""
    from pydrake.systems.analysis import Simulator

    from eic_drake.monitor import RunMonitor

    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource(np.zeros(4)))
    mon = builder.AddSystem(RunMonitor(4, 0.01))
    builder.Connect(src.get_output_port(), mon.get_input_port())
    sim = Simulator(builder.Build())
    times = []
    mon.arm(lambda t, x: times.append(t) or (EventStatus.ReachedTermination(mon, "stop") if t >= 0.2 - 1e-12
                                            else EventStatus.Succeeded()))
    sim.Initialize()
    sim.AdvanceTo(1.0)
    mon.arm(None)
    assert len(times) == 21 and np.allclose(np.diff(times), 0.01)
    assert sim.get_context().get_time() == pytest.approx(0.2) and not mon.armed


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


@pytest.mark.parametrize("noise_std", [0.0, 1e-3])
def test_fused_encoder_equals_the_primitive_quantizer_and_noise_chain_bit_for_bit(noise_std):
    """The encoder's fused primitives (no Demultiplexer, one MatrixGain for step and noise) round as the chain did."""
    from pydrake.common import RandomDistribution, RandomGenerator
    from pydrake.systems.primitives import Adder, Demultiplexer, Gain, RandomSource

    from eic_drake.sensors import EncoderSensor, PrimitiveQuantizer

    N, T = 4, 0.002
    step = np.array([2 * np.pi / 4096, 2 * np.pi / 4096, 1e-5, 2 * np.pi / 1000])
    fused = EncoderSensor(N, T, step, noise_std, 0, seed=5, predraw_noise=False)  # the RandomSource, seeded per context
    b = DiagramBuilder()
    split = b.AddSystem(Demultiplexer([N, N]))
    quant = b.AddSystem(PrimitiveQuantizer(step))
    b.Connect(split.get_output_port(0), quant.get_input_port(0))
    out, noise = quant.get_output_port(0), None
    if noise_std > 0:
        noise = b.AddSystem(RandomSource(RandomDistribution.kGaussian, N, T))
        gain, add = b.AddSystem(Gain(noise_std, N)), b.AddSystem(Adder(2, N))
        b.Connect(noise.get_output_port(), gain.get_input_port())
        b.Connect(out, add.get_input_port(0))
        b.Connect(gain.get_output_port(), add.get_input_port(1))
        out = add.get_output_port()
    b.ExportInput(split.get_input_port(), "x")
    b.ExportOutput(out, "y")
    chain = b.Build()
    rng = np.random.default_rng(11)
    for seed in range(20):
        cf, cc = fused.CreateDefaultContext(), chain.CreateDefaultContext()
        fused.seed_noise(cf, seed)
        if noise is not None:
            noise.SetRandomContext(chain.GetMutableSubsystemContext(noise, cc), RandomGenerator(seed))
        for _ in range(50):
            x = np.concatenate([rng.uniform(-4, 4, N) * rng.choice([1e-3, 1.0, 30.0]), rng.normal(0, 5, N)])
            fused.get_input_port(0).FixValue(cf, x)
            chain.get_input_port(0).FixValue(cc, x)
            y = fused.get_output_port(0).Eval(cf)
            assert np.array_equal(y, chain.get_output_port(0).Eval(cc)), (seed, x)
        if noise_std == 0:
            assert np.array_equal(y, fused.measure(x[:N]))
        else:
            assert not np.array_equal(y, fused.measure(x[:N]))  # the noise is there


def test_one_term_reference_without_its_sum_block_equals_the_summed_form():
    """With one term per coordinate the reference leaves out MatrixGain(I): the same numbers, bit for bit."""
    from pydrake.systems.primitives import MatrixGain, Multiplexer, Sine

    from eic_drake.trajectory import SumOfSinusoids

    terms = [[[0.5, 1.5]], [[0.4, 3.0, 0.2]], [[2.0, 0.8]]]
    ref = SumOfSinusoids(terms)
    assert all(type(s).__name__ != "MatrixGain" for s in ref.GetSystems())
    A, w, phi = np.array([0.5, 0.4, 2.0]), np.array([1.5, 3.0, 0.8]), np.array([0.0, 0.2, 0.0])
    b = DiagramBuilder()
    sine = b.AddSystem(Sine(A, w, phi, True))
    mux = b.AddSystem(Multiplexer([3, 3, 3]))
    for i in range(3):
        b.Connect(sine.get_output_port(i), mux.get_input_port(i))
    gain = b.AddSystem(MatrixGain(np.eye(9)))
    b.Connect(mux.get_output_port(0), gain.get_input_port())
    b.ExportOutput(gain.get_output_port(), "y")
    summed = b.Build()
    c1, c2 = ref.CreateDefaultContext(), summed.CreateDefaultContext()
    for t in np.random.default_rng(2).uniform(0, 60, 300):
        c1.SetTime(t)
        c2.SetTime(t)
        y = ref.get_output_port(0).Eval(c1)
        assert np.array_equal(y, summed.get_output_port(0).Eval(c2))
        assert np.abs(ref.evaluate(t).ravel() - y).max() < 1e-13


def test_one_logger_splits_back_into_each_signal_at_its_rows():
    """The single VectorLogSink's rows: each RunLog array is its own signal (a swapped range would fail)."""
    from eic_drake.simulation import simulate

    scenario, setup = _setup("leg3-peic")
    loop = setup.loop
    log = simulate(loop, 0.2, setup.q0, setup.v0, simulator_config=scenario.simulator_config)
    N, n = len(loop.partition.joint_names), loop.partition.n
    sizes = {"state": 2 * N, "estimate": 2 * N, "u": n, "reference": 3 * n,
             "diagnostics": loop.controller.diagnostics_layout.size}
    assert {k: s.stop - s.start for k, s in loop.loggers.items()} == sizes
    assert log.state.shape == (len(log.t), 2 * N) and log.reference.shape == (len(log.t), 3 * n)
    assert np.array_equal(log.state[0], np.concatenate([setup.q0, setup.v0]))
    assert np.abs(log.estimate[:, :N] - log.state[:, :N]).max() < 0.01  # the estimate tracks the positions
    ref = np.array([loop.reference.evaluate(t).ravel() for t in log.t])
    assert np.abs(log.reference - ref).max() < 1e-13
    assert np.all(np.abs(log.u) <= loop.input_limit) and np.any(log.u != 0)
