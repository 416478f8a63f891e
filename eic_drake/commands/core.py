"""Verbs ``robots``, ``describe``, ``list``, ``show`` and ``run``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError
from ..report import describe, format_table, metrics_rows, print_metrics  # noqa: F401 (re-exported)
from .common import add_scenario_arguments, dump_json, overrides_of


def register(sub):
    p = sub.add_parser("robots", help="list the shipped robots")
    p.set_defaults(func=cmd_robots)

    p = sub.add_parser("describe", help="structure and dynamics of a robot at a configuration")
    p.add_argument("robot", metavar="ROBOT_OR_URDF_PATH")
    p.add_argument("--q", default=None, help="comma-separated joint positions (plant order); default zeros")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--weld", default="", help="link of a floating-base model to weld to the world")
    p.add_argument("--nominal", action="append", default=None, metavar="NAME",
                   help="also report C1-C3 and rho(I - D^-1 Dbar) of this nominal model (repeatable; 'all')")
    p.set_defaults(func=cmd_describe)

    p = sub.add_parser("list", help="list the experiments")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("show", help="print an experiment's default scenario as YAML")
    add_scenario_arguments(p)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("run", help="run an experiment: metrics table, log.npz, metrics.json, plots")
    add_scenario_arguments(p)
    p.add_argument("--out", default=None, help="output folder (default results/NAME)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--animate", action="store_true",
                   help="also write animation.html, a self-contained replay (Meshcat on 127.0.0.1, closed after)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_run)


def cmd_robots(args):
    from ..robot_description import robot_description
    from ..robots import SHIPPED_ROBOTS, make_plant, partition_of

    rows = []
    for name, (fname, text) in SHIPPED_ROBOTS.items():
        part = partition_of(make_plant(name))
        rows.append((name, part.n, part.m, part.family, robot_description(name).summary or text))
    print(format_table(rows, ["robot", "n", "m", "family", "description"]))
    return 0


def cmd_describe(args):
    q = None
    if args.q is not None:
        try:
            q = [float(s) for s in args.q.split(",") if s.strip()]
        except ValueError:
            raise ConfigurationError(f"--q must be comma-separated numbers, got '{args.q}'") from None
    report = describe(args.robot, q, args.weld)
    if args.nominal:
        from ..report import describe_nominals

        report["nominal_reports"] = describe_nominals(args.robot, args.nominal)
    if args.json:
        print(dump_json(report))
        return 0
    print(f"robot {report['robot']}  ({report['urdf']})")
    rows = [(j, "actuated" if a else "unactuated", f"{b:g}") for j, a, b in
            zip(report["joints"], report["actuated"], report["damping"])]
    print(format_table(rows, ["joint", "", "damping"]))
    print(f"n = {report['n']} actuated, m = {report['m']} unactuated: controller family {report['family']}")
    print(f"at q = {report['q']}:")
    print("D(q) =")
    print(np.array2string(np.array(report["mass_matrix"]), precision=6, suppress_small=True))
    print(f"singular values of D_ua: {np.round(report['d_ua_singular_values'], 8).tolist()}")
    print(f"G(q) (generalized gravity force, right-hand side): {np.round(report['gravity'], 6).tolist()}")
    up = ", ".join(f"{j} = {v:.6g}" for j, v in zip(report["joints"], report["upright"]))
    print(f"upright (maximum of the potential over the unactuated joints): {up}; falls at "
          f"{report['falling_rate']:.4g} 1/s with the actuated joints locked")
    if report["zero_is_hanging"]:
        print("note: q = 0 is a hanging equilibrium (potential minimum); experiments start at the upright above")
    print(f"description: {report['description']}")
    if args.nominal:
        rows = [(nm, r["C1"], r["C2"], "-" if r["C3"] is None else r["C3"], f"{r['rho_max']:.3g}",
                 f"{r['rho_median']:.3g}", f"{r['rho_upright']:.3g}", r["coupling_signs_match"])
                for nm, r in report["nominal_reports"].items()]
        print(f"nominal models against the URDF's ({next(iter(report['nominal_reports'].values()))['samples']} "
              "seeded positions; rho < 1 is the literal GP formulation's stability condition, docs/gp.md#formulations):")
        print(format_table(rows, ["nominal", "C1", "C2", "C3", "rho max", "rho median", "rho upright",
                                  "coupling signs match"]))
    return 0


def cmd_list(args):
    from ..experiment import experiments

    rows = [(name, exp.description) for name, exp in sorted(experiments().items())]
    print(format_table(rows, ["experiment", "description"]))
    return 0


def cmd_show(args):
    from ..experiment import make_scenario
    from ..scenario import to_yaml

    scenario = make_scenario(args.name, overrides_of(args), args.duration, args.seed)
    print(f"# scenario of {args.name}")
    print(to_yaml(scenario), end="")
    return 0


def cmd_run(args):
    """``run``: validate everything, then create the folder, simulate and write (docs/errors.md).

    Exit 0 for a result (``ok``, ``diverged``, ``wall_limit``), 130 for ``interrupted``
    (its log and metrics written first).
    """
    from ..experiment import make_scenario, run_experiment

    out = Path(args.out) if args.out else Path("results") / args.name
    scenario = make_scenario(args.name, overrides_of(args), args.duration, args.seed)  # before any folder
    result = run_experiment(args.name, scenario=scenario, out_dir=out, progress=not args.quiet,
                            plots=not args.no_plots)
    written = list(result.written)
    if getattr(args, "animate", False):
        from ..animation import write_animation

        written.append(write_animation(result, out / "animation.html").path)
    from ..experiment import remove_stale_outputs

    remove_stale_outputs(out, written)
    print_metrics(args.name, result.metrics)
    print(f"wrote {out}/log.npz, {out}/metrics.json" + ("" if args.no_plots else f" and plots in {out}/")
          + (f", {out}/animation.html" if getattr(args, "animate", False) else ""))
    if result.metrics["status"] == "interrupted":
        print("eic-drake: interrupted (the log up to then and its metrics are written)", file=sys.stderr)
        return 130
    return 0
