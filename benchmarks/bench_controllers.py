"""Controller-step time and simulation speed of every model-based experiment.

Prints, per experiment, the median and p95 controller-step time (µs, measured inside the
controller's discrete update and logged in its diagnostics) and the simulated seconds per
wall second of the whole closed loop (plant, gap, sensors, estimator, controller, loggers).

    python benchmarks/bench_controllers.py [--duration 30] [EXPERIMENT ...]

Targets (issue 3, 2-core machine): model-based step ≤ 50 µs median; each 30 s experiment
≥ 30× faster than real time. Run it on an otherwise idle machine.
"""

import argparse
import time

import numpy as np

from eic_drake.experiment import run_experiment

DEFAULT = ["furuta-eic", "furuta-lqr", "leg3-eic", "leg3-peic", "leg3-neic"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiments", nargs="*", default=DEFAULT)
    parser.add_argument("--duration", type=float, default=30.0)
    args = parser.parse_args()
    print(f"{'experiment':<18} {'status':<9} {'sim s':>6} {'wall s':>7} {'x real time':>11} "
          f"{'step median µs':>15} {'step p95 µs':>12}")
    for name in args.experiments:
        start = time.perf_counter()
        r = run_experiment(name, duration=args.duration)
        wall = time.perf_counter() - start
        m = r.metrics
        step = m.get("controller_step_us", {"median": float("nan"), "p95": float("nan")})
        print(f"{name:<18} {m['status']:<9} {m['final_time']:6.1f} {m['wall_s']:7.2f} "
              f"{m['realtime_factor']:11.1f} {step['median']:15.1f} {step['p95']:12.1f}"
              f"   (build+run {wall:.2f} s)")


if __name__ == "__main__":
    main()
