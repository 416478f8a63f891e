"""Controller step time of the CEIC block, n = 1, m = 3 (triple cart). Prints figures.

Run: ``python benchmarks/bench_ceic.py``. Two measurements per variant:

1. in the closed loop (``eic-drake run`` machinery, mild gap, x^d = 2 sin 0.8t, 10 s): the
   controller's step profiler (``metrics["controller_step_us"]``, the law's own cost);
2. the block alone under a ``Simulator`` with slowly moving fixed inputs: wall time per
   periodic update, including Drake's event dispatch.

The published law runs with the tuned gains that balance (``PUBLISHED_TUNED``), so the
closed-loop figure is a balancing run, not a fall. Target: median ≤ 150 µs.
"""

import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from eic_drake.diagrams.cart3 import PUBLISHED_TUNED, SMALL_INITIAL_STATE, CeicScenario, cart_model  # noqa: E402
from eic_drake.controllers.ceic import CascadeGains, CeicController  # noqa: E402
from eic_drake.experiment import run_experiment  # noqa: E402


def closed_loop(name, overrides):
    r = run_experiment(name, dict(overrides, initial_state=dict(SMALL_INITIAL_STATE)), duration=10.0)
    step = r.metrics["controller_step_us"]
    return r.metrics["status"], step["median"], step["p95"], r.metrics["realtime_factor"]


def standalone(variant, gains, periods=3000):
    model = cart_model(CeicScenario())
    ctrl = CeicController(model, gains, 500.0, variant=variant)
    ctx = ctrl.CreateDefaultContext()
    c = model.coordinates
    q = np.array([0.05, 0.02, -0.01, 0.015])
    x = np.concatenate([c.to_plant(q), c.to_plant(np.array([0.1, 0.05, -0.02, 0.01]))])
    ctrl.GetInputPort("estimated_state").FixValue(ctx, x)
    ctrl.GetInputPort("reference").FixValue(ctx, np.array([0.0, 0.1, 0.0]))
    ctrl.GetInputPort("estimated_acceleration").FixValue(ctx, np.zeros(4))
    sim = Simulator(ctrl, ctx)
    sim.AdvanceTo(0.01)
    start = time.perf_counter()
    sim.AdvanceTo(0.01 + periods / 500.0)
    per = (time.perf_counter() - start) / periods * 1e6
    return per, ctrl.profiler.summary()["median"]


def main():
    a, b = PUBLISHED_TUNED
    published = {"a0": a[0], "a1": a[1], "a2": a[2], "a3": a[3], "b0": b[0], "b1": b[1], "b2": b[2], "b3": b[3]}
    print("CEIC controller step, n = 1, m = 3 (triple cart), 500 Hz")
    print(f"{'variant':<28}{'closed loop median':>20}{'p95':>10}{'standalone/update':>20}{'RTF':>8}")
    for label, name, over, variant, gains in (
            ("published (tuned gains)", "cart3-ceic", published, "published", CascadeGains(list(a), list(b))),
            ("flat (ours)", "cart3-ceic-tuned", {}, "flat", None)):
        status, med, p95, rtf = closed_loop(name, over)
        if gains is None:
            from eic_drake.diagrams.cart3 import TUNED_A, TUNED_B
            gains = CascadeGains(list(TUNED_A), list(TUNED_B))
        per, _ = standalone(variant, gains)
        print(f"{label:<28}{med:>17.0f} µs{p95:>7.0f} µs{per:>17.0f} µs{rtf:>7.1f}x   ({status})")
    print("target: median <= 150 µs")


if __name__ == "__main__":
    main()
