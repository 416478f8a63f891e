"""Verb ``analyze``: local stability of the sampled closed loop."""

from __future__ import annotations


from .common import add_scenario_arguments, dump_json, format_table, overrides_of


def register(sub):
    p = sub.add_parser("analyze", help="eigenvalues of the linearised one-period map of the closed loop")
    add_scenario_arguments(p, duration=False)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--eps", type=float, default=1e-6, help="finite-difference step")
    p.add_argument("--drake", action="store_true",
                   help="also linearise with Drake's Linearize on the whole loop (AutoDiffXd) and compare")
    p.add_argument("--learned-coulomb", action="store_true",
                   help="keep a learned model's smooth Coulomb feature (off by default, as the plant's Coulomb "
                        "friction: docs/gp.md#analysis)")
    p.set_defaults(func=cmd_analyze)


def cmd_analyze(args):
    from ..analysis.linearize import analyze_experiment

    report = analyze_experiment(args.name, overrides_of(args), seed=args.seed, eps=args.eps,
                                learned_coulomb=args.learned_coulomb)
    if getattr(args, "drake", False):
        from ..analysis.drake_linearize import compare_experiment
        cmp = compare_experiment(args.name, overrides_of(args), seed=args.seed, eps=args.eps)
        report["drake_linearize"] = {"spectral_radius": cmp["drake"]["spectral_radius"],
                                     "spectral_radius_analyze": cmp["analyze"]["spectral_radius"],
                                     "eigenvalue_error": cmp["eigenvalue_error"],
                                     "matrix_error": cmp["matrix_error"]}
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
    if report.get("learned_coulomb_removed"):
        print("noise, quantisation and Coulomb friction off; the learned model's smooth Coulomb feature off as well "
              "(--learned-coulomb keeps it: docs/gp.md#analysis)")
    if "drake_linearize" in report:
        d = report["drake_linearize"]
        print(f"Drake Linearize (AutoDiffXd, whole loop): spectral radius {d['spectral_radius']:.9f} "
              f"(refined fixed point, finite differences {d['spectral_radius_analyze']:.9f}); "
              f"largest relative eigenvalue difference {d['eigenvalue_error']:.2e}, matrix {d['matrix_error']:.2e}")
    return 0
