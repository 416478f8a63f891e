"""Block-level tests of the non-controller systems: a context, fixed inputs, one update or
output evaluation, an analytic expectation (docs/simulation.md).

Encoder (quantisation, noise stream, delay), estimator (α-β-γ filter), reference (sum of
sinusoids), DC motor (torque map), push (force pulse), and the simulation loop's
statuses and repeatability.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from eic_drake.estimator import StateEstimator, observer_gain
from eic_drake.motor import DcMotor, DcMotorParameters
from eic_drake.push import Impact, PushForce
from eic_drake.robots import add_robot
from eic_drake.sensors import EncoderSensor, Quantizer
from eic_drake.trajectory import SumOfSinusoids

T = 1 / 400


class _Clock(LeafSystem):
    """Output ``[c + t, ...]``: a known time signal for the sampled blocks."""

    def __init__(self, offsets):
        super().__init__()
        self._c = np.asarray(offsets, float)
        self.DeclareVectorOutputPort("y", len(self._c), lambda ctx, out: out.SetFromVector(self._c + ctx.get_time()),
                                     prerequisites_of_calc={self.time_ticket()})


class _Sampler(LeafSystem):
    """Stores its input at every period (like a controller) and outputs the stored value."""

    def __init__(self, n, period):
        super().__init__()
        self.DeclareVectorInputPort("u", n)
        x = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, lambda ctx, xd: xd.get_mutable_vector(0).SetFromVector(
            self.get_input_port(0).Eval(ctx)))
        self.DeclareStateOutputPort("y", x)


# ----------------------------------------------------------------------------- encoder

def test_encoder_quantises_to_the_nearest_step():
    step = np.array([2 * np.pi / 4096, 0.0, 1e-5])
    enc = EncoderSensor(3, T, step)
    ctx = enc.CreateDefaultContext()
    q = np.array([0.123456, -0.987654321, 0.0123456789])
    enc.get_input_port(0).FixValue(ctx, np.concatenate([q, np.zeros(3)]))
    y = enc.get_output_port(0).Eval(ctx)
    assert y[0] == pytest.approx(step[0] * round(q[0] / step[0]), abs=1e-15)
    assert abs(y[0] - q[0]) <= step[0] / 2
    assert y[1] == q[1]  # step 0: exact
    assert y[2] == pytest.approx(1e-5 * round(q[2] / 1e-5), abs=1e-15)
    assert np.array_equal(Quantizer(step).quantize(q), y)


def test_encoder_delay_gives_a_sampler_the_sample_d_periods_old():
    for d in (1, 3):
        builder = DiagramBuilder()
        clock = builder.AddSystem(_Clock([10.0, 20.0, 0.0, 0.0]))  # "plant state" [q; v], N = 2
        enc = builder.AddSystem(EncoderSensor(2, T, [0.0, 0.0], delay_steps=d))
        sampler = builder.AddSystem(_Sampler(2, T))
        builder.Connect(clock.get_output_port(0), enc.get_input_port(0))
        builder.Connect(enc.get_output_port(0), sampler.get_input_port(0))
        diagram = builder.Build()
        ctx = diagram.CreateDefaultContext()
        enc.set_initial_positions(enc.GetMyMutableContextFromRoot(ctx), [-1.0, -2.0])
        sim = Simulator(diagram, ctx)
        k = 7
        sim.AdvanceTo(k * T + T / 2)  # the sampler updated at t_k
        seen = sampler.get_output_port(0).Eval(sampler.GetMyContextFromRoot(ctx))
        assert seen == pytest.approx([10.0 + (k - d) * T, 20.0 + (k - d) * T], abs=1e-12), d
        ctx0 = diagram.CreateDefaultContext()
        enc.set_initial_positions(enc.GetMyMutableContextFromRoot(ctx0), [-1.0, -2.0])
        sim0 = Simulator(diagram, ctx0)
        sim0.AdvanceTo(T / 2)  # before d samples exist the line holds the initial positions
        assert sampler.get_output_port(0).Eval(sampler.GetMyContextFromRoot(ctx0)) == pytest.approx([-1.0, -2.0])


def _noise_stream(seed, n=400, sigma=1e-3):
    builder = DiagramBuilder()
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(4)))
    enc = builder.AddSystem(EncoderSensor(2, T, [0.0, 0.0], noise_std=sigma, seed=seed))
    log = builder.AddSystem(VectorLogSink(2, T))
    builder.Connect(zero.get_output_port(), enc.get_input_port(0))
    builder.Connect(enc.get_output_port(0), log.get_input_port())
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    enc.seed_noise(enc.GetMyMutableContextFromRoot(ctx))
    Simulator(diagram, ctx).AdvanceTo(n * T)
    return log.FindLog(ctx).data().T


def test_encoder_noise_stream_is_seeded_and_has_the_stated_std():
    a, b, c = _noise_stream(4), _noise_stream(4), _noise_stream(5)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    # 802 samples of N(0, 1e-3²): the sample std is within 10 % (≈ 4 standard errors).
    assert np.std(a) == pytest.approx(1e-3, rel=0.1)
    assert abs(np.mean(a)) < 4 * 1e-3 / np.sqrt(a.size)
    # one value per period: consecutive samples differ, each holds over its period
    assert np.all(np.diff(a[1:, 0]) != 0)


# ----------------------------------------------------------------------------- estimator

def test_estimator_update_is_exact_on_a_constant_acceleration_trajectory():
    """Started on ``q = q0 + v0 t + a t²/2``, one update with ``y = q(T)`` gives the exact state."""
    est = StateEstimator(2, T, 150.0)
    ctx = est.CreateDefaultContext()
    q0, v0, a = np.array([0.1, -0.3]), np.array([1.0, 2.0]), np.array([-4.0, 0.5])
    est.set_initial_state(ctx, q0, v0, a)
    qT = q0 + v0 * T + a * T * T / 2
    est.GetInputPort("measured_positions").FixValue(ctx, qT)
    # Feed-through: the output at t_1 is the estimate that includes the sample y_1 = q(T).
    x = est.GetOutputPort("estimated_state").Eval(ctx)
    assert x[:2] == pytest.approx(qT, abs=1e-12)
    assert x[2:] == pytest.approx(v0 + a * T, abs=1e-9)
    assert est.GetOutputPort("estimated_acceleration").Eval(ctx) == pytest.approx(a, abs=1e-6)
    # and one discrete update stores exactly that estimate ([q, v, a] per joint).
    nxt = est.AllocateDiscreteVariables()
    est.CalcForcedDiscreteVariableUpdate(ctx, nxt)
    stored = nxt.get_vector(0).CopyToVector().reshape(2, 3)
    assert stored[:, 0] == pytest.approx(qT, abs=1e-12) and stored[:, 2] == pytest.approx(a, abs=1e-6)
    # a measurement off by δ moves the position estimate by α δ (α = K[0])
    est.GetInputPort("measured_positions").FixValue(ctx, qT + np.array([1e-3, 0.0]))
    moved = est.GetOutputPort("estimated_state").Eval(ctx)[0]
    assert moved - qT[0] == pytest.approx(observer_gain(T, 150.0)[0] * 1e-3, rel=1e-9)


def test_estimator_gain_places_a_triple_pole():
    w = 150.0
    K = observer_gain(T, w)
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    A = (np.eye(3) - np.outer(K, [1.0, 0.0, 0.0])) @ F
    z = np.exp(-w * T)
    # characteristic polynomial (λ − z)³
    assert np.poly(A) == pytest.approx(np.poly([z, z, z]), abs=1e-10)


# ----------------------------------------------------------------------------- reference

def test_reference_value_and_derivatives_match_the_formula():
    terms = [[[0.5, 1.0], [0.3, 1.5]], [[0.4, 3.0, 0.2]], []]
    ref = SumOfSinusoids(terms)
    ctx = ref.CreateDefaultContext()
    t = 2.345
    ctx.SetTime(t)
    y = ref.get_output_port(0).Eval(ctx).reshape(3, 3)
    q1 = 0.5 * np.sin(t) + 0.3 * np.sin(1.5 * t)
    dq1 = 0.5 * np.cos(t) + 0.45 * np.cos(1.5 * t)
    ddq1 = -0.5 * np.sin(t) - 0.675 * np.sin(1.5 * t)
    q2, dq2, ddq2 = 0.4 * np.sin(3 * t + 0.2), 1.2 * np.cos(3 * t + 0.2), -3.6 * np.sin(3 * t + 0.2)
    assert y[0] == pytest.approx([q1, q2, 0.0], abs=1e-15)
    assert y[1] == pytest.approx([dq1, dq2, 0.0], abs=1e-14)
    assert y[2] == pytest.approx([ddq1, ddq2, 0.0], abs=1e-14)
    assert np.abs(ref.evaluate(t) - y).max() < 1e-14


# ----------------------------------------------------------------------------- motor

def test_motor_torque_is_the_voltage_map_minus_back_emf():
    p = DcMotorParameters()
    motor = DcMotor(p, 2, [0])
    ctx = motor.CreateDefaultContext()
    V, theta_dot = 3.0, 1.7
    motor.GetInputPort("voltage").FixValue(ctx, [V])
    motor.GetInputPort("plant_state").FixValue(ctx, [0.4, -0.2, theta_dot, 9.0])
    tau = motor.GetOutputPort("torque").Eval(ctx)[0]
    expected = p.eta_g * p.K_g * p.eta_m * p.k_t * (V - p.K_g * p.k_m * theta_dot) / p.R_m
    assert tau == pytest.approx(expected, rel=1e-12)
    assert p.stall_torque(V) == pytest.approx(p.eta_g * p.K_g * p.eta_m * p.k_t * V / p.R_m)
    motor.GetInputPort("plant_state").FixValue(ctx, [0.0, 0.0, p.no_load_speed(V), 0.0])
    assert motor.GetOutputPort("torque").Eval(ctx)[0] == pytest.approx(0.0, abs=1e-12)


# ----------------------------------------------------------------------------- push

def _furuta_push(impact):
    plant = MultibodyPlant(0.0)
    add_robot(plant, "furuta")
    plant.Finalize()
    return plant, PushForce(plant, impact, "theta2")


def test_push_is_on_for_its_window_with_force_impulse_over_duration():
    from eic_drake.robot_description import robot_description

    push = robot_description("furuta").push  # urdf/furuta.yaml (docs/robots.md#push)
    body, point = push.body, tuple(push.point)
    impact = Impact(time=0.3, impulse=0.05, body=body, point=point, duration=0.05)
    plant, push = _furuta_push(impact)
    ctx = push.CreateDefaultContext()
    x = np.zeros(plant.num_positions() + plant.num_velocities())
    push.get_input_port(0).FixValue(ctx, x)
    assert push.GetOutputPort("spatial_forces").Eval(ctx) == []  # before the pulse
    expected_dir = push.direction(x)
    assert np.linalg.norm(expected_dir) == pytest.approx(1.0) and expected_dir[2] == 0.0
    for t, on in ((0.3, True), (0.35, False), (0.4, False)):
        ctx.SetTime(t)
        ctx.get_mutable_discrete_state().SetFrom(push.EvalUniquePeriodicDiscreteUpdate(ctx))
        forces = push.GetOutputPort("spatial_forces").Eval(ctx)
        assert (len(forces) == 1) == on, t
        if on:
            f = forces[0]
            assert f.body_index == plant.GetBodyByName(body).index()
            assert np.allclose(f.p_BoBq_B, point)
            assert np.allclose(f.F_Bq_W.rotational(), 0.0)
            assert f.F_Bq_W.translational() == pytest.approx(expected_dir * 0.05 / 0.05)


def test_push_is_a_block_of_the_closed_loop_diagram():
    from eic_drake.experiment import get_experiment, make_scenario

    setup = get_experiment("furuta-eic").build(make_scenario("furuta-eic"))
    assert setup.loop.push is not None and setup.loop.impact == setup.impact
    assert "push" in setup.loop.diagram.GetGraphvizString(max_depth=1)
    none = get_experiment("furuta-eic").build(make_scenario("furuta-eic", {"disturbance": None}))
    assert none.loop.push is None


# ----------------------------------------------------------------------------- simulation loop

def _short_loop(name="furuta-eic", **over):
    from eic_drake.experiment import get_experiment, make_scenario

    scenario = make_scenario(name, over)
    return scenario, get_experiment(name).build(scenario)


def test_simulator_config_is_applied_and_steps_stay_within_the_period():
    from eic_drake.simulation import make_simulator

    _, setup = _short_loop()
    loop = setup.loop
    ctx = loop.create_context(setup.q0, setup.v0)
    sim = make_simulator(loop, ctx, SimulatorConfig(integration_scheme="runge_kutta2", use_error_control=False))
    integrator = sim.get_integrator()
    assert type(integrator).__name__ == "RungeKutta2Integrator"
    assert integrator.get_fixed_step_mode()
    assert integrator.get_maximum_step_size() == pytest.approx(loop.period)
    sim3 = make_simulator(loop, loop.create_context(setup.q0, setup.v0), SimulatorConfig(accuracy=1e-6))
    assert sim3.get_integrator().get_target_accuracy() == pytest.approx(1e-6)
    assert sim3.get_integrator().get_maximum_step_size() == pytest.approx(loop.period)


def test_fixed_step_rk2_one_period_error_is_far_below_the_encoder_step():
    """The evidence behind docs/simulation.md#integrator: one control period of RK2 at a
    fixed step equal to the period, against a tight RK5, from states of a furuta-eic run."""
    from eic_drake.simulation import make_simulator

    _, setup = _short_loop(disturbance=None)
    loop = setup.loop
    ctx = loop.create_context(setup.q0, setup.v0)
    main = make_simulator(loop, ctx)
    main.Initialize()
    worst = {"rk2": 0.0, "rk3": 0.0}
    configs = {"rk2": SimulatorConfig(integration_scheme="runge_kutta2", use_error_control=False),
               "rk3": SimulatorConfig(),
               "ref": SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-11)}
    for k in range(1, 9):
        t = 0.25 * k
        main.AdvanceTo(t)
        q = {}
        for key, config in configs.items():
            c = ctx.Clone()
            s = make_simulator(loop, c, config)
            s.Initialize()
            s.AdvanceTo(t + loop.period)
            q[key] = loop.plant.GetPositions(loop.plant.GetMyContextFromRoot(c))
        for key in worst:
            worst[key] = max(worst[key], float(np.abs(q[key] - q["ref"]).max()))
    encoder_step = 2 * np.pi / 4096
    assert worst["rk2"] < encoder_step / 50, worst
    assert worst["rk3"] < encoder_step / 1000, worst


def test_two_same_seed_runs_give_identical_log_npz_arrays(tmp_path):
    from eic_drake.experiment import run_experiment

    run_experiment("furuta-eic", duration=0.3, out_dir=tmp_path / "a", plots=False)
    run_experiment("furuta-eic", duration=0.3, out_dir=tmp_path / "b", plots=False)
    run_experiment("furuta-eic", duration=0.3, seed=1, out_dir=tmp_path / "c", plots=False)
    a, b, c = (np.load(tmp_path / k / "log.npz") for k in "abc")
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a["q_est"], c["q_est"])  # the seed does change the noise and the gap


def test_monitor_stops_at_the_wall_limit_and_keeps_the_log():
    from eic_drake.simulation import simulate

    _, setup = _short_loop(disturbance=None)
    log = simulate(setup.loop, 30.0, setup.q0, setup.v0, wall_limit=0.2)
    assert log.status == "wall_limit" and "wall-clock" in log.reason
    assert 0 < log.diverged_at < 30.0
    assert len(log.t) > 10 and log.t[-1] == pytest.approx(log.diverged_at, abs=setup.loop.period)


def test_keyboard_interrupt_ends_the_run_as_interrupted_with_its_log():
    """A Ctrl-C at a known simulated time (sent from the controller's step: no wall-clock race)."""
    import _thread

    from eic_drake.simulation import CHECK_INTERVAL, simulate

    _, setup = _short_loop(disturbance=None)
    ctrl = setup.loop.controller
    step, sent = ctrl.step, []

    def step_then_interrupt(context, *args):
        step(context, *args)
        if not sent and context.get_time() >= 0.5:
            sent.append(context.get_time())
            _thread.interrupt_main()  # the SIGINT a Ctrl-C sends, delivered to the main thread

    ctrl.step = step_then_interrupt
    log = simulate(setup.loop, 60.0, setup.q0, setup.v0)
    assert sent and log.status == "interrupted"
    # stopped where the signal arrived: at the latest at the end of that check interval
    assert sent[0] <= log.diverged_at <= sent[0] + CHECK_INTERVAL + setup.loop.period + 1e-9
    assert len(log.t) > 10 and log.t[-1] <= log.diverged_at + 1e-9


def test_progress_lines_are_one_per_simulated_second(capsys):
    from eic_drake.simulation import simulate

    _, setup = _short_loop(disturbance=None)
    log = simulate(setup.loop, 2.5, setup.q0, setup.v0, progress=True, label="x")
    err = capsys.readouterr().err
    assert log.status == "ok"
    lines = [ln for ln in err.splitlines() if ln.strip().startswith("x t =")]
    assert len(lines) == 3 and "2.5 / 2.5" in lines[-1]


def test_simulator_config_keys_are_checked():
    from eic_drake.errors import ConfigurationError
    from eic_drake.experiment import make_scenario

    s = make_scenario("furuta-eic", {"simulator_config": {"integration_scheme": "runge_kutta2",
                                                          "use_error_control": False}})
    assert s.simulator_config.integration_scheme == "runge_kutta2" and not s.simulator_config.use_error_control
    assert s.simulator_config.accuracy == SimulatorConfig().accuracy  # unnamed fields keep Drake's defaults
    with pytest.raises(ConfigurationError, match="integration_scheme 'rk9'"):
        make_scenario("furuta-eic", {"simulator_config": {"integration_scheme": "rk9"}})
    with pytest.raises(ConfigurationError, match="unknown"):
        make_scenario("furuta-eic", {"simulator_config": {"integration_schem": "runge_kutta2"}})
    with pytest.raises(ConfigurationError, match="wall_limit"):
        make_scenario("furuta-eic", {"wall_limit": 0})
