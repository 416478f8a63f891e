"""Speed of each experiment against its floor: the same loop with a Python and a C++ zero controller.

Per experiment, in one process, ``--repeats`` rounds (round-robin over the three loops so
that machine load hits them alike), medians over the rounds of:

- CPU seconds of one ``--duration`` s run (``time.process_time`` around ``simulate``, build
  excluded) and the real-time factor ``duration / CPU s``;
- the controller step, median and p95 (µs, the controller's profiler: the law's own cost);
- the same closed loop (plant, reality gap, sensors, estimator, the five loggers) with a
  **Python zero controller** (a :class:`~eic_drake.controllers.base.ControllerBase` that
  writes ``u = 0``) and with a **C++ zero controller** (a ``MatrixGain`` of zeros behind a
  ``ZeroOrderHold`` at the control period, so that ``u`` is discrete state as a law's is),
  and the ratios ``CPU s / floor CPU s``.

The zero-controller loops run without gravity (the robot stays near its initial state, as
in a balanced run; a falling, swinging robot would make the error-controlled integrator cut
its steps and measure the fall instead of the loop), unbounded, over the same simulated time.

    python benchmarks/bench_floor.py [EXPERIMENT ...] [--duration 30] [--repeats 3]
        [--set KEY=VALUE ...] [--json]

``--set`` overrides scenario keys as ``eic-drake run --set`` does (e.g.
``--set simulator_config.integration_scheme=runge_kutta2`` where the scenario has it).
``--integrator SCHEME`` is the shortcut for a fixed step at the control period:
``--set simulator_config.integration_scheme=SCHEME --set simulator_config.use_error_control=false``.
The last columns are the law run's integrator steps and derivative evaluations per
control period and its error-control step cuts (``RunLog.integrator_stats``); the header
states the load average before and after (the ratios to the floors measured in the same
run are what compares across loads).

Targets (issue 14): furuta-eic, leg3-peic/neic ≥ 40× real time, cart3-ceic-tuned ≥ 30×,
each within 3× of the Python-zero floor; controller step ≤ 30 µs (Furuta), ≤ 50 µs
(3-link, cart). Run it with ``nice`` on an otherwise quiet machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

import numpy as np
import yaml
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain, ZeroOrderHold

from eic_drake.controllers.base import ControllerBase, ControllerContract, DiagnosticsLayout, StepProfiler
from eic_drake.experiment import closed_loop_setup, get_experiment, make_scenario
from eic_drake.motor import DcMotorParameters
from eic_drake.simulation import simulate

DEFAULT = ["furuta-eic", "leg3-peic", "leg3-neic", "cart3-ceic-tuned"]


class PythonZero(ControllerBase):
    """``u = 0`` from a Python periodic update (the Python floor).

    Parameters
    ----------
    model : DynamicsModel
        The experiment's controller model (ports sized from it).
    rate : float
        Control rate (Hz).
    """

    def __init__(self, model, rate):
        super().__init__(model, rate, DiagnosticsLayout([("zero", None)]))

    def step(self, context, x, ref, acc, var, u, diagnostics, memory):
        """Leave ``u = 0``.

        Parameters
        ----------
        context, x, ref, acc, var, u, diagnostics, memory
            As :meth:`ControllerBase.step`.
        """


class CppZero(ControllerContract, Diagram):
    """``u = 0`` and empty diagnostics from ``MatrixGain`` s of zeros (no Python in the loop).

    Parameters
    ----------
    model : DynamicsModel
        The experiment's controller model.
    rate : float
        Control rate (Hz).
    held : bool
        Hold ``u`` in a ``ZeroOrderHold`` at the control period (default): ``u`` is then
        discrete state, as a law's is, and the derivative evaluations between samples do
        not evaluate the sensor and estimator chain. ``False``: ``u`` feeds through from
        the estimate (the floor of the first version of this benchmark).
    """

    def __init__(self, model, rate, held=True):
        Diagram.__init__(self)
        n, N = model.n, model.n + model.m
        self.model, self.period = model, 1.0 / rate
        self.diagnostics_layout = DiagnosticsLayout([("zero", None)])
        self.profiler = StepProfiler(enabled=False)
        b = DiagramBuilder()
        gu = b.AddNamedSystem("u_zero", MatrixGain(np.zeros((n, 2 * N))))
        gd = b.AddNamedSystem("diag_zero", MatrixGain(np.zeros((1, 3 * n))))
        b.ExportInput(gu.get_input_port(), "estimated_state")
        b.ExportInput(gd.get_input_port(), "reference")
        if held:
            hold = b.AddNamedSystem("u_hold", ZeroOrderHold(self.period, n))
            b.Connect(gu.get_output_port(), hold.get_input_port())
            b.ExportOutput(hold.get_output_port(), "u")
        else:
            b.ExportOutput(gu.get_output_port(), "u")
        b.ExportOutput(gd.get_output_port(), "diagnostics")
        b.BuildInto(self)


def _loop(name, overrides, duration, variant):
    scenario = make_scenario(name, overrides, duration=duration)
    setup = get_experiment(name).build(scenario)
    if variant == "law":
        return scenario, setup, True
    model = setup.loop.controller.model
    motor = DcMotorParameters(voltage_limit=scenario.input_limit) if getattr(scenario, "motor", False) else None
    cls = PythonZero if variant == "python_zero" else CppZero
    setup = closed_loop_setup(scenario, lambda p: cls(model, scenario.rate), model, motor=motor)
    # Without the law the robot would fall and swing (the integrator then works far harder
    # than in a balanced run): the floor loops run without gravity, the robot near rest.
    setup.loop.plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
    return scenario, setup, False


def _run(name, overrides, duration, variant):
    scenario, setup, bounded = _loop(name, overrides, duration, variant)
    start = time.process_time()
    wall = time.perf_counter()
    log = simulate(setup.loop, scenario.duration, setup.q0, setup.v0,
                   unactuated_bound=setup.unactuated_bound if bounded else math.inf,
                   actuated_bound=setup.actuated_bound if bounded else None, bem_guess=setup.bem_guess,
                   simulator_config=scenario.simulator_config)
    cpu = time.process_time() - start
    wall = time.perf_counter() - wall
    step = setup.loop.controller.profiler.summary() if variant == "law" else None
    periods = max(float(log.t[-1]) / setup.loop.period, 1.0)
    stats = log.integrator_stats
    return {"cpu_s": cpu, "wall_s": wall, "sim_s": float(log.t[-1]), "status": log.status, "step": step,
            "steps_per_period": stats.get("steps", 0) / periods,
            "derivatives_per_period": stats.get("derivative_evaluations", 0) / periods,
            "step_cuts": stats.get("error_control_shrinkages", 0)}


def measure(name, overrides=None, duration=30.0, repeats=3) -> dict:
    """The table row of one experiment (medians over ``repeats`` round-robin rounds).

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict, optional
        Scenario overrides.
    duration : float
        Simulated seconds per run.
    repeats : int
        Rounds.
    """
    runs = {v: [] for v in ("law", "python_zero", "cpp_zero")}
    for _ in range(repeats):
        for variant in runs:
            runs[variant].append(_run(name, overrides, duration, variant))
    med = {v: statistics.median(r["cpu_s"] for r in rs) for v, rs in runs.items()}
    law = runs["law"]
    steps = [r["step"] for r in law if r["step"]]
    sim_s = statistics.median(r["sim_s"] for r in law)
    return {
        "experiment": name, "status": law[-1]["status"], "sim_s": sim_s, "cpu_s": med["law"],
        "realtime_factor": sim_s / med["law"],
        "step_median_us": statistics.median(s["median"] for s in steps) if steps else None,
        "step_p95_us": statistics.median(s["p95"] for s in steps) if steps else None,
        "python_zero_cpu_s": med["python_zero"], "python_zero_realtime_factor": duration / med["python_zero"],
        "cpp_zero_cpu_s": med["cpp_zero"], "cpp_zero_realtime_factor": duration / med["cpp_zero"],
        "ratio_to_python_zero": med["law"] / med["python_zero"], "ratio_to_cpp_zero": med["law"] / med["cpp_zero"],
        "repeats": repeats, "cpu_s_all": [r["cpu_s"] for r in law],
        "steps_per_period": law[-1]["steps_per_period"], "derivatives_per_period": law[-1]["derivatives_per_period"],
        "step_cuts": law[-1]["step_cuts"],
        "python_zero_steps_per_period": runs["python_zero"][-1]["steps_per_period"],
    }


def _overrides(pairs) -> dict:
    out = {}
    for item in pairs:
        key, _, value = item.partition("=")
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = yaml.safe_load(value)
    return out


def main():
    """Command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiments", nargs="*", default=DEFAULT)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--integrator", help="fixed-step Drake integration scheme at the control period")
    args = parser.parse_args()
    overrides = _overrides(args.set)
    if args.integrator:
        overrides.setdefault("simulator_config", {}).update(integration_scheme=args.integrator,
                                                            use_error_control=False)
    load_before = os.getloadavg()
    rows = [measure(name, overrides, args.duration, args.repeats) for name in args.experiments]
    load_after = os.getloadavg()
    if args.json:
        print(json.dumps({"duration": args.duration, "overrides": overrides, "integrator": args.integrator,
                          "load_average_before": load_before, "load_average_after": load_after,
                          "cpu_count": os.cpu_count(), "rows": rows}, indent=2))
        return
    print(f"{args.duration:g} s runs, CPU time, medians of {args.repeats} round-robin repeats"
          + (f", fixed-step {args.integrator}" if args.integrator else "")
          + f"; load average {load_before[0]:.2f} before, {load_after[0]:.2f} after ({os.cpu_count()} CPUs)")
    print(f"{'experiment':<18}{'status':<9}{'CPU s':>7}{'x RT':>7}{'step med':>10}{'p95':>7}"
          f"{'py-zero x RT':>14}{'C++-zero x RT':>15}{'/py-zero':>10}{'/C++-zero':>11}{'steps/T':>9}{'f/T':>6}{'cuts':>6}")
    for r in rows:
        med = f"{r['step_median_us']:.1f}" if r["step_median_us"] is not None else "-"
        p95 = f"{r['step_p95_us']:.0f}" if r["step_p95_us"] is not None else "-"
        print(f"{r['experiment']:<18}{r['status']:<9}{r['cpu_s']:7.2f}{r['realtime_factor']:7.1f}{med:>10}{p95:>7}"
              f"{r['python_zero_realtime_factor']:14.1f}{r['cpp_zero_realtime_factor']:15.1f}"
              f"{r['ratio_to_python_zero']:10.2f}{r['ratio_to_cpp_zero']:11.2f}"
              f"{r['steps_per_period']:9.2f}{r['derivatives_per_period']:6.2f}{r['step_cuts']:6d}")


if __name__ == "__main__":
    main()
