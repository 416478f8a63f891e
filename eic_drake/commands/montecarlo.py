"""Verb ``montecarlo``: N seeded variations of an experiment on parallel workers (docs/bounds.md, docs/drake-notes.md)."""

from __future__ import annotations

import sys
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
    p.add_argument("--timeout", type=float, default=30.0, metavar="SECONDS",
                   help="seconds to wait for the Dask scheduler to answer (default 30)")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted study in --out (its records.jsonl), same settings")
    p.add_argument("--force", action="store_true",
                   help="start over in a folder that holds an unfinished study")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_montecarlo)


def probe_scheduler(address: str, timeout: float) -> dict:
    """Ask ``address`` for its identity within ``timeout`` seconds; the reply of a Dask scheduler.

    ``distributed.Client(timeout=...)`` can wait for ever on an endpoint that accepts and
    says nothing (or something else); this bounded handshake fails first, in one line.

    Parameters
    ----------
    address : str
        ``tcp://127.0.0.1:PORT``.
    timeout : float
        Seconds for connect, handshake and reply together.
    """
    import asyncio

    from distributed.comm import connect

    import re

    if not re.match(r"^(tcp|tls|ws|wss)://[^/:\s]+:\d+/?$", str(address)):
        raise ConfigurationError(f"cannot connect to the Dask scheduler at '{address}': not an address such as "
                                 "tcp://127.0.0.1:8786")

    async def ask():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(ask(), timeout))
    except (asyncio.TimeoutError, TimeoutError):
        raise ConfigurationError(f"no Dask scheduler answered at '{address}' within {timeout:g} s "
                                 "(--timeout)") from None
    except OSError as exc:  # refused, reset, unreachable
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigurationError(f"cannot connect to the Dask scheduler at '{address}': {text}") from None
    except Exception as exc:  # garbage on the wire: Dask's deserialisation fails in its own ways
        raise ConfigurationError(f"'{address}' is not a Dask scheduler (its reply cannot be read as the "
                                 f"Dask protocol: {type(exc).__name__})") from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise ConfigurationError(f"'{address}' answered, but it is not a Dask scheduler")
    return reply


def _dask_executor(address, workers, timeout: float = 30.0):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigurationError("--executor dask needs the 'distributed' package "
                                 "(pip install 'dask[distributed]')") from None
    if address:
        import logging

        # Dask logs its reconnection attempts as tracebacks; the command's own line says it.
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        probe_scheduler(address, timeout)
        try:
            client = Client(address, timeout=f"{timeout}s")
        except (OSError, TimeoutError) as exc:
            raise ConfigurationError(f"cannot connect to the Dask scheduler at '{address}': {exc}") from None
        return client, None
    cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True)
    return Client(cluster), cluster


def _dask_health(client, timeout: float):
    """A ``health`` check for :func:`run_monte_carlo`: raise once the scheduler has been
    unreachable for ``timeout`` seconds (the client reconnecting meanwhile)."""
    import time

    lost = {"since": None}

    def check():
        if client.status == "running":
            lost["since"] = None
            return
        lost["since"] = lost["since"] or time.monotonic()
        if client.status in ("closed", "closing", "failed") or time.monotonic() - lost["since"] > timeout:
            raise ConfigurationError(f"the Dask scheduler went away (client {client.status}); "
                                     "the records so far are in records.jsonl (--resume continues)")
    return check


def _study_settings(args, box) -> dict:
    return {"experiment": args.name, "base_seed": int(args.seed or 0), "duration": args.duration,
            "overrides": overrides_of(args), "box": dict(box)}


