"""Verb ``faults``: run the fault catalogue of one experiment and print its table."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigurationError
from .common import add_scenario_arguments, format_table, overrides_of


def register(sub):
    p = sub.add_parser("faults", help="run the fault catalogue of an experiment (table, faults.md, faults.json)")
    add_scenario_arguments(p)
    p.add_argument("--out", default=None, help="output folder (default results/NAME/faults)")
    p.add_argument("--only", default=None, metavar="FAULT[,FAULT...]",
                   help="run only these faults (names as in the table's first column)")
    p.add_argument("--impulses", default=None, metavar="X[,X...]",
                   help="impact sizes of the catalogue in N s (default 0.05,0.1,0.15,0.2)")
    p.add_argument("--threshold", action="store_true",
                   help="also bisect the impulse at which the controller stops recovering")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_faults)


def _floats(text: str, option: str) -> list:
    try:
        values = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ConfigurationError(f"{option} must be comma-separated numbers, got '{text}'") from None
    if not values or any(not (v > 0) for v in values):
        raise ConfigurationError(f"{option} needs positive numbers, got '{text}'")
    return values


def _command(args, base) -> str:
    """The command line that regenerates this table."""
    import shlex

    parts = ["eic-drake", "faults", args.name, "--duration", f"{base.duration:g}", "--seed", str(base.seed)]
    for pair in args.overrides:
        parts += ["--set", pair]
    if args.only:
        parts += ["--only", args.only]
    if args.impulses:
        parts += ["--impulses", args.impulses]
    if args.threshold:
        parts.append("--threshold")
    return " ".join(shlex.quote(p) for p in parts)


def cmd_faults(args):
    # Imported here: building the parser must not import Drake (fast `eic-drake --help`).
    from ..analysis.fault_report import table_rows, write_report
    from ..analysis.faults import CATALOGUE_IMPULSES, base_scenario, impact_threshold, run_faults, select_faults
    from ..experiment import check_output_dir

    impulses = _floats(args.impulses, "--impulses") if args.impulses else CATALOGUE_IMPULSES
    names = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    faults = select_faults(names, impulses)
    overrides = overrides_of(args)
    base = base_scenario(args.name, overrides, args.duration, args.seed)
    out = Path(args.out) if args.out else Path("results") / args.name / "faults"
    check_output_dir(out)

    def progress(o):
        if not args.quiet:
            when = f" at {o.diverged_at:.3f} s ({o.reason})" if o.diverged_at is not None else ""
            print(f"  {o.fault}: {o.status}{when}", file=sys.stderr, flush=True)

    outcomes = run_faults(args.name, faults, overrides=overrides, duration=args.duration, seed=args.seed,
                          out_dir=out, progress=progress)
    threshold = None
    if args.threshold:
        threshold = impact_threshold(args.name, overrides=overrides, duration=args.duration, seed=args.seed)
    write_report(args.name, base, outcomes, out, threshold, command=_command(args, base))
    headers, rows = table_rows(outcomes)
    print(f"{args.name}: fault catalogue, {base.duration:g} s runs, seed {base.seed}")
    print(format_table(rows, headers))
    if threshold is not None:
        print(f"impact threshold: {threshold.summary()}")
    print(f"wrote {out}/faults.md, {out}/faults.json and one log folder per fault")
    return 0
