"""Verb ``roa``: region-of-attraction certificate of the continuous-time Furuta EIC loop, or (``--sampled``)
of the sampled loop of any experiment (docs/bounds.md)."""

from __future__ import annotations

import sys
import time

import numpy as np

from ..errors import ConfigurationError
from .common import dump_json, format_table, overrides_of


def register(sub):
    p = sub.add_parser(
        "roa", help="sums-of-squares region-of-attraction certificate of the continuous-time EIC loop, "
                    "checked by simulating the sampled loop from its boundary")
    p.add_argument("name", metavar="NAME", nargs="?", default="furuta-eic",
                   help="experiment (default furuta-eic; one actuated and one unactuated joint, EIC)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (gains.kp1=..., input_limit=..., rate=...)")
    p.add_argument("--degree", type=int, default=3, help="Taylor degree of the polynomial loop (default 3)")
    p.add_argument("--solver", default="clarabel", choices=["clarabel", "csdp", "scs"], help="SDP solver")
    p.add_argument("--iterations", type=int, default=10, help="V-steps of the alternation (default 10)")
    p.add_argument("--multiplier-degree", type=int, default=2, choices=[2, 4], help="degree of the multiplier")
    p.add_argument("--tolerance", type=float, default=0.02,
                   help="relative acceleration error that bounds the validity box (default 0.02)")
    p.add_argument("--no-box", action="store_true", help="do not keep the set inside the validity box")
    p.add_argument("--no-input-limit", action="store_true", help="do not require |u| <= input limit on the set")
    p.add_argument("--samples", type=int, default=16, help="boundary states simulated per rate (default 16)")
    p.add_argument("--rates", default=None,
                   help="comma-separated control rates of the simulated check (default: the scenario's "
                        "rate and 5x it)")
    p.add_argument("--rays", type=int, default=4, help="rays of the empirical-basin search (default 4)")
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled states (default 0)")
    p.add_argument("--drake-check", action="store_true",
                   help="also run Drake's RegionOfAttraction on the final candidate (1-2 min)")
    p.add_argument("--sampled", action="store_true",
                   help="region of attraction of the sampled loop instead (its one-period map, any experiment; "
                        "docs/bounds.md#sampled-roa)")
    p.add_argument("--out", default=None, help="write the full report as JSON to this file")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_roa)


def _rates(text):
    if text is None:
        return None
    try:
        rates = [float(r) for r in str(text).split(",") if r.strip()]
    except ValueError:
        raise ConfigurationError(f"--rates needs comma-separated numbers, got '{text}'") from None
    if not rates or any(not (np.isfinite(r) and r > 0) for r in rates):
        raise ConfigurationError(f"--rates must be positive numbers, got '{text}'")
    return rates


