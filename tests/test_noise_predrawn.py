"""The pre-drawn encoder noise (docs/simulation.md#sensors): the RandomSource's numbers, without its update.

Every test compares with Drake's own ``RandomSource`` run by a ``Simulator`` (no recorded
numbers, no timing).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import DiscreteTimeDelay, RandomSource, VectorLogSink, ZeroOrderHold

from eic_drake import closed_loop, sensors
from eic_drake.errors import ConfigurationError
from eic_drake.sensors import EncoderSensor, NoiseSequence, gaussian_samples

T = 0.0025


def _random_source_run(size, seed, duration, delay=None):
    """What a seeded RandomSource gives its consumers: the publish log and, behind a delay, the line's output."""
    b = DiagramBuilder()
    source = b.AddSystem(RandomSource(RandomDistribution.kGaussian, size, T))
    return _run(b, source, duration, delay, lambda ctx: source.SetRandomContext(
        source.GetMyMutableContextFromRoot(ctx), RandomGenerator(seed)))


def _sequence_run(size, seed, duration, delay, horizon=None):
    b = DiagramBuilder()
    seq = NoiseSequence(size, T, seed, horizon)
    seq.cover(duration)
    return _run(b, b.AddSystem(seq.source), duration, delay, lambda ctx: None)


def _run(b, source, duration, delay, seed):
    size = source.get_output_port().size()
    out = source.get_output_port()
    if delay is not None:
        line = b.AddSystem(ZeroOrderHold(T, size) if delay == 1 else DiscreteTimeDelay(T, delay - 1, size))
        b.Connect(out, line.get_input_port())
        out = line.get_output_port()
    sink = b.AddSystem(VectorLogSink(size, T))
    b.Connect(out, sink.get_input_port())
    diagram = b.Build()
    ctx = diagram.CreateDefaultContext()
    seed(ctx)
    Simulator(diagram, ctx).AdvanceTo(duration)
    return sink.FindLog(ctx).data().T


@pytest.mark.parametrize("size", [1, 2, 3])
def test_gaussian_samples_are_the_stream_a_seeded_random_source_publishes(size):
    """Row k of gaussian_samples = what a RandomSource publishes at t_k (odd sizes too: the polar method's spare)."""
    for seed in (0, 1, 12345):
        published = _random_source_run(size, seed, 1.0)
        rows = gaussian_samples(len(published), size, seed)
        assert np.array_equal(published, rows)
    assert not np.array_equal(gaussian_samples(5, size, 0), gaussian_samples(5, size, 1))


@pytest.mark.parametrize("delay", [1, 2, 4])
def test_noise_sequence_behind_a_delay_line_equals_the_random_source_sample_for_sample(delay):
    """Behind a ZeroOrderHold / DiscreteTimeDelay, the sequence gives the line the RandomSource's samples."""
    for size, seed in ((2, 0), (3, 7)):
        expected = _random_source_run(size, seed, 3.0, delay)
        got = _sequence_run(size, seed, 3.0, delay)
        assert got.shape == expected.shape == (1201, size)
        assert np.array_equal(got, expected)
        assert np.isfinite(got).all()


def test_noise_past_the_drawn_horizon_is_nan_and_cover_extends_without_changing_the_drawn_samples():
    """No sample is held past the horizon (NaN, not the last value); cover() draws more, the first ones unchanged."""
    seq = NoiseSequence(2, T, 3, horizon=0.1)
    traj = seq.source
    ctx = traj.CreateDefaultContext()

    def value(t):
        ctx.SetTime(t)
        return traj.get_output_port().Eval(ctx).copy()

    rows = gaussian_samples(400, 2, 3)
    k_last = round(seq.covered_until() / T)
    assert k_last >= 40
    before = np.array([value(k * T) for k in range(k_last + 1)])
    assert np.array_equal(before, rows[1:k_last + 2])
    assert np.isnan(value((k_last + 1) * T)).all() and np.isnan(value(5.0)).all()
    seq.cover(0.5)
    assert seq.covered_until() >= 0.5
    after = np.array([value(k * T) for k in range(k_last + 1)])
    assert np.array_equal(after, before)
    assert np.array_equal(value(150 * T), rows[151])
    with pytest.raises(ConfigurationError, match="finite"):
        seq.cover(np.inf)


