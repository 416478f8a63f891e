"""Monte Carlo speed-up: the same seeded study on 1 and on 2 worker processes (issue 6).

    python benchmarks/bench_montecarlo.py [--runs 8] [--duration 10] [--name furuta-eic]

Each pool is warmed first (every worker imports Drake and the experiments), so the figure
is the parallel speed-up of the runs themselves; the cold time (pool start included) is
printed too. Checks that both studies give identical records. Timings are wall-clock on a
shared machine: run it when the machine is otherwise idle for a clean figure.
"""

import argparse
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

from eic_drake.analysis.montecarlo import run_monte_carlo


def _warm(delay):
    import eic_drake.diagrams.furuta  # noqa: F401
    from eic_drake import experiment  # noqa: F401
    from eic_drake.analysis import lyapunov  # noqa: F401

    time.sleep(delay)
    return os.getpid()


def study(name, runs, duration, workers):
    ctx = multiprocessing.get_context("spawn")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        pids = set(f.result() for f in [pool.submit(_warm, 1.0) for _ in range(workers)])
        t1 = time.perf_counter()
        result = run_monte_carlo(name, runs, executor=pool, duration=duration, progress=False)
        t2 = time.perf_counter()
    return result, t2 - t1, t2 - t0, len(pids)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--name", default="furuta-eic")
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--duration", type=float, default=10.0)
    args = p.parse_args()
    print(f"{args.name}: {args.runs} runs of {args.duration:g} s, cpu_count {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f} at {time.strftime('%Y-%m-%d %H:%M:%S')}")
    r1, warm1, cold1, _ = study(args.name, args.runs, args.duration, 1)
    r2, warm2, cold2, used = study(args.name, args.runs, args.duration, 2)
    per_run = sum(r["wall_s"] for r in r1.records) / args.runs
    print(f"1 worker : {warm1:7.2f} s (cold {cold1:.2f} s), {per_run:.2f} s per run")
    per_run2 = sum(r["wall_s"] for r in r2.records) / args.runs
    print(f"2 workers: {warm2:7.2f} s (cold {cold2:.2f} s), {per_run2:.2f} s per run, {used} worker processes")
    print(f"concurrency (sum of run walls / study wall): 1 worker {per_run * args.runs / warm1:.2f}, "
          f"2 workers {per_run2 * args.runs / warm2:.2f} (2.0 = both busy; the speed-up then needs 2 free cores)")
    print(f"speed-up : {warm1 / warm2:.2f}x warm, {cold1 / cold2:.2f}x cold (target >= 1.7x on 2 cores)")
    print(f"identical records: {r1.comparable() == r2.comparable()}; balanced {r2.summary['balanced']}/{args.runs}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
