"""Verb ``montecarlo``: N seeded variations of an experiment on parallel workers (SPEC.md 6, 9)."""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigurationError
from .common import add_scenario_arguments, format_table, overrides_of


def register(sub):
    p = sub.add_parser("montecarlo", help="seeded Monte Carlo of an experiment: balanced fraction, mean |e|, "
                                          "empirical eta (parallel workers or a Dask cluster)")
    add_scenario_arguments(p)
    p.add_argument("--runs", type=int, required=True, help="number of runs N")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    p.add_argument("--out", default=None, help="output folder (default results/NAME-montecarlo)")
    p.add_argument("--executor", choices=("process", "dask"), default="process",
                   help="process pool (default) or a Dask cluster")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address (tcp://host:8786); without it a local Dask cluster "
                        "with --workers processes is started")
    p.add_argument("--box-actuated", type=float, default=None,
                   help="half-width of the initial-state box of actuated joints (default 0.05)")
    p.add_argument("--box-unactuated", type=float, default=None,
                   help="half-width of the initial-state box of unactuated joints (default 0.05)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_montecarlo)


def _dask_executor(address, workers):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigurationError("--executor dask needs the 'distributed' package "
                                 "(pip install 'dask[distributed]')") from None
    if address:
        try:
            client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConfigurationError(f"cannot connect to the Dask scheduler at '{address}': {exc}") from None
        return client, None
    cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True)
    return Client(cluster), cluster


def cmd_montecarlo(args):
    from ..analysis.montecarlo import DEFAULT_BOX, run_monte_carlo, write_outputs
    from ..experiment import check_output_dir, get_experiment

    get_experiment(args.name)
    if args.runs < 1:
        raise ConfigurationError(f"--runs must be >= 1, got {args.runs}")
    if args.workers is not None and args.workers < 1:
        raise ConfigurationError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler and args.executor != "dask":
        raise ConfigurationError("--scheduler needs --executor dask")
    out = Path(args.out) if args.out else Path("results") / f"{args.name}-montecarlo"
    check_output_dir(out)
    box = dict(DEFAULT_BOX)
    if args.box_actuated is not None:
        box["actuated"] = args.box_actuated
    if args.box_unactuated is not None:
        box["unactuated"] = args.box_unactuated
    client = cluster = None
    executor = None
    if args.executor == "dask":
        client, cluster = _dask_executor(args.scheduler, args.workers)
        executor = client.get_executor()
    try:
        result = run_monte_carlo(args.name, args.runs, executor=executor, workers=args.workers,
                                 overrides=overrides_of(args), duration=args.duration,
                                 base_seed=args.seed or 0, box=box, progress=not args.quiet)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    result.options["executor"] = args.executor + (f" ({args.scheduler})" if args.scheduler else "")
    paths = write_outputs(result, out)
    s = result.summary
    print(f"{args.name}: {s['runs']} runs (seeds {args.seed or 0}..{(args.seed or 0) + s['runs'] - 1}), "
          f"box ±{box['actuated']:g} actuated / ±{box['unactuated']:g} unactuated, "
          f"{result.options['wall_s']:.1f} s on {result.options['executor']}")

    def frac(p, ci):
        return "-" if p is None else f"{p:.3f}  [{ci[0]:.3f}, {ci[1]:.3f}]"

    rows = [("completed / failed", f"{s['completed']} / {s['failed']}"),
            ("balanced fraction  [95 % Wilson]", frac(s["balanced_fraction"], s["balanced_interval"])),
            ("η: ‖e‖ ≤ r after convergence  [95 % Wilson]", frac(s["eta"], s["eta_interval"])),
            ("η certified: ‖e_q‖ ≤ certified radius  [95 % Wilson]",
             frac(s.get("eta_certified"), s.get("eta_certified_interval", [0, 0]))),
            ("balanced runs without a bound (denominator ≤ 0)", str(s["runs_without_bound"]))]
    if s["radius"].get("count"):
        rows.append(("Theorem 1 radius r: median [p05, p95]",
                     f"{s['radius']['median']:.4g} [{s['radius']['p05']:.4g}, {s['radius']['p95']:.4g}]"))
    cr = s.get("certified_ratio") or {}
    if cr.get("count"):
        rows.append(("certified radius / observed max: mean ± std [max]",
                     f"{cr['mean']:.3g} ± {cr['std']:.2g} [{cr['max']:.3g}]"))
    print(format_table(rows, ["", "value"]))
    erows = [(c, st.get("mean"), st.get("std"), st.get("median"), st.get("p95"), st.get("max"))
             for c, st in s["mean_abs_error"].items() if st.get("count")]
    if erows:
        print(format_table(erows, ["mean |e| over balanced runs", "mean", "std", "median", "p95", "max"]))
    for f in s["failures"][:10]:
        print(f"failed run {f['index']} (seed {f['seed']}): {f['error']}")
    print(f"wrote {paths[0]} and {paths[1]}")
    return 0