def test_a_delayed_encoder_refuses_another_seed_than_the_one_its_noise_was_drawn_for():
    enc = EncoderSensor(2, T, [1e-3, 1e-3], noise_std=1e-3, delay_steps=1, seed=4)
    ctx = enc.CreateDefaultContext()
    enc.seed_noise(ctx)
    enc.seed_noise(ctx, 4)
    with pytest.raises(ConfigurationError, match="drawn for seed 4"):
        enc.seed_noise(ctx, 5)
    assert EncoderSensor(2, T, [1e-3, 1e-3], noise_std=1e-3, delay_steps=0).noise_sequence is not None
    assert EncoderSensor(2, T, [1e-3, 1e-3], noise_std=1e-3, predraw_noise=False).noise_sequence is None


def test_a_delayed_closed_loop_logs_the_same_arrays_with_the_random_source_and_the_predrawn_noise(monkeypatch):
    """furuta-eic under the hardware gap (delay 1), 1.5 s with 0.25 s drawn at build: simulate draws the rest."""
    from eic_drake.experiment import get_experiment, make_scenario
    from eic_drake.simulation import simulate

    monkeypatch.setattr(sensors, "NOISE_HORIZON", 0.25)
    scenario = make_scenario("furuta-eic", {"gap": "hardware"}, duration=1.5, seed=2)
    logs = []
    for predrawn in (True, False):
        with monkeypatch.context() as m:
            if not predrawn:
                m.setattr(closed_loop, "EncoderSensor", functools.partial(EncoderSensor, predraw_noise=False))
            setup = get_experiment("furuta-eic").build(scenario)
            assert (setup.loop.sensor.noise_sequence is not None) == predrawn
            logs.append(simulate(setup.loop, scenario.duration, setup.q0, setup.v0,
                                 simulator_config=scenario.simulator_config))
    new, old = logs
    assert new.status == old.status == "ok"
    assert new.t.size == 601
    for key in ("t", "state", "estimate", "u", "reference", "diagnostics"):
        assert np.array_equal(getattr(new, key), getattr(old, key)), key


def test_a_publish_and_a_discrete_update_at_the_same_sample_time_read_different_random_source_samples():
    """At t_k a RandomSource shows a publish w_k and a discrete update w_{k+1}.

    A source of time or discrete state gives both readers one value at t_k (the one the
    discrete updates read), which is why the pre-drawn noise logs, without a delay line,
    the estimate the law read.
    """
    size, seed = 2, 9
    b = DiagramBuilder()
    source = b.AddSystem(RandomSource(RandomDistribution.kGaussian, size, T))
    hold = b.AddSystem(ZeroOrderHold(T, size))
    b.Connect(source.get_output_port(), hold.get_input_port())
    published, held = b.AddSystem(VectorLogSink(size, T)), b.AddSystem(VectorLogSink(size, T))
    b.Connect(source.get_output_port(), published.get_input_port())
    b.Connect(hold.get_output_port(), held.get_input_port())
    diagram = b.Build()
    ctx = diagram.CreateDefaultContext()
    source.SetRandomContext(source.GetMyMutableContextFromRoot(ctx), RandomGenerator(seed))
    Simulator(diagram, ctx).AdvanceTo(0.5)
    rows = gaussian_samples(202, size, seed)
    pub = published.FindLog(ctx).data().T      # publish at t_k
    read = held.FindLog(ctx).data().T[1:]      # the hold's value at t_{k+1}: what its update at t_k read
    assert np.array_equal(pub, rows[:201])
    assert np.array_equal(read, rows[1:201])
    assert not np.any(pub[:-1] == read)


def test_without_delay_the_logged_estimate_is_the_one_the_law_read(monkeypatch):
    """furuta-eic, mild gap (no delay), 1 s: the law's ``e_a`` (logged one period later) is the logged
    estimate minus the reference, bit for bit, with the pre-drawn noise; with the ``RandomSource``
    the logged estimate carries the previous sample and the equality fails."""
    from eic_drake.experiment import get_experiment, make_scenario
    from eic_drake.simulation import simulate

    scenario = make_scenario("furuta-eic", None, duration=1.0, seed=3)
    assert scenario.reality_gap().delay_steps == 0 and scenario.reality_gap().noise_std > 0
    agree = {}
    for predrawn in (True, False):
        with monkeypatch.context() as m:
            if not predrawn:
                m.setattr(closed_loop, "EncoderSensor", functools.partial(EncoderSensor, predraw_noise=False))
            setup = get_experiment("furuta-eic").build(scenario)
            log = simulate(setup.loop, scenario.duration, setup.q0, setup.v0,
                           simulator_config=scenario.simulator_config)
        e_a = log.diagnostics[1:, setup.loop.controller.diagnostic("e_a[theta1]")]
        read = log.estimate[:-1, 0] - log.reference[:-1, 0]  # the update at t_k is logged at t_(k+1)
        agree[predrawn] = np.mean(e_a[1:] == read[1:])
    assert agree[True] == 1.0
    assert agree[False] < 0.05
