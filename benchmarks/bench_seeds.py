"""Errors of the README's model-based rows over seeds, under one or more integrator settings.

Per row and setting, ``--seeds`` seeded runs (``run_experiment``, no plots) and, per error
channel, the mean over the seeds ± the std over the seeds of the steady |e| mean. For
every setting after the first, the per-seed (paired) relative change against the first,
next to the seed-to-seed spread (CV), the yardstick of docs/simulation.md#integrator.

    python benchmarks/bench_seeds.py [--seeds 5] [--settings default,rk3,rk2,rk3tight]
        [--rows furuta-eic,leg3-peic] [--duration 30] [--json OUT.json]

Settings: ``default`` (the experiment's own ``simulator_config``), ``rk3`` (error-controlled
RK3 at 1e-4, Drake's default), ``rk2`` (fixed-step RK2 at the control period),
``rk3tight`` (error-controlled RK3 at 1e-7, a reference).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from eic_drake.experiment import run_experiment

#: The README's model-based rows: (experiment, scenario overrides).
ROWS = [("furuta-eic", {}), ("furuta-eic", {"gap": "none", "disturbance": None}), ("leg3-peic", {}),
        ("leg3-neic", {}), ("leg3-neic", {"alpha": 1.5}), ("cart3-ceic-tuned", {})]

#: Integrator settings (``None``: the experiment's default).
SETTINGS = {"default": None,
            "rk3": {"integration_scheme": "runge_kutta3", "use_error_control": True, "accuracy": 1e-4},
            "rk2": {"integration_scheme": "runge_kutta2", "use_error_control": False},
            "rk3tight": {"integration_scheme": "runge_kutta3", "use_error_control": True, "accuracy": 1e-7}}


def row_label(name: str, overrides: dict) -> str:
    """``name`` plus its overrides as ``key=value`` (the row's label).

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict
        Scenario overrides of the row.
    """
    return name + "".join(f" {k}={v}" for k, v in sorted(overrides.items()))


def sweep(rows, settings, seeds: int, duration: float) -> dict:
    """``{row: {setting: [per-seed record]}}`` with errors, status and CPU seconds.

    Parameters
    ----------
    rows : list of (str, dict)
        Experiments and their overrides.
    settings : list of str
        Keys of :data:`SETTINGS`.
    seeds : int
        Seeds 0 .. seeds-1.
    duration : float
        Simulated seconds per run.
    """
    out = {}
    for name, overrides in rows:
        label = row_label(name, overrides)
        for setting in settings:
            for seed in range(seeds):
                over = dict(overrides)
                if SETTINGS[setting] is not None:
                    over["simulator_config"] = SETTINGS[setting]
                start = time.process_time()
                r = run_experiment(name, over, seed=seed, duration=duration, plots=False)
                out.setdefault(label, {}).setdefault(setting, []).append({
                    "seed": seed, "status": r.metrics["status"], "cpu_s": time.process_time() - start,
                    "errors": {k: v["mean"] for k, v in r.metrics["errors"].items()}})
    return out


def summary_lines(results: dict) -> list:
    """Text lines: per row and setting the mean ± std over seeds, then the paired changes.

    Parameters
    ----------
    results : dict
        As returned by :func:`sweep`.
    """
    lines = []
    for label, by_setting in results.items():
        lines.append(f"## {label}")
        names = list(next(iter(by_setting.values()))[0]["errors"])
        for setting, recs in by_setting.items():
            ok = sum(r["status"] == "ok" for r in recs)
            cells = []
            for n in names:
                vals = [r["errors"][n] for r in recs]
                sd = statistics.stdev(vals) if len(vals) > 1 else 0.0
                cells.append(f"{n} {statistics.mean(vals):.5f} ± {sd:.5f}")
            lines.append(f"  {setting:<9} ok {ok}/{len(recs)} | " + " | ".join(cells))
        settings = list(by_setting)
        first = by_setting[settings[0]]
        for setting in settings[1:]:
            for n in names:
                base = [r["errors"][n] for r in first]
                rel = [(o["errors"][n] - b) / b for o, b in zip(by_setting[setting], base) if b != 0]
                if len(rel) < 2:
                    continue
                cv = statistics.stdev(base) / statistics.mean(base) if statistics.mean(base) else 0.0
                lines.append(f"    {setting} vs {settings[0]} {n}: paired {100 * statistics.mean(rel):+.2f} "
                             f"± {100 * statistics.stdev(rel):.2f} %, seed CV {100 * cv:.1f} %")
    return lines


def main():
    """Command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--settings", default="default,rk3,rk2")
    parser.add_argument("--rows", default="", help="comma-separated experiment names (default: all rows)")
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--json", help="also write the per-seed records to this file")
    args = parser.parse_args()
    settings = [s for s in args.settings.split(",") if s]
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        parser.error(f"unknown setting(s) {unknown}: use {', '.join(SETTINGS)}")
    wanted = set(args.rows.split(",")) if args.rows else None
    rows = [r for r in ROWS if wanted is None or r[0] in wanted]
    results = sweep(rows, settings, args.seeds, args.duration)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    print("\n".join(summary_lines(results)))


if __name__ == "__main__":
    main()
