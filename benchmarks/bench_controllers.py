"""Controller-step time and simulation speed of every model-based experiment.

Prints, per experiment, the median and p95 controller-step time (µs, measured inside the
controller's discrete update and logged in its diagnostics) and the simulated seconds per
wall second of the whole closed loop (plant, gap, sensors, estimator, controller, loggers).

    python benchmarks/bench_controllers.py [--duration 30] [EXPERIMENT ...]
    python benchmarks/bench_controllers.py --blocks [--repeats 5] [--reference 43c1173|f7be8a3]

``--blocks`` times each controller block alone (one discrete update per step, fixed inputs
moved along a seeded random walk, CPU time per step and the controller's own step median,
medians of the repeats) for the lean laws and for a reference kept in ``tests/reference/``,
interleaved, and prints both and their ratio: the implementation of commit 43c1173
(default), or ``f7be8a3``, the float paths before the bit-identical second pass
(docs/simulation.md#lean-laws; EIC m = 1 and CEIC blocks only), which is also the
reference of the CEIC third pass (docs/controllers.md#lean-ceic).

Targets (issue 3, 2-core machine): model-based step ≤ 50 µs median; each 30 s experiment
≥ 30× faster than real time. Run it on an otherwise idle machine.
"""

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from eic_drake.experiment import run_experiment

DEFAULT = ["furuta-eic", "furuta-lqr", "leg3-eic", "leg3-peic", "leg3-neic"]
BLOCKS = [("furuta-eic", "eic"), ("leg3-peic", "eic"), ("leg3-neic", "eic"), ("leg3-eic", "eic"),
          ("cart3-ceic", "ceic"), ("cart3-ceic-tuned", "ceic")]
REFERENCE = Path(__file__).resolve().parent.parent / "tests" / "reference"


def _module(kind, reference):
    if not reference:
        import eic_drake.controllers.ceic as ceic
        import eic_drake.controllers.eic as eic
        return eic if kind == "eic" else ceic
    sys.path.insert(0, str(REFERENCE))
    if reference == "f7be8a3":
        if kind == "ceic":
            import ceic_f7be8a3
            return ceic_f7be8a3
        return None  # built from the present block (_block_f7be8a3)
    name = "eic_43c1173" if kind == "eic" else "ceic_43c1173"
    spec = importlib.util.spec_from_file_location(name, REFERENCE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _block(name, kind, module):
    from eic_drake.eic_setup import physical_model
    from eic_drake.experiment import make_scenario
    sc = make_scenario(name)
    if kind == "eic":
        g = sc.gains
        return module.make_eic_family_controller(
            sc.controller, physical_model(sc), module.EicGains(g.kp1, g.kd1, g.kp2, g.kd2), sc.rate,
            alpha=getattr(sc, "alpha", 1.0), q_au=getattr(sc, "q_au", None), bem_velocity=sc.bem_velocity,
            bem_feedforward=sc.bem_feedforward)
    from eic_drake.diagrams.cart3 import cart_model
    gains = sc.cascade_gains()
    return module.CeicController(cart_model(sc), module.CascadeGains(list(gains.a), list(gains.b)), sc.rate,
                                 order=sc.order, variant=sc.variant, bem_reference=sc.bem_reference,
                                 bem_acceleration=sc.bem_acceleration, bem_velocity=sc.bem_velocity)


def _block_f7be8a3(name):
    """The EIC block with the f7be8a3 float path (tests/reference/eic_scalar_f7be8a3.py)."""
    if str(REFERENCE) not in sys.path:
        sys.path.insert(0, str(REFERENCE))
    import eic_drake.controllers.eic as eic
    from eic_scalar_f7be8a3 import ScalarF7be8a3
    new = _block(name, "eic", eic)
    return ScalarF7be8a3(new.model, new.choice, eic.EicGains(new.kp1, new.kd1, new.kp2, new.kd2), 1.0 / new.period,
                         bem_velocity="reference" if new.bem_use_reference else "measured",
                         bem_feedforward=new.bem_feedforward)


def _time_block(ctrl, steps=1000, seed=0):
    ctx = ctrl.CreateDefaultContext()
    N, n = ctrl.N, ctrl.n
    rng = np.random.default_rng(seed)
    x = np.zeros(2 * N)
    x[:N] = rng.normal(0, 0.02, N)
    xs = []
    for _ in range(steps):
        x[:N] += rng.normal(0, 0.001, N)
        x[N:] = 0.95 * x[N:] + rng.normal(0, 0.01, N)
        xs.append(x.copy())
    ctrl.GetInputPort("reference").FixValue(ctx, np.zeros(3 * n))
    ctrl.GetInputPort("estimated_acceleration").FixValue(ctx, np.zeros(N))
    port = ctrl.GetInputPort("estimated_state")
    prof = getattr(ctrl, "profiler", None)  # the 43c1173 blocks log their step time in the diagnostics
    if prof is not None:
        prof.reset()
    start = time.process_time()
    for xk in xs:
        port.FixValue(ctx, xk)
        ctx.SetDiscreteState(ctrl.EvalUniquePeriodicDiscreteUpdate(ctx))
    cpu = (time.process_time() - start) / steps * 1e6
    summary = prof.summary() if prof is not None else None
    return cpu, (summary["median"] if summary else float("nan"))


def blocks(repeats, reference="43c1173"):
    """CPU µs per discrete update (and step median) of each block, lean vs reference (module docstring).

    Parameters
    ----------
    repeats : int
        Interleaved rounds.
    reference : {"43c1173", "f7be8a3"}
        The reference implementation in ``tests/reference/``.
    """
    import os
    print(f"load average {os.getloadavg()[0]:.2f}; reference {reference}; CPU µs per update incl. Drake "
          "dispatch, and the step median (profiler)")
    print(f"{'block':<18}{'lean µs':>9}{'reference µs':>14}{'ratio':>7}{'step lean':>11}{'step ref':>10}")
    for name, kind in BLOCKS:
        new = _block(name, kind, _module(kind, False))
        old = _block_f7be8a3(name) if (reference == "f7be8a3" and kind == "eic") else \
            _block(name, kind, _module(kind, reference))
        t_new, t_old = [], []
        for _ in range(repeats):
            t_new.append(_time_block(new))
            t_old.append(_time_block(old))
        a, b = statistics.median(t[0] for t in t_new), statistics.median(t[0] for t in t_old)
        sa, sb = statistics.median(t[1] for t in t_new), statistics.median(t[1] for t in t_old)
        print(f"{name:<18}{a:9.1f}{b:14.1f}{a / b:7.2f}{sa:11.1f}{sb:10.1f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiments", nargs="*", default=DEFAULT)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--blocks", action="store_true", help="time the controller blocks alone (lean vs reference)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--reference", default="43c1173", choices=["43c1173", "f7be8a3"])
    args = parser.parse_args()
    if args.blocks:
        blocks(args.repeats, args.reference)
        return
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
