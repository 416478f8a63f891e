"""Where the floor loop's control period goes: the zero-controller loop without each block.

For one experiment, the closed loop of :mod:`bench_floor` with a zero controller (no
gravity, the robot near rest, the scenario's integrator) is built in variants, each with
one block replaced by its cheapest stand-in, and timed in the same process (CPU time of
``simulate``, round-robin over ``--repeats`` rounds, medians). A block's cost is the
full loop's µs per period minus the variant's:

- ``monitor``: the ``RunMonitor`` with a period of 1e9 s (its check never runs); only the
  code before the chunked check had that block (run this script with its package on
  ``PYTHONPATH``), on the present code the variant equals ``full``;
- ``loggers``: the loop's ``VectorLogSink`` (s) publishing only at t = 0;
- ``encoder``: an exact encoder (no quantiser, no noise: a ``Demultiplexer`` and a
  ``PassThrough``);
- ``noise``: the encoder without its noise (the pre-drawn ``NoiseSequence``, with the
  ``Multiplexer`` and ``MatrixGain`` → ``Gain``);
- ``quantizer``: the encoder without quantisation;
- ``reference``: a zero reference (a ``ConstantVectorSource``);
- ``friction``: no Coulomb friction block;
- ``push``: no push block (the scenario's ``disturbance`` off);
- ``random_source``: the encoder's noise from a ``RandomSource`` (the former noise; a
  negative block cost is what the pre-drawn ``NoiseSequence`` saves). Not part of ``all``;
- ``all``: all of the above at once (what is left: plant, estimator, controller,
  saturation, motor, the simulator's own bookkeeping).

    python benchmarks/bench_loop_blocks.py [EXPERIMENT] [--controller cpp|cpp_ff|python]
        [--duration 10] [--repeats 3] [--set KEY=VALUE ...] [--json]

``--set`` overrides scenario keys as in ``bench_floor.py`` (e.g. ``--set gap=hardware``:
the encoder with one period of delay).

``--controller cpp`` (default) is ``bench_floor.CppZero``: a ``MatrixGain`` of zeros behind a
``ZeroOrderHold`` at the control period, so ``u`` is discrete state as a law's is; ``cpp_ff``
is the same without the hold (direct feedthrough from the estimate), ``python`` the
Python zero controller, ``law`` the experiment's own controller (gravity on: the run
balances, so every variant must keep it balanced). Results are per-period figures (medians and minima over the rounds); the sum of the single-block costs
need not equal ``all`` (cache sharing between blocks).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bench_floor  # noqa: E402
from eic_drake import closed_loop as cl  # noqa: E402
from eic_drake.experiment import closed_loop_setup, get_experiment, make_scenario  # noqa: E402
from eic_drake.motor import DcMotorParameters  # noqa: E402
from eic_drake.simulation import simulate  # noqa: E402

VARIANTS = ["full", "monitor", "loggers", "encoder", "noise", "quantizer", "reference", "friction", "push",
            "random_source", "all"]


@contextlib.contextmanager
def _patched(variant):
    """Replace one block of :func:`eic_drake.closed_loop.build_closed_loop` by its stand-in."""
    saved = {k: getattr(cl, k) for k in ("RunMonitor", "VectorLogSink", "EncoderSensor", "SumOfSinusoids",
                                         "friction_system")}
    parts = set(VARIANTS[1:-1]) - {"random_source"} if variant == "all" else {variant}
    try:
        if "monitor" in parts:
            cl.RunMonitor = lambda n, period: saved["RunMonitor"](n, 1e9)
        if "loggers" in parts:
            cl.VectorLogSink = lambda size, period: saved["VectorLogSink"](size, 1e9)
        if parts & {"encoder", "noise", "quantizer", "random_source"}:
            def sensor(N, period, steps, noise, delay, seed):
                steps = np.zeros_like(steps) if parts & {"encoder", "quantizer"} else steps
                noise = 0.0 if parts & {"encoder", "noise"} else noise
                # (predraw_noise only when asked: the code before it can be timed too)
                more = {"predraw_noise": False} if "random_source" in parts else {}
                return saved["EncoderSensor"](N, period, steps, noise, delay, seed, **more)
            cl.EncoderSensor = sensor
        if "reference" in parts:
            cl.SumOfSinusoids = lambda terms: saved["SumOfSinusoids"]([[] for _ in terms])
        if "friction" in parts:
            cl.friction_system = lambda partition, gap: None
        yield parts
    finally:
        for k, v in saved.items():
            setattr(cl, k, v)


def _build(name, variant, controller, duration, overrides=None):
    with _patched(variant) as parts:
        over = dict(overrides or {})
        if "push" in parts:
            over["disturbance"] = None
        scenario = make_scenario(name, over, duration=duration)
        if controller == "law":
            return scenario, get_experiment(name).build(scenario)
        model = get_experiment(name).build(scenario).loop.controller.model
        motor = DcMotorParameters(voltage_limit=scenario.input_limit) if getattr(scenario, "motor", False) else None
        cls = {"python": bench_floor.PythonZero, "cpp": bench_floor.CppZero,
               "cpp_ff": lambda m, r: bench_floor.CppZero(m, r, held=False)}[controller]
        setup = closed_loop_setup(scenario, lambda p: cls(model, scenario.rate), model, motor=motor)
    setup.loop.plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
    return scenario, setup


def _time(name, variant, controller, duration, overrides=None):
    scenario, setup = _build(name, variant, controller, duration, overrides)
    start = time.process_time()
    law = controller == "law"
    log = simulate(setup.loop, scenario.duration, setup.q0, setup.v0,
                   unactuated_bound=setup.unactuated_bound if law else math.inf,
                   bem_guess=setup.bem_guess if law else None, simulator_config=scenario.simulator_config)
    cpu = time.process_time() - start
    assert log.status == "ok", log.reason
    return cpu / (scenario.duration / setup.loop.period) * 1e6


def main():
    """Command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", nargs="?", default="furuta-eic")
    parser.add_argument("--controller", choices=["cpp", "cpp_ff", "python", "law"], default="cpp")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--variants", nargs="*", default=VARIANTS)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    overrides = bench_floor._overrides(args.set)
    variants = args.variants if "full" in args.variants else ["full"] + args.variants
    load = os.getloadavg()[0]
    runs = {v: [] for v in variants}
    for _ in range(args.repeats):
        for v in variants:
            runs[v].append(_time(args.experiment, v, args.controller, args.duration, overrides))
    med = {v: statistics.median(r) for v, r in runs.items()}
    low = {v: min(r) for v, r in runs.items()}
    rows = [{"variant": v, "us_per_period": med[v], "block_cost_us": med["full"] - med[v],
             "min_us_per_period": low[v], "min_block_cost_us": low["full"] - low[v]} for v in variants]
    if args.json:
        print(json.dumps({"experiment": args.experiment, "controller": args.controller, "overrides": overrides,
                          "load_before": load,
                          "load_after": os.getloadavg()[0], "rows": rows}, indent=2))
        return
    who = "its law" if args.controller == "law" else f"{args.controller} zero controller"
    print(f"{args.experiment}{' ' + str(overrides) if overrides else ''}, {who}, "
          f"{args.duration:g} s, medians of {args.repeats}; "
          f"load {load:.2f} -> {os.getloadavg()[0]:.2f}")
    print(f"{'without':<12}{'us/period':>10}{'block us':>10}{'min us/T':>10}{'min block':>10}")
    for r in rows:
        print(f"{r['variant']:<12}{r['us_per_period']:10.1f}{r['block_cost_us']:10.1f}"
              f"{r['min_us_per_period']:10.1f}{r['min_block_cost_us']:10.1f}")


if __name__ == "__main__":
    main()
