"""State estimator (α-β-γ filter at the control rate) and encoder sensor."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from eic_drake.errors import ConfigurationError
from eic_drake.estimator import StateEstimator, observer_gain, observer_matrices
from eic_drake.sensors import EncoderSensor
from eic_drake.trajectory import SumOfSinusoids


def test_error_dynamics_have_the_placed_poles():
    T, w = 1 / 400, 150.0
    A, _, _, _ = observer_matrices(1, T, w)
    assert np.allclose(np.abs(np.linalg.eigvals(A)), np.exp(-w * T), atol=1e-4)
    A4, _, _, _ = observer_matrices(2, T, w, acceleration_bandwidth=30.0)
    assert A4.shape == (8, 8)
    assert np.isclose(np.sort(np.abs(np.linalg.eigvals(A4)))[-1], np.exp(-30.0 * T))
    with pytest.raises(ConfigurationError):
        observer_gain(T, -1.0)


def test_estimates_velocity_and_acceleration_of_a_sinusoid():
    """Positions of q = 0.5 sin 2t, sampled and quantised, give v and a within tolerance."""
    T = 1 / 400
    builder = DiagramBuilder()
    traj = builder.AddSystem(SumOfSinusoids([[[0.5, 2.0]]]))
    # feed [q; v] of the sinusoid as the "plant state" of a 1-joint sensor
    from pydrake.systems.primitives import MatrixGain
    sel = builder.AddSystem(MatrixGain(np.array([[1.0, 0, 0], [0, 1.0, 0]])))
    builder.Connect(traj.get_output_port(0), sel.get_input_port())
    sensor = builder.AddSystem(EncoderSensor(1, T, [2 * np.pi / 4096], noise_std=0.0))
    est = builder.AddSystem(StateEstimator(1, T, 150.0, acceleration_bandwidth=30.0))
    builder.Connect(sel.get_output_port(), sensor.get_input_port(0))
    builder.Connect(sensor.get_output_port(0), est.GetInputPort("measured_positions"))
    log_x = builder.AddSystem(VectorLogSink(2, T))
    log_a = builder.AddSystem(VectorLogSink(1, T))
    builder.Connect(est.GetOutputPort("estimated_state"), log_x.get_input_port())
    builder.Connect(est.GetOutputPort("estimated_acceleration"), log_a.get_input_port())
    d = builder.Build()
    sim = Simulator(d)
    est.set_initial_state(est.GetMyMutableContextFromRoot(sim.get_mutable_context()), [0.0], [1.0])
    sim.AdvanceTo(3.0)
    ctx = sim.get_context()
    t = log_x.FindLog(ctx).sample_times()
    x = log_x.FindLog(ctx).data()
    a = log_a.FindLog(ctx).data()[0]
    s = t > 0.5
    assert np.max(np.abs(x[0, s] - 0.5 * np.sin(2 * t[s]))) < 2e-3
    assert np.max(np.abs(x[1, s] - 1.0 * np.cos(2 * t[s]))) < 0.25
    # the low-passed acceleration lags by ≈ 1/30 s: compare with the delayed truth
    assert np.mean(np.abs(a[s] + 2.0 * np.sin(2 * (t[s] - 1 / 30.0)))) < 0.4
    # and the quantisation is visible in raw measurements, not hidden
    sensor_ctx = sensor.GetMyContextFromRoot(ctx)
    y = sensor.get_output_port(0).Eval(sensor_ctx)[0]
    assert np.isclose(y / (2 * np.pi / 4096), round(y / (2 * np.pi / 4096)))

