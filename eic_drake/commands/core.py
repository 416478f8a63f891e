"""Verbs ``robots``, ``describe``, ``list``, ``show`` and ``run``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError
from .common import add_scenario_arguments, dump_json, format_table, overrides_of


def register(sub):
    p = sub.add_parser("robots", help="list the shipped robots")
    p.set_defaults(func=cmd_robots)

    p = sub.add_parser("describe", help="structure and dynamics of a robot at a configuration")
    p.add_argument("robot", metavar="ROBOT_OR_URDF_PATH")
    p.add_argument("--q", default=None, help="comma-separated joint positions (plant order); default zeros")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--weld", default="", help="link of a floating-base model to weld to the world")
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


def describe(robot: str, q=None, weld: str = "") -> dict:
    """The ``describe`` report as a dictionary (keys of ``--json``).

    Parameters
    ----------
    robot : str
        Shipped robot name or URDF path.
    q : (N,) array_like, optional
        Joint positions (plant order) at which ``D``, the singular values of ``D_ua`` and
        ``G`` are evaluated (default zeros).
    weld : str
        Link welded to the world (a floating-base model).

    Returns
    -------
    dict
        ``robot``, ``urdf``, ``joints``, ``actuated``, ``n``, ``m``, ``family``, ``q``,
        ``mass_matrix``, ``d_ua_singular_values``, ``gravity``, ``damping``; and
        ``upright`` (plant order, docs/robots.md#upright), ``zero_is_hanging``,
        ``falling_rate`` (1/s), ``description`` (the description file or "generic defaults").
    """
    from ..operating_point import find_upright, is_hanging, unstable_rate
    from ..robot_description import robot_description
    from ..robots import make_plant, partition_of, resolve_robot

    desc = robot_description(robot)
    plant = make_plant(robot, weld=weld or desc.weld)
    part = partition_of(plant, source=str(robot))
    N = plant.num_positions()
    q = np.zeros(N) if q is None else np.asarray(q, float)
    if q.shape != (N,) or not np.all(np.isfinite(q)):
        raise ConfigurationError(f"--q needs {N} finite values ({', '.join(part.joint_names)}), got {q.tolist()}")
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    D = plant.CalcMassMatrix(ctx)
    g = plant.CalcGravityGeneralizedForces(ctx)
    P = part.permutation()
    Dp = P @ D @ P.T
    n = part.n
    sv = np.linalg.svd(Dp[n:, :n], compute_uv=False)
    up = find_upright(plant, part, given=desc.upright)
    return {
        "robot": str(robot),
        "urdf": str(resolve_robot(robot)[1]),
        "joints": list(part.joint_names),
        "actuated": [bool(a) for a in part.actuated],
        "n": part.n,
        "m": part.m,
        "family": part.family,
        "q": q.tolist(),
        "mass_matrix": D.tolist(),
        "d_ua_singular_values": sv.tolist(),
        "gravity": g.tolist(),
        "damping": [float(b) for b in __import__("eic_drake.robots", fromlist=["joint_damping"]).joint_damping(plant)],
        "upright": up.tolist(),
        "zero_is_hanging": is_hanging(plant, part, np.zeros(N)),
        "falling_rate": unstable_rate(plant, part, up),
        "description": desc.source,
    }


def cmd_describe(args):
    q = None
    if args.q is not None:
        try:
            q = [float(s) for s in args.q.split(",") if s.strip()]
        except ValueError:
            raise ConfigurationError(f"--q must be comma-separated numbers, got '{args.q}'") from None
    report = describe(args.robot, q, args.weld)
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


def metrics_rows(metrics: dict):
    """Rows ``(label, mean, std)`` of the error table of a run's metrics.

    Parameters
    ----------
    metrics : dict
        A run's ``metrics.json`` content.
    """
    rows = []
    for name, stats in metrics["errors"].items():
        rows.append((f"|e| {name}", stats["mean"], stats["std"]))
    rows.append(("‖e‖", metrics["error_norm"]["mean"], metrics["error_norm"]["std"]))
    return rows


def print_metrics(name: str, metrics: dict, out=None):
    """Print a run's metrics table (to stdout by default).

    Parameters
    ----------
    name : str
        Experiment name (the title line).
    metrics : dict
        The run's ``metrics.json`` content.
    out : file, optional
        Where to print (default ``sys.stdout``).
    """
    out = sys.stdout if out is None else out
    print(f"{name}: status {metrics['status']}"
          + (f" at {metrics['diverged_at']:.3f} s ({metrics['reason']})" if metrics["diverged_at"] is not None else ""),
          file=out)
    print(format_table(metrics_rows(metrics), [f"error (from {metrics['steady_window']:g} s)", "mean", "std"]), file=out)
    extra = [("effort ∫uᵀu dt", f"{metrics['effort']:.4g} {metrics['input_unit']}² s"),
             ("max |u|", f"{metrics['max_abs_u']:.4g} {metrics['input_unit']}"),
             ("wall time", f"{metrics['wall_s']:.2f} s"),
             ("real-time factor", f"{metrics['realtime_factor']:.1f}x")]
    if "controller_step_us" in metrics:
        s = metrics["controller_step_us"]
        extra.append(("controller step", f"median {s['median']:.0f} µs, p95 {s['p95']:.0f} µs"))
    if "bem_failures" in metrics:
        extra.append(("BEM not converged", f"{metrics['bem_failures']} samples"))
    if "null_space" in metrics:
        extra.append(("null-space |V_nᵀ e_a|", f"steady mean {metrics['null_space']['mean_steady']:.4g}, "
                                               f"max {metrics['null_space']['max']:.4g} rad"))
    if "status_criterion" in metrics:
        extra.append(("status decided by", metrics["status_criterion"]))
    for key, value in metrics.get("summary_lines", []):
        extra.append((key, value))
    print(format_table(extra, ["", "value"]), file=out)


def cmd_run(args):
    from ..experiment import check_output_dir, run_experiment

    out = Path(args.out) if args.out else Path("results") / args.name
    check_output_dir(out)
    result = run_experiment(args.name, overrides_of(args), duration=args.duration, seed=args.seed,
                            out_dir=out, progress=not args.quiet, plots=not args.no_plots)
    written = list(result.written)
    if getattr(args, "animate", False):
        from ..animation import write_animation

        written.append(write_animation(result, out / "animation.html").path)
    from ..experiment import remove_stale_outputs

    remove_stale_outputs(out, written)
    print_metrics(args.name, result.metrics)
    print(f"wrote {out}/log.npz, {out}/metrics.json" + ("" if args.no_plots else f" and plots in {out}/")
          + (f", {out}/animation.html" if getattr(args, "animate", False) else ""))
    return 0
