"""Verb ``analyze``: local stability of the sampled closed loop."""

from __future__ import annotations


from .common import add_scenario_arguments, dump_json, format_table, overrides_of


def register(sub):
    p = sub.add_parser("analyze", help="eigenvalues of the linearised one-period map of the closed loop")
    add_scenario_arguments(p, duration=False)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--eps", type=float, default=1e-6, help="finite-difference step")
    p.set_defaults(func=cmd_analyze)


def cmd_analyze(args):
    from ..analysis.linearize import analyze_experiment

    report = analyze_experiment(args.name, overrides_of(args), seed=args.seed, eps=args.eps)
    if args.json:
        print(dump_json({k: v for k, v in report.items() if not k.startswith("_") and k != "A"}))
        return 0
    print(f"{args.name}: sampled closed loop linearised at the upright (period {report['period']:g} s, "
          f"{report['state_dimension']} states)")
    print(f"spectral radius {report['spectral_radius']:.6f}  ->  "
          f"{'locally stable' if report['stable'] else 'UNSTABLE'}; max continuous real part "
          f"{report['max_real_part']:+.4f} 1/s")
    rows = [(f"{abs(z):.6f}", f"{z.real:+.5f}{z.imag:+.5f}j", f"{s.real:+.4f}{s.imag:+.4f}j")
            for z, s in zip(report["_z"], report["_s"])][: args.__dict__.get("top", 12)]
    print(format_table(rows, ["|z|", "z", "s = log(z)/T"]))
    return 0
