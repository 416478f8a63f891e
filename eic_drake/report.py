"""Plain-text reports shared by the command line and the notebooks.

:func:`describe` (a robot's structure and dynamics at a configuration),
:func:`print_metrics` / :func:`metrics_rows` (a run's metrics table) and
:func:`format_table`. They live in the library, not in ``eic_drake.commands``, so that
notebooks and scripts use them without the command line (docs/architecture.md#layout).
"""

from __future__ import annotations

import sys

import numpy as np

from .errors import ConfigurationError
from .robots import joint_damping, make_plant, partition_of, resolve_robot

__all__ = ["describe", "describe_nominals", "format_table", "metrics_rows", "print_metrics"]


def format_table(rows, headers) -> str:
    """A plain-text table (left-aligned first column, right-aligned others).

    Parameters
    ----------
    rows : iterable of sequence
        Cells per row (floats are printed with 4 significant digits, ``None`` as ``-``).
    headers : sequence of str
        Column titles.
    """
    cells = [[str(h) for h in headers]] + [[_fmt(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = []
    for k, row in enumerate(cells):
        parts = [row[0].ljust(widths[0])] + [row[i].rjust(widths[i]) for i in range(1, len(row))]
        lines.append("  ".join(parts))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(value) -> str:
    if isinstance(value, float):
        if value != value:
            return "nan"
        return f"{value:.4g}" if abs(value) >= 1e-3 or value == 0 else f"{value:.2e}"
    return "-" if value is None else str(value)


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
        ``falling_rate`` (1/s), ``description`` (the description file or generic defaults).
    """
    from .operating_point import find_upright, is_hanging, unstable_rate
    from .robot_description import robot_description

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
        "damping": [float(b) for b in joint_damping(plant)],
        "upright": up.tolist(),
        "zero_is_hanging": is_hanging(plant, part, np.zeros(N)),
        "falling_rate": unstable_rate(plant, part, up),
        "description": desc.source,
    }


def describe_nominals(robot: str, names=("all",), samples: int = 200, seed: int = 0) -> dict:
    """C1–C3 and ``ρ(I − D⁻¹ D̄)`` of nominal models of ``robot`` (docs/gp.md#conventions).

    Each nominal is built as the GP experiments build it (the robot description's
    coordinates and input: volts behind the Furuta's motor) and compared with the URDF's
    own model over :func:`~eic_drake.nominal.operating_samples` (max, median, upright).

    Parameters
    ----------
    robot : str
        Shipped robot name (its description lists ``nominal_models``).
    names : sequence of str
        Nominal model names, or ``("all",)`` for every model the description lists.
    samples : int
        Seeded positions of the operating region.
    seed : int
        Their seed.

    Returns
    -------
    dict
        Name -> :func:`~eic_drake.nominal.nominal_report`.

    Raises
    ------
    ConfigurationError
        A name the robot's description does not list, or a robot with no nominal models.
    """
    from .gp.data import nominal_for
    from .nominal import nominal_report
    from .robot_description import nominal_models_of, robot_description

    listed = list(nominal_models_of(robot))
    if not listed:
        raise ConfigurationError(f"robot '{robot}' lists no nominal models (nominal_models in its description)")
    wanted = listed if list(names) == ["all"] else list(names)
    unknown = [nm for nm in wanted if nm not in listed]
    if unknown:
        raise ConfigurationError(f"nominal model(s) {', '.join(unknown)} not written for robot '{robot}': "
                                 f"use {', '.join(listed)} or all")
    desc = robot_description(robot)
    coords = "absolute" if desc.coordinates == "absolute" else "joint"
    motor = desc.input.kind == "motor"
    limit = float(desc.input.limit) if desc.input.limit is not None else 10.0
    physical = nominal_for(robot, "physical", coords, motor, limit)
    return {nm: nominal_report(nominal_for(robot, nm, coords, motor, limit), physical, samples, seed)
            for nm in wanted}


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
