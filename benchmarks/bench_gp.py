"""GP speed: training time, per-call prediction cost, GP controller step and real-time factor.

    python benchmarks/bench_gp.py [--duration 30] [--points 500] [--skip-runs]

Prints, for N training points:

- fit time of one model (the Furuta's 2 channels, the leg's 3) on data from the simulated
  robot with the ``hardware`` gap (targets issue 4: ≤ 5 s per model at N = 500);
- median µs of ``mean`` (full, and one changed input as in the BEM), ``mean_and_variance``
  and scikit-learn's ``predict`` for comparison;
- for ``furuta-eic-gp`` (and ``leg3-peic-gp`` on the physical model) over a 30 s run: the
  controller-step median and p95 (µs, logged by the controller; it includes the lazy
  GpEstimator evaluation) and the simulated seconds per wall second (targets: ≤ 150 µs,
  ≥ 10×).

The machine's load average is printed with the figures: on a shared 2-core machine the
timings scale with it. Models are trained in a temporary cache (not the user's).
"""

import argparse
import os
import tempfile
import time

import numpy as np


def _median_us(fn, n=2000):
    fn()
    ts = np.empty(n)
    for i in range(n):
        s = time.perf_counter()
        fn()
        ts[i] = time.perf_counter() - s
    return float(np.median(ts) * 1e6)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--skip-runs", action="store_true", help="only training and prediction figures")
    args = parser.parse_args()
    os.environ["EIC_DRAKE_CACHE"] = tempfile.mkdtemp(prefix="eic_gp_bench_")

    from eic_drake.gp.data import collect, default_settings, draw, input_dims, nominal_for, residual_targets
    from eic_drake.gp.fit import fit_gp

    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; N = {args.points}")
    models = {}
    for robot, nominal in (("furuta", "n1"), ("leg3", "physical")):
        settings = default_settings(robot, nominal=nominal)
        data = collect(settings)
        Y = residual_targets(data, nominal_for(settings))
        idx, test = draw(data, args.points, 0)
        start = time.perf_counter()
        gp, regs = fit_gp(data.x[idx], Y[idx], input_dims=input_dims(data.partition, settings.inputs),
                          return_regressors=True)
        fit = time.perf_counter() - start
        models[robot] = (gp, regs, data.x[test])
        print(f"fit {robot:6s} ({gp.C} channels, d = {gp.d}): {fit:6.2f} s  "
              f"({fit / gp.C:.2f} s per channel)")

    for robot, (gp, regs, Xq) in models.items():
        xs = [Xq[i] for i in range(min(200, len(Xq)))]
        it = iter(range(10 ** 9))
        full = _median_us(lambda: gp.mean(xs[next(it) % len(xs)] + 1e-9 * next(it)))
        x = xs[0].copy()
        col = int(gp.input_dims[len(gp.input_dims) // 3 - 1])

        def candidate():
            x[col] += 1e-6
            return gp.mean(x)

        gp.mean(x)
        inc = _median_us(candidate)
        both = _median_us(lambda: gp.mean_and_variance(xs[next(it) % len(xs)] + 1e-9 * next(it)))
        Z = (np.asarray(xs)[:, gp.input_dims] - gp.x_mean) / gp.x_scale
        sk = _median_us(lambda: [r.predict(Z[:1], return_std=True) for r in regs], n=300)
        print(f"predict {robot:6s}: mean {full:6.1f} µs, mean with one changed input {inc:6.1f} µs, "
              f"mean+variance {both:6.1f} µs, scikit-learn predict (mean+std, all channels) {sk:6.1f} µs")

    if args.skip_runs:
        return
    from eic_drake.experiment import run_experiment

    for name, over in (("furuta-eic-gp", {"points": args.points}),
                       ("leg3-peic-gp", {"points": args.points, "nominal": "physical"})):
        run_experiment(name, over, duration=0.5)  # train and cache outside the timing
        r = run_experiment(name, over, duration=args.duration)
        m = r.metrics
        step = m.get("controller_step_us", {})
        print(f"{name:14s} {str(over):40s} status {m['status']:8s} step median {step.get('median', float('nan')):6.1f} µs "
              f"p95 {step.get('p95', float('nan')):7.1f} µs, {m['realtime_factor']:5.2f}x real time "
              f"({m['final_time']:.1f} s in {m['wall_s']:.1f} s)")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
