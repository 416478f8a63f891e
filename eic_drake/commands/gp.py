"""Verbs ``train`` (a GP residual model) and ``reproduce`` (paper 000's Tables 1 and 2, the cart's GP rows)."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import dump_json, format_table


def register(sub):
    p = sub.add_parser("train", help="train a GP residual model on data from the simulated robot; print the "
                                     "held-out error per channel (GP vs nominal model)")
    p.add_argument("platform", metavar="PLATFORM", help="furuta or leg3")
    p.add_argument("--nominal", default=None, help="nominal model (furuta: n1, n2, n1-literal, n2-literal; "
                                                  "leg3: leg3, leg3-literal, leg3_riser; or physical)")
    p.add_argument("--points", type=int, default=500, help="training points drawn from the log (default 500)")
    p.add_argument("--seed", type=int, default=0, help="seed of the gap, the sensor noise and the draw")
    p.add_argument("--gap", default="hardware", help="reality-gap preset of the data run (default hardware)")
    p.add_argument("--inputs", default=None, help="GP input set of the literal formulation: q,v,a_a (default), "
                                                 "q,v,a or q,v")
    p.add_argument("--formulation", default="structured", help="structured (A(q) q̈ + b(q, q̇), default) or literal")
    p.add_argument("--data-duration", type=float, default=None, help="seconds per data run")
    p.add_argument("--out", required=True, help="model file (.npz)")
    p.add_argument("--json", action="store_true", help="machine-readable report")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("reproduce", help="run every row of paper 000's Table 1 or 2, or the cart's GP rows, "
                                         "on --seeds seeds (hardware gap): table.md, table.json, table.png")
    p.add_argument("table", choices=["table1", "table2", "ceic-gp"])
    p.add_argument("--duration", type=float, default=30.0, help="simulated seconds per row (default 30)")
    p.add_argument("--seed", type=int, default=0, help="first seed (seeds SEED .. SEED + SEEDS - 1)")
    p.add_argument("--seeds", type=int, default=5, help="seeds per row (gap, noise and training data; default 5)")
    p.add_argument("--workers", type=int, default=2, help="Monte Carlo worker processes (default 2)")
    p.add_argument("--rows", default=None, help="comma-separated 1-based rows to run (default all)")
    p.add_argument("--out", default=None, help="output folder (default results/TABLE)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_reproduce)


def cmd_train(args):
    from ..errors import ConfigurationError
    from ..gp.data import default_settings
    from ..gp.training import train

    out = Path(args.out)
    if out.suffix != ".npz":
        raise ConfigurationError(f"--out must name a .npz file, got '{out}'")
    if args.points < 5:
        raise ConfigurationError(f"--points must be at least 5, got {args.points}")
    settings = default_settings(args.platform, nominal=args.nominal, seed=args.seed, gap=args.gap,
                                inputs=args.inputs, duration=args.data_duration, formulation=args.formulation)
    from ..experiment import check_output_dir

    check_output_dir(out.parent)  # validated first; an unwritable folder fails before training
    result = train(settings, args.points, progress=not args.json)
    from ..interrupts import raise_if_pending

    raise_if_pending()  # a data run was interrupted: no model from partial data (docs/errors.md#interrupts)
    path = result.model.save(out)
    r = result.report
    if args.json:
        print(dump_json(dict(r, file=str(path))))
        return 0
    print(f"GP residual ({args.formulation}) for {r['platform']} / nominal {r['nominal']}: {r['points']} points "
          f"(seed {r['seed']}), inputs {r['inputs']}, held-out {r['held_out_points']} points, residual in {r['unit']}")
    rows = [(ch, f"{gp:.4g}", f"{nom:.4g}", f"{ratio:.3f}") for ch, gp, nom, ratio in result.table_rows()]
    print(format_table(rows, ["channel", "GP RMSE", "nominal RMSE", "GP / nominal"]))
    print(f"fit {r['fit_seconds']:.2f} s, data run {r['data_wall_s']:.1f} s wall, total {r['total_s']:.1f} s")
    print(f"wrote {path}")
    return 0


def cmd_reproduce(args):
    from ..gp.tables import reproduce

    out = Path(args.out) if args.out else Path("results") / args.table
    record = reproduce(args.table, out, duration=args.duration, seed=args.seed, progress=not args.quiet,
                       seeds=args.seeds, workers=args.workers,
                       rows=[int(r) for r in args.rows.split(",")] if args.rows else None)
    sys.stdout.write(record["markdown"])
    print("wrote " + ", ".join(record["files"]))
    return 0
