"""GP speed: per-step prediction cost (exact, fast exact, sparse) and furuta-eic-gp real-time factors.

    python benchmarks/bench_gp.py [--points 500 1000 2000 5000] [--duration 30] [--repeats 3]
        [--inducing 100] [--max-exact 2000] [--formulation structured|structured-iv] [--skip-runs] [--json]

``--formulation structured-iv`` (the default of ``furuta-eic-gp``) measures that model instead: its
parametric part adds three plant calls to a ``terms`` query, and its coverage variance is the
``m+v`` cost (the sparse GP covers ``structured`` only, so part 1 skips ``fitc`` and part 2 runs
``exact`` and ``reference`` at N = 500).

Part 1, prediction (the structured GP of ``furuta-eic-gp``, hyperparameters of the exact fit
on 500 points, conditioned on N points of the same data run): µs per call (median, p95 over
2000 held-out queries, CPU time) of

- ``m+v``: ``mean_and_variance`` (the GpEstimator's call, once per control period);
- ``terms``: ``terms(q, q̇)`` (the array law's call, ~4 per period: BEM candidates and the final model;
  the Furuta's float GP law reads the BEM's row from the GP's parts and calls ``terms`` once, at the
  measured state, where it is remembered: docs/gp-speed.md#float-gp-law);
- ``step``: ``m+v + 4 terms``, the GP's cost per control period;

for ``reference`` (StructuredGp's own code: Cholesky solve), ``exact`` (FastStructuredGp: one
stacked kernel product, low-rank eigen variance with exact fallback) and ``fitc`` (M
inducing inputs). The exact models stop at ``--max-exact`` points (N = 5000 needs a 5000²
eigendecomposition per channel); the fast path's largest relative variance error and mean
error against the reference are printed with it, the sparse model's against the exact GP
on the same N points.

Part 2, closed loop: CPU seconds of one ``--duration`` s run (``time.process_time`` around
``simulate``, build excluded; medians of ``--repeats`` round-robin rounds) and the real-time
factor of ``furuta-eic-gp`` with ``gp_approximation`` reference / exact at N = 500 and fitc at
every N, beside ``furuta-eic`` with the same ``hardware`` gap (the loop without the GP) and
the ratio to it. Targets (issue 14): ``exact`` N = 500 ≥ 15×, ``fitc`` N = 2000 ≥ 15×.

Models and data are cached under ``$EIC_DRAKE_CACHE``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_floor import _run  # noqa: E402  (same measurement as the floor benchmark)

from eic_drake.experiment import make_scenario  # noqa: E402
from eic_drake.gp.fast_predict import FastStructuredGp  # noqa: E402
from eic_drake.gp.sparse import SparseStructuredGp, sparse_data  # noqa: E402
from eic_drake.gp.structured import StructuredGp  # noqa: E402
from eic_drake.gp.training import cached_model  # noqa: E402


def _thread_time(fn, queries, n=2000):
    """Per-call µs (median, p95) with ``thread_time``: total of batches of 20 calls (the clock's resolution)."""
    fn(queries[0])
    batch, out = 20, []
    for b in range(n // batch):
        s = time.thread_time_ns()
        for i in range(batch):
            fn(queries[(b * batch + i) % len(queries)])
        out.append((time.thread_time_ns() - s) * 1e-3 / batch)
    return float(np.median(out)), float(np.percentile(out, 95))


def prediction_rows(settings, points, inducing, max_exact, sparse=True):
    """Part 1 rows (one per N and method)."""
    base = cached_model(settings, 500)
    base.set_active([True] * base.C)
    rows = []
    for N in points:
        data = sparse_data(settings, N)
        Xq = data["Xt"][:400]
        models = {}
        if N <= max_exact:
            models["reference"] = base if N == 500 else StructuredGp(data["X"], data["Y"], base.hyper, base.scaling,
                                                                     base.metadata)
            models["reference"].set_active([True] * base.C)
            models["exact"] = FastStructuredGp(models["reference"])
        if sparse:
            models["fitc"] = SparseStructuredGp(base, data["X"], data["Y"], inducing, "fitc")
        ref = models.get("reference")
        for method, m in models.items():
            mv = _thread_time(lambda x: m.mean_and_variance(x), Xq)
            te = _thread_time(lambda x: m.terms(x[:m.N], x[m.N:2 * m.N]), Xq)
            row = {"N": N, "method": method, "mv_us": mv, "terms_us": te,
                   "step_us": mv[0] + 4 * te[0], "inducing": getattr(m, "inducing", None)}
            if ref is not None and m is not ref:
                mr, vr = ref.predict_batch(Xq, return_variance=True)
                mm, vm = m.predict_batch(Xq, return_variance=True)
                row["mean_max_abs_error"] = float(np.max(np.abs(mm - mr)))
                row["variance_max_rel_error"] = [float(v) for v in np.max(np.abs(vm - vr) / np.maximum(vr, 1e-300), 0)]
                row["variance_median_rel_error"] = [float(v) for v in np.median(np.abs(vm - vr) / np.maximum(vr, 1e-300), 0)]
            rows.append(row)
    return rows


def run_rows(points, duration, repeats, inducing, formulation="structured"):
    """Part 2 rows: round-robin repeats of each loop, medians."""
    configs = [("furuta-eic", {"gap": "hardware"}, "no GP")]
    st = {"gp_formulation": formulation}  # structured: what the fast path and the sparse GP cover (docs/gp-speed.md)
    configs += [("furuta-eic-gp", {**st, "points": 500, "gp_approximation": a}, f"{a} N=500")
                for a in ("reference", "exact")]
    if formulation == "structured":
        configs += [("furuta-eic-gp", {**st, "points": N, "gp_approximation": "fitc", "gp_inducing": inducing},
                     f"fitc N={N}") for N in points]
    runs = {label: [] for _, _, label in configs}
    for _ in range(repeats):
        for name, over, label in configs:
            runs[label].append(_run(name, over, duration, "law"))
    rows = []
    floor = statistics.median(r["cpu_s"] for r in runs["no GP"])
    for name, over, label in configs:
        rs = runs[label]
        cpu = statistics.median(r["cpu_s"] for r in rs)
        sim = statistics.median(r["sim_s"] for r in rs)
        rows.append({"loop": label, "experiment": name, "overrides": over, "status": rs[-1]["status"],
                     "cpu_s": cpu, "realtime_factor": sim / cpu, "ratio_to_no_gp": cpu / floor,
                     "step_median_us": statistics.median(r["step"]["median"] for r in rs),
                     "step_p95_us": statistics.median(r["step"]["p95"] for r in rs),
                     "cpu_s_all": [r["cpu_s"] for r in rs]})
    return rows


def main():
    """Command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, nargs="+", default=[500, 1000, 2000, 5000])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--inducing", type=int, default=100)
    parser.add_argument("--max-exact", type=int, default=2000)
    parser.add_argument("--skip-runs", action="store_true", help="only the prediction figures")
    parser.add_argument("--skip-prediction", action="store_true", help="only the closed-loop figures")
    parser.add_argument("--formulation", default="structured", choices=["structured", "structured-iv"])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    from eic_drake.diagrams.gp import data_settings

    settings = data_settings(make_scenario("furuta-eic-gp", {"gp_formulation": args.formulation}))
    out = {"load_average_start": os.getloadavg()[0], "cores": os.cpu_count(), "points": args.points,
           "inducing": args.inducing, "duration": args.duration, "repeats": args.repeats,
           "formulation": args.formulation}
    sparse = args.formulation == "structured"
    if not args.skip_prediction:
        out["prediction"] = prediction_rows(settings, args.points, args.inducing, args.max_exact, sparse)
    if not args.skip_runs:
        out["runs"] = run_rows(args.points, args.duration, args.repeats, args.inducing, args.formulation)
    out["load_average_end"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"load average {out['load_average_start']:.2f} on {out['cores']} cores (CPU time)")
    for r in out.get("prediction", []):
        err = ""
        if "variance_max_rel_error" in r:
            err = (f"  mean err {r['mean_max_abs_error']:.1e}, variance rel err max "
                   + ", ".join(f"{v:.1e}" for v in r["variance_max_rel_error"]))
        print(f"N={r['N']:5d} {r['method']:9s} m+v {r['mv_us'][0]:6.1f} µs (p95 {r['mv_us'][1]:6.1f})  "
              f"terms {r['terms_us'][0]:5.1f} µs (p95 {r['terms_us'][1]:5.1f})  step {r['step_us']:6.1f} µs{err}")
    for r in out.get("runs", []):
        print(f"{r['loop']:16s} {r['status']:9s} CPU {r['cpu_s']:6.2f} s  {r['realtime_factor']:5.1f}x real time  "
              f"/no-GP {r['ratio_to_no_gp']:4.2f}  step median {r['step_median_us']:6.1f} µs p95 {r['step_p95_us']:6.1f}")
    print(f"load average {out['load_average_end']:.2f}")


if __name__ == "__main__":
    main()