def _prepare_folder(out: Path, args, settings: dict) -> list:
    """Create the folder; start a new study there (or resume one); return the records to keep."""
    import json

    from ..experiment import check_output_dir
    from ..io import clear_previous_run, read_lines, write_json
    from ..analysis.montecarlo import STUDY_FILES

    records_file = out / "records.jsonl"
    if args.resume:
        try:
            before = json.loads((out / "study.json").read_text())
        except (OSError, ValueError):
            raise ConfigurationError(f"--resume: no study to resume in '{out}' (study.json missing or "
                                     "unreadable)") from None
        differ = [k for k in settings if before.get(k) != json.loads(json.dumps(settings[k]))]
        if differ:
            raise ConfigurationError(f"--resume: the study in '{out}' has other settings ({', '.join(differ)}): "
                                     f"{', '.join(f'{k}={before.get(k)!r}' for k in differ)}")
        return read_lines(records_file)
    try:
        finished = json.loads((out / "montecarlo.json").read_text())["options"].get("status", "complete") == "complete"
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        finished = False
    if records_file.is_file() and not finished and not args.force:
        n = len(read_lines(records_file))
        raise ConfigurationError(f"'{out}' holds an unfinished study ({n} runs recorded): "
                                 "--resume continues it, --force starts over")
    check_output_dir(out)
    clear_previous_run(out, "montecarlo.json", STUDY_FILES)
    write_json(out / "study.json", settings)
    return []


def cmd_montecarlo(args):
    """``montecarlo``: validate, then run the study writing ``records.jsonl`` as runs complete.

    Exit 0 when the study completes, 130 when interrupted (the records so far and a
    ``montecarlo.json`` of them written; ``--resume`` continues).
    """
    from ..analysis.montecarlo import DEFAULT_BOX, plan_runs, run_monte_carlo, write_outputs
    from ..experiment import get_experiment

    get_experiment(args.name)
    if args.scheduler and args.executor != "dask":
        raise ConfigurationError("--scheduler needs --executor dask")
    if args.resume and args.force:
        raise ConfigurationError("--resume and --force exclude each other")
    out = Path(args.out) if args.out else Path("results") / f"{args.name}-montecarlo"
    box = dict(DEFAULT_BOX)
    if args.box_actuated is not None:
        box["actuated"] = args.box_actuated
    if args.box_unactuated is not None:
        box["unactuated"] = args.box_unactuated
    # Validate every run's scenario before any folder, worker or connection exists.
    plan_runs(args.name, args.runs, overrides=overrides_of(args), duration=args.duration,
              base_seed=args.seed or 0, box=box)
    client = cluster = None
    executor = health = None
    if args.executor == "dask":
        client, cluster = _dask_executor(args.scheduler, args.workers, args.timeout)
        executor = client.get_executor()
        health = _dask_health(client, args.timeout)
    try:
        done = _prepare_folder(out, args, _study_settings(args, box))
        result = run_monte_carlo(args.name, args.runs, executor=executor, workers=args.workers,
                                 overrides=overrides_of(args), duration=args.duration,
                                 base_seed=args.seed or 0, box=box, progress=not args.quiet,
                                 records_path=out / "records.jsonl", done=done, health=health)
    finally:
        if client is not None:
            client.close(timeout=args.timeout)
        if cluster is not None:
            cluster.close(timeout=args.timeout)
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
    orr = s.get("orbit_ratio") or {}
    if orr.get("count"):
        rows.append(("orbit bound radius / observed max: mean ± std [max]",
                     f"{orr['mean']:.3g} ± {orr['std']:.2g} [{orr['max']:.3g}]"))
    print(format_table(rows, ["", "value"]))
    erows = [(c, st.get("mean"), st.get("std"), st.get("median"), st.get("p95"), st.get("max"))
             for c, st in s["mean_abs_error"].items() if st.get("count")]
    if erows:
        print(format_table(erows, ["mean |e| over balanced runs", "mean", "std", "median", "p95", "max"]))
    for f in s["failures"][:10]:
        print(f"failed run {f['index']} (seed {f['seed']}): {f['error']}")
    print(f"wrote {paths[0]}, {out / 'records.jsonl'} and {paths[1]}")
    if result.options.get("status") == "interrupted":
        print(f"eic-drake: interrupted after {s['runs']}/{args.runs} runs (kept in {out}; --resume continues)",
              file=sys.stderr)
        return 130
    return 0
