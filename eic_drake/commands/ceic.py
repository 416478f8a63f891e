"""Verb ``tune``: gains minimising the sampled closed loop's spectral radius (issue 5)."""

from __future__ import annotations

import sys

from ..errors import ConfigurationError
from .common import add_scenario_arguments, dump_json, format_table, overrides_of


def register(sub):
    p = sub.add_parser("tune", help="tune gains: minimise the spectral radius of the linearised sampled loop")
    add_scenario_arguments(p, duration=False)
    p.add_argument("--keys", default=None,
                   help="comma-separated scenario keys to tune (default: a0..a3,b0..b3 for CEIC, else gains.*)")
    p.add_argument("--bounds", default=None,
                   help="comma-separated LOW:HIGH per key (default: generic experiments: scaled by the robot's falling rate, docs/robots.md#auto-gains; others: default value / spread .. x spread)")
    p.add_argument("--spread", type=float, default=20.0, help="default bound factor around each value")
    p.add_argument("--maxiter", type=int, default=20, help="differential-evolution generations")
    p.add_argument("--popsize", type=int, default=6, help="differential-evolution population factor")
    p.add_argument("--tune-seed", type=int, default=0, help="seed of the search")
    p.add_argument("--eps", type=float, default=1e-6, help="finite-difference step of the linearisation")
    p.add_argument("--seeds", default=None,
                   help="comma-separated reality-gap seeds: minimise the worst spectral radius over these draws")
    p.add_argument("--exact", action="store_true", help="also include the plant without parameter errors (gap none)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_tune)


def _bounds(text, keys):
    if text is None:
        return None
    parts = [s for s in text.split(",") if s.strip()]
    if len(parts) != len(keys):
        raise ConfigurationError(f"--bounds needs one LOW:HIGH per key ({len(keys)}), got {len(parts)}")
    out = []
    for part in parts:
        try:
            lo, hi = (float(x) for x in part.split(":"))
        except ValueError:
            raise ConfigurationError(f"--bounds entry '{part}' is not LOW:HIGH") from None
        out.append((lo, hi))
    return out


def _seeds(text):
    if not text:
        return None
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ConfigurationError(f"--seeds must be comma-separated integers, got '{text}'") from None


def cmd_tune(args):
    from ..analysis.tune import default_keys, tune
    from ..experiment import make_scenario

    overrides = overrides_of(args)
    if args.seed is not None:
        overrides["seed"] = args.seed
    keys = [k.strip() for k in args.keys.split(",") if k.strip()] if args.keys else \
        default_keys(make_scenario(args.name, overrides))
    progress = None if (args.quiet or args.json) else \
        (lambda g, rho: print(f"  generation {g}: best spectral radius {rho:.6f}", file=sys.stderr, flush=True))
    result = tune(args.name, keys, _bounds(args.bounds, keys), overrides, seed=args.tune_seed,
                  maxiter=args.maxiter, popsize=args.popsize, spread=args.spread, eps=args.eps, progress=progress,
                  seeds=_seeds(args.seeds), exact=args.exact)
    if args.json:
        report = {k: v for k, v in result.report.items() if not k.startswith("_") and k != "A"}
        print(dump_json({"experiment": result.experiment, "values": result.values, "bounds": result.bounds,
                         "spectral_radius": result.spectral_radius, "max_real_part": result.max_real_part,
                         "initial_spectral_radius": result.initial_spectral_radius,
                         "evaluations": result.evaluations, "wall_s": result.wall_s,
                         "overrides": result.overrides(), "report": report}))
        return 0
    print(f"{args.name}: spectral radius {result.initial_spectral_radius:.6f} (defaults) -> "
          f"{result.spectral_radius:.6f} ({'stable' if result.spectral_radius < 1 else 'UNSTABLE'}; "
          f"max continuous real part {result.max_real_part:+.4f} 1/s), {result.evaluations} linearisations, "
          f"{result.wall_s:.0f} s")
    rows = [(k, f"{v:.6g}", f"{lo:.4g} .. {hi:.4g}") for (k, v), (lo, hi) in zip(result.values.items(), result.bounds)]
    print(format_table(rows, ["key", "value", "bounds"]))
    print("reproduce: " + " ".join(f"--set {s}" for s in result.overrides()))
    return 0
