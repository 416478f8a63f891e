"""Verb ``verify``: run an experiment, print Theorem 1's bound as the paper states it and the
certified bound of the sampled loop, each with its ratio to the observed error
(docs/bounds.md)."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigurationError
from .common import add_scenario_arguments, dump_json, format_table, overrides_of


def register(sub):
    p = sub.add_parser("verify", help="run an experiment and check Theorem 1's bound (gamma, r, V envelope)")
    add_scenario_arguments(p)
    p.add_argument("--fit", choices=("radius", "mean", "quantile"), default="radius",
                   help="fit of ||O|| <= d1 + d2||e||: envelope minimising r (default), envelope "
                        "minimising its mean, or quantile regression")
    p.add_argument("--quantile", type=float, default=0.99, help="level of --fit quantile")
    p.add_argument("--q", default=None, metavar="DIAG",
                   help="diagonal of Q (one value or 2N comma-separated values; default 1 = identity)")
    p.add_argument("--states", choices=("true", "estimated"), default="true",
                   help="plant states (default) or the estimator's")
    p.add_argument("--converged-after", type=float, default=None,
                   help="time (s) from which the ball is checked (default: the scenario's steady_window)")
    p.add_argument("--out", default=None, help="also write the run's files and plots to this folder")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_verify)


def q_matrix(text, size=None):
    """``Q`` from ``--q`` text (None: identity).

    Parameters
    ----------
    text : str or None
        One value or comma-separated diagonal entries.
    size : int, optional
        Size of the error state (2N); one value is repeated to it.
    """
    if text is None:
        return None
    try:
        values = [float(s) for s in str(text).split(",") if s.strip()]
    except ValueError:
        raise ConfigurationError(f"--q must be comma-separated numbers, got '{text}'") from None
    if not values:
        raise ConfigurationError("--q is empty")
    if len(values) == 1 and size is not None:
        values = values * size
    if size is not None and len(values) != size:
        raise ConfigurationError(f"--q needs 1 or {size} values (the error state has {size}), got {len(values)}")
    return np.diag(values)


def report_rows(s: dict):
    """Table rows of a ``lyapunov`` summary.

    Parameters
    ----------
    s : dict
        The ``lyapunov`` section of a run's metrics (:meth:`LyapunovReport.summary`).
    """
    def yes(flag):
        return "-" if flag is None else ("yes" if flag else "NO")

    rows = [
        ("fit of ‖O‖ ≤ d1 + d2‖e‖", f"{s['fit']} (covers {100 * s['fit_coverage']:.2f} % of {s['fit_samples']})"),
        ("d1", s["d1"]),
        ("d2", s["d2"]),
        ("λmin(Q)", s["Q_min_eigenvalue"]),
        ("λmax(P)", s["P_max_eigenvalue"]),
        ("λmax(Q_Σ) (max over run)", s["Q_sigma_max_eigenvalue"]),
        ("λmin(Q) − λmax(Q_Σ) − 2 d2 λmax(P)", s["denominator"]),
        ("denominator positive", yes(s["denominator_positive"])),
        ("γ (1/s)", s["gamma"]),
        ("r", s["r"]),
        ("V_r = λmax(P) r²", s["V_r"]),
        ("max ‖O‖ / median ‖O‖", f"{s['O_norm_max']:.4g} / {s['O_norm_median']:.4g}"),
        ("max ‖e‖ (whole run)", s["e_norm_max"]),
        (f"max ‖e‖ after {s['converged_after']:g} s", s["max_error_after_convergence"]),
        (f"fraction ‖e‖ ≤ r after {s['converged_after']:g} s", s["inside_fraction"]),
        ("‖e‖ ≤ r for all t after convergence", yes(s["held_after_convergence"])),
        ("V ≤ max(V(0)e^(−γt), V_r)", yes(s["envelope_holds"])
         + ("" if s["envelope_fraction"] is None else f" ({100 * s['envelope_fraction']:.2f} % of samples)")),
    ]
    if s.get("envelope_first_violation") is not None:
        rows.append(("first envelope violation (s)", s["envelope_first_violation"]))
    return rows


def bound_rows(b: dict):
    """Table rows of a ``bound`` summary (:func:`~eic_drake.analysis.bound.certified_bound`).

    Parameters
    ----------
    b : dict
        The ``bound`` section of a run's metrics.
    """
    rows = [("norm bounded", b["norm"]),
            ("spectral radius of the one-period map", b["spectral_radius"]),
            ("ℓ1 bound b per component (" + ", ".join(b["error_names"]) + ")",
             ", ".join(f"{x:.4g}" for x, _ in zip(b["b"], b["error_names"]))),
            ("max ‖e_nom‖ of the deterministic loop", b["deterministic_max"]),
            ("deterministic loop", b.get("deterministic_source", "simulated: the whole run length")),
            ("certified radius", b["radius"]),
            ("observed max ‖e_q‖ (steady)", b["observed_max"]),
            ("ratio radius / observed", b["ratio"]),
            ("samples with every |e_j| ≤ |e_nom,j| + b_j", b["contained_fraction"]),
            ("samples with ‖e_q‖ ≤ radius", b["inside_fraction"])]
    for name, w in b["channel_bounds"].items():
        rows.append((f"|{name}| ≤", w))
    me = b.get("model_error") or {}
    if me.get("available"):
        rows += [("model-error bound (nothing simulated): certified radius", me["radius"]),
                 ("model-error bound: ratio radius / observed", me["ratio"]),
                 ("model-error bound: max ‖e_lin‖ of the linear reference response", me["linear_max"]),
                 ("model-error bound: samples with ‖e_q‖ ≤ radius", me["inside_fraction"])]
    elif me:
        rows.append(("model-error bound", f"not available: {me.get('reason', '')}"))
    ob = b.get("orbit") or {}
    if ob.get("available"):
        rows += [("orbit bound (linearised along the periodic orbit): certified radius", ob["radius"]),
                 ("orbit bound: ratio radius / observed", ob["ratio"]),
                 ("orbit bound: reference period (s)", ob["orbit_period"]),
                 ("orbit bound: max ‖e_orb‖ of the orbit", ob["orbit_max"]),
                 ("orbit bound: monodromy spectral radius", ob["monodromy_spectral_radius"]),
                 ("orbit bound: samples with ‖e_q‖ ≤ radius", ob["inside_fraction"])]
    elif ob:
        rows.append(("orbit bound", f"not available: {ob.get('reason', '')}; {ob.get('method', '')}"
                     + ("" if ob.get("radius") is None else f" radius {ob['radius']:.4g}, ratio {ob['ratio']:.4g}")))
    return rows


def cmd_verify(args):
    from ..analysis.lyapunov import report_from_result, section
    from ..experiment import check_output_dir, make_scenario, run_experiment, save_result

    make_scenario(args.name, overrides_of(args), args.duration, args.seed)  # reliab: validate before any folder
    if args.out is not None:
        check_output_dir(args.out)
    if not (0 < args.quantile < 1):
        raise ConfigurationError(f"--quantile must be in (0, 1), got {args.quantile}")
    result = run_experiment(args.name, overrides_of(args), duration=args.duration, seed=args.seed)
    m = result.metrics
    options = {"fit": args.fit, "quantile": args.quantile, "states": args.states}
    if args.converged_after is not None:
        options["converged_after"] = args.converged_after
    if args.q is not None:
        N = len(result.arrays["coordinate_names"])
        options["Q"] = q_matrix(args.q, 2 * N)
    from ..errors import EicError

    try:
        summary = section(result, report_from_result(result, **options))
        m["lyapunov"] = summary
    except EicError as exc:
        summary = {"available": False, "reason": str(exc)}
    if args.out is not None:
        save_result(result, args.out)
    bound = m.get("bound") or {"available": False, "reason": "no bound section"}
    if summary.get("available") and summary.get("r") is not None and summary.get("max_error_after_convergence"):
        summary["ratio"] = float(summary["r"]) / float(summary["max_error_after_convergence"])
    if args.json:
        print(dump_json({"experiment": args.name, "status": m["status"], "diverged_at": m["diverged_at"],
                         "lyapunov": summary, "bound": bound}))
        return 0
    status = f"status {m['status']}" + (f" at {m['diverged_at']:.3f} s ({m['reason']})" if m["diverged_at"] else "")
    print(f"{args.name}: {status}")
    print("Certified ultimate bound of the sampled loop (docs/bounds.md#certified-bound):")
    if bound.get("available"):
        print(format_table(bound_rows(bound), ["quantity", "value"]))
        for a in bound["assumptions"]:
            print(f"  assumes: {a}")
    else:
        print(f"  no certified bound: {bound.get('reason')}")
    print(f"Theorem 1 as the paper states it (docs/bounds.md#theorem-1), on the logged run, "
          f"{'true' if args.states == 'true' else 'estimated'} states:")
    if not summary.get("available", False):
        print(f"no bound: {summary.get('reason')}")
        return 0
    rows = report_rows(summary)
    if summary.get("ratio") is not None:
        rows.append(("ratio r / observed max ‖e‖ after convergence", summary["ratio"]))
    print(format_table(rows, ["quantity", "value"]))
    if summary.get("note"):
        print(summary["note"])
    if not summary["denominator_positive"]:
        print(summary["reason"])
    if args.out is not None:
        print(f"wrote {args.out}/ (log.npz, metrics.json, lyapunov.png, error_phase.png, ...)")
    return 0
