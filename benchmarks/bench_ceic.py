"""Controller step time of the CEIC block, n = 1, m = 3 (triple cart). Prints figures.

Run: ``python benchmarks/bench_ceic.py``. Two measurements per variant:

1. in the closed loop (``eic-drake run`` machinery, mild gap, x^d = 2 sin 0.8t, 10 s): the
   controller's step profiler (``metrics["controller_step_us"]``, the law's own cost);
2. the block alone under a ``Simulator`` with slowly moving fixed inputs: wall time per
   periodic update, including Drake's event dispatch.

The published law runs with the tuned gains that balance (``PUBLISHED_TUNED``), so the
closed-loop figure is a balancing run, not a fall. Target: median ≤ 150 µs.

``python benchmarks/bench_ceic.py --ceiling [--repeats 3]`` measures how fast the flat law's
30 s ``cart3-ceic-tuned`` run could be while bit-identical (docs/controllers.md#lean-ceic):
the law's run is recorded once, then, on the same trajectory and interleaved over the
repeats (medians of CPU time), (1) the law, (2) a step that replays the recorded ``u``,
diagnostics and memory but makes every call the lean step cannot avoid (``T x``, the
gains and plant-context reads, the plant state, mass matrix, bias and gravity, the three
small ``C`` products, the diagnostics write), (3) the replay alone, (4) the Python-zero
floor of ``bench_floor.py``.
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


def _ceiling_run(mode, record=None):
    """CPU s of one 30 s cart3-ceic-tuned run with the law, its unavoidable calls on a replay, or the replay."""
    from eic_drake.experiment import get_experiment, make_scenario
    from eic_drake.simulation import simulate
    scenario = make_scenario("cart3-ceic-tuned", duration=30.0)
    setup = get_experiment("cart3-ceic-tuned").build(scenario)
    ctrl = setup.loop.controller
    law, law_step, out = ctrl.law, ctrl.step, {}
    plant, C, Cu, T, N = law._plant, law.flat_C, law._Cu_inv, ctrl._coords.T, ctrl.N

    def recording(context, x, ref, acc, var, u, diagnostics, memory):
        law_step(context, x, ref, acc, var, u, diagnostics, memory)
        out[round(context.get_time() / ctrl.period)] = (u.copy(), diagnostics.copy(), memory.copy())

    def replay(context, x, ref, acc, var, u, diagnostics, memory):
        u0, d0, m0 = record[round(context.get_time() / ctrl.period)]
        if mode == "unavoidable":
            q, v = T @ x[:N], T @ x[N:]
            context.get_numeric_parameter(ctrl._gain_index).get_value().tolist()
            pc = ctrl.plant_context(context)
            plant.SetPositionsAndVelocities(pc, x)
            plant.CalcMassMatrix(pc).ravel().tolist()
            plant.CalcBiasTerm(pc).tolist()
            plant.CalcGravityGeneralizedForces(pc).tolist()
            (C @ q).tolist(), (C @ v).tolist(), (Cu @ q[1:]).tolist()
            diagnostics[:] = d0.tolist()
            float(diagnostics @ diagnostics)
        else:
            diagnostics[:] = d0
        u[:] = u0
        memory[:] = m0

    if mode == "record":
        ctrl.step = recording
    elif mode != "law":
        ctrl.step = replay
    start = time.process_time()
    simulate(setup.loop, scenario.duration, setup.q0, setup.v0, unactuated_bound=setup.unactuated_bound,
             actuated_bound=setup.actuated_bound, bem_guess=setup.bem_guess, simulator_config=scenario.simulator_config)
    return time.process_time() - start, out


def ceiling(repeats=3):
    """Print the ceiling table (module docstring).

    Parameters
    ----------
    repeats : int
        Interleaved rounds.
    """
    import os
    import statistics
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_floor import _run
    _, record = _ceiling_run("record")
    rows = {"law (lean flat step)": [], "unavoidable calls only, on a replay": [], "replay only": [],
            "Python-zero floor": []}
    load = os.getloadavg()[0]
    for _ in range(repeats):
        rows["law (lean flat step)"].append(_ceiling_run("law")[0])
        rows["unavoidable calls only, on a replay"].append(_ceiling_run("unavoidable", record)[0])
        rows["replay only"].append(_ceiling_run("replay", record)[0])
        rows["Python-zero floor"].append(_run("cart3-ceic-tuned", None, 30.0, "python_zero")["cpu_s"])
    print(f"cart3-ceic-tuned, 30 s runs, CPU s, medians of {repeats} interleaved rounds; load average "
          f"{load:.2f} before, {os.getloadavg()[0]:.2f} after")
    for label, values in rows.items():
        med = statistics.median(values)
        print(f"{label:<40}{med:7.3f} s {30.0 / med:7.1f}x real time")


def main():
    if "--ceiling" in sys.argv:
        ceiling(int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 3)
        return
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