def cmd_roa(args):
    from ..analysis.roa import analyze_roa

    start = time.perf_counter()
    progress = None if (args.quiet or args.json) else \
        (lambda msg: print(f"  [{time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True))
    if args.tolerance is not None and not (np.isfinite(args.tolerance) and args.tolerance > 0):
        raise ConfigurationError(f"--tolerance must be positive, got {args.tolerance}")
    if args.out:  # fail before the analysis, not after it
        try:
            with open(args.out, "a"):
                pass
        except OSError as exc:
            raise ConfigurationError(f"cannot write '{args.out}': {exc.strerror or exc}") from None
    if args.sampled:
        from ..analysis.roa.sampled import sampled_roa

        report = sampled_roa(args.name, overrides_of(args), samples=max(args.samples, 10) * 6,
                             check_duration=args.duration, rng_seed=args.seed)
    else:
        report = analyze_roa(
            args.name, overrides_of(args), degree=args.degree, solver=args.solver, iterations=args.iterations,
            multiplier_degree=args.multiplier_degree, input_limit=not args.no_input_limit,
            tolerance=None if args.no_box else args.tolerance, samples=args.samples, rates=_rates(args.rates),
            rays=args.rays, duration=args.duration, seed=args.seed, drake_check=args.drake_check,
            progress=progress)
    if args.out:
        try:
            with open(args.out, "w") as f:
                f.write(dump_json(report))
        except OSError as exc:
            raise ConfigurationError(f"cannot write '{args.out}': {exc.strerror or exc}") from None
    if args.json:
        print(dump_json(report))
        return 0
    print(format_sampled(report) if args.sampled else format_report(report))
    return 0


def format_sampled(report: dict) -> str:
    """The human-readable ``eic-drake roa --sampled`` output.

    Parameters
    ----------
    report : dict
        :func:`~eic_drake.analysis.roa.sampled.sampled_roa`'s result.
    """
    lines = [f"{report['experiment']}: region of attraction of the sampled loop (one-period map, "
             f"{report['state_dimension']} states, spectral radius {report['spectral_radius']:.5f})",
             f"method: {report['method']}",
             f"level rho = {report['rho']:.6g} (first failing level found {report['failing_level']:.6g}); "
             f"{report['samples_checked']} samples at the final level: violating mass < "
             f"{report['violation_mass_bound']:.2%} at 99.9 % confidence"]
    rows = []
    for axis, r in report["axis_radius"].items():
        ok = [c for c in report["axis_check"] if c["axis"] == axis]
        rows.append((axis, f"±{r:.4g}", ", ".join(f"{c['status']}{'' if c['converged'] else ' (not converged)'}"
                                                   for c in ok)))
    lines.append(format_table(rows, ["axis (plant coordinates)", "radius to the boundary", "simulated from ±r"]))
    return "\n".join(lines)


def _fmt_vec(values, names, units):
    return ", ".join(f"{nm} ±{v:.3g} {u}" for v, nm, u in zip(values, names, units))


def format_report(report: dict) -> str:
    """The human-readable ``eic-drake roa`` output.

    Parameters
    ----------
    report : dict
        :func:`~eic_drake.analysis.roa.analyze_roa`'s result.
    """
    names = report["state_names"]
    units = ["rad", "rad", "rad/s", "rad/s"]
    cert = report["certificate"]
    poly = report["polynomial"]
    lines = [f"{report['experiment']}: region of attraction of the continuous-time EIC loop at the upright "
             f"(exact model, zero reference, no BEM feed-forward)"]
    eig = ", ".join(f"{re:+.3f}{im:+.3f}j" for re, im in poly["eigenvalues"])
    lines.append(f"polynomial loop: Taylor degree {poly['degree']} (built in {poly['seconds']:.2f} s); "
                 f"eigenvalues of A: {eig}")
    bounds = cert["bounds"]
    if any(b is not None for b in bounds):
        box = ", ".join(f"|{nm}| <= {b:.3g}" for nm, b in zip(names, bounds) if b is not None)
        lines.append(f"validity box (acceleration error <= {report['tolerance']:.0%} along each axis): {box}")
    else:
        lines.append("validity box: none")
    lim = cert["input_limit"]
    lines.append(f"certificate: V(x) = x' P x <= rho,  rho = {cert['rho']:.6g}   "
                 f"(solver {cert['solver']}, multiplier degree {cert['multiplier_degree']}, "
                 f"{len(cert['history']) - 1} V-steps, {cert['seconds']:.1f} s; limited by {cert['limited_by']})")
    P = np.array(cert["P"])
    lines.append(f"x = ({', '.join(names)})")
    for k, row in enumerate(P):
        lines.append(("  P = [" if k == 0 else "      [") + "  ".join(f"{v:+11.5g}" for v in row) + " ]")

    def level(v):
        return "inf" if v is None else f"{v:.4g}"
    lines.append(f"levels allowed: Lyapunov (L) {level(cert['rho_lyapunov'])}, input |u| <= "
                 f"{'-' if lim is None else f'{lim:g} V'} (U) {level(cert['rho_input'])}, "
                 f"box {level(cert['rho_box'])}")
    lines.append("extent of the set: " + _fmt_vec(cert["extents"], names, units))
    ap = report["a_posteriori"]
    lines.append(f"a posteriori ({ap['samples']} sampled states in the set): max V̇/V = {ap['max_vdot_ratio']:+.4g}, "
                 f"max |u| = {ap['max_abs_u']:.3g} V, sampled Lyapunov-level bound "
                 f"{level(ap['sampled_lyapunov_bound'])}; rho is {ap['fraction_of_sampled_limit']:.0%} of "
                 f"min(sampled bound, box level) -> {'OK' if ap['ok'] else 'FAILED'}")
    ax = report["approximation"]
    lines.append(f"approximation vs the true continuous loop ({ax['samples']} states in the set, half on the "
                 f"boundary): acceleration error median {ax['relative_error']['median']:.2%}, max "
                 f"{ax['relative_error']['max']:.2%}; |u| error <= {ax['input_error_V']:.3g} V; BEM error <= "
                 f"{ax['bem_error_rad'] * 1e3:.3g} mrad; |ΔV̇|/|V̇_poly| <= {ax['margin_ratio']:.3g}; "
                 f"true V̇ < 0 at all: {'yes' if ax['true_vdot_negative'] else 'NO'}")
    rows = [(f"{b['rate']:g} Hz", f"{b['converged']}/{b['count']}", f"{b['max_abs_u']:.3g}", b["saturated_runs"],
             f"{b['max_final_norm']:.2e}", f"{b['wall_s']:.1f}") for b in report["boundary"]]
    lines.append("boundary check (actual sampled loop, Drake Simulator, gap none):")
    lines.append(format_table(rows, ["rate", "converged", "max |u| V", "saturated", "max |x(T)|", "wall s"]))
    for b in report["boundary"]:
        for f in b["failures"]:
            lines.append(f"  did not converge at {b['rate']:g} Hz from {np.round(f['state'], 4).tolist()}: "
                         f"{f['status']} {f['reason']}")
    if report.get("rays"):
        rows = []
        for r in report["rays"]:
            rows.append((r["label"], "[" + ", ".join(f"{v:+.3g}" for v in r["boundary"]) + "]",
                         f"{r['scale']:.3g}" + ("+" if r.get("bracket", [0, 0])[1] is None else ""),
                         f"{r['polynomial_scale']:.3g}"))
        lines.append(f"empirical basin along rays ({report['rays'][0]['rate']:g} Hz; scale = largest multiple of "
                     "the boundary point that still converges):")
        lines.append(format_table(rows, ["ray", "boundary point", "actual loop", "polynomial"]))
    if "drake" in report:
        d = report["drake"]
        lines.append(f"Drake RegionOfAttraction on the final candidate ({d['solver']}): rho = {d['rho']:.6g} "
                     f"({d['seconds']:.1f} s)")
    return "\n".join(lines)
