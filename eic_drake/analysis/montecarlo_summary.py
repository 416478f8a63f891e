"""Summary of a Monte Carlo study's records (docs/bounds.md).

:func:`summarize` gives the balanced fraction, the distribution of mean ``|e|`` per
coordinate over the balanced runs, the empirical η (:func:`held`: ``‖e‖ ≤ r`` at every
sample after convergence, with each run's own Theorem 1 radius) and the η of the certified
bound (docs/bounds.md#certified-bound), with 95 % Wilson intervals (:func:`wilson_interval`).
Failed runs are left out of the fractions. Re-exported from
:mod:`eic_drake.analysis.montecarlo`.
"""

from __future__ import annotations

import math

import numpy as np


def held(record: dict) -> bool:
    """Whether ``‖e‖ ≤ r`` held at every sample after convergence in a completed run.

    Parameters
    ----------
    record : dict
        A run's record (:func:`run_one`).
    """
    lyap = record.get("lyapunov") or {}
    return bool(record.get("balanced")) and lyap.get("held_after_convergence") is True


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple:
    """95 % (default ``z``) Wilson score interval of a binomial proportion; ``(nan, nan)`` for 0 trials.

    Parameters
    ----------
    successes : int
        Successes k.
    trials : int
        Trials n.
    z : float
        Normal quantile of the confidence level.
    """
    if trials <= 0:
        return (float("nan"), float("nan"))
    p = successes / trials
    denom = 1.0 + z * z / trials
    center = (p + z * z / (2 * trials)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials))
    return (max(0.0, center - half), min(1.0, center + half))


def _stats(values) -> dict:
    a = np.asarray([v for v in values if v is not None and np.isfinite(v)], float)
    if a.size == 0:
        return {"count": 0}
    return {"count": int(a.size), "mean": float(a.mean()), "std": float(a.std()), "median": float(np.median(a)),
            "p05": float(np.percentile(a, 5)), "p95": float(np.percentile(a, 95)),
            "min": float(a.min()), "max": float(a.max())}


def summarize(records: list) -> dict:
    """Balanced fraction, mean-|e| distributions and η (with Wilson intervals) of records.

    Parameters
    ----------
    records : list of dict
        Records of :func:`run_one`.
    """
    done = [r for r in records if r["status"] != "failed"]
    failed = [r for r in records if r["status"] == "failed"]
    balanced = [r for r in done if r["balanced"]]
    k_held = sum(held(r) for r in done)
    k_cert = sum(1 for r in done if r.get("balanced") and (r.get("bound") or {}).get("inside_fraction") == 1.0)
    any_cert = any((r.get("bound") or {}).get("available") for r in done)
    coords = []
    for r in balanced:
        for c in r["errors"]:
            if c not in coords:
                coords.append(c)
    radii = [r["lyapunov"].get("r") for r in balanced if r.get("lyapunov")]
    no_bound = sum(1 for r in balanced if (r.get("lyapunov") or {}).get("denominator_positive") is False)
    unavailable = sum(1 for r in balanced if (r.get("lyapunov") or {}).get("available") is False)
    out = {
        "runs": len(records),
        "completed": len(done),
        "failed": len(failed),
        "balanced": len(balanced),
        "balanced_fraction": len(balanced) / len(done) if done else None,
        "balanced_interval": list(wilson_interval(len(balanced), len(done))),
        "eta": k_held / len(done) if done else None,
        "eta_interval": list(wilson_interval(k_held, len(done))),
        "eta_successes": int(k_held),
        "runs_without_bound": int(no_bound),
        # η of the certified bound of the sampled loop (docs/bounds.md#certified-bound): runs whose
        # every steady sample has ||e_q|| <= the run's certified radius.
        "eta_certified": k_cert / len(done) if done and any_cert else None,
        "eta_certified_interval": list(wilson_interval(k_cert, len(done))),
        "certified_ratio": _stats([(r.get("bound") or {}).get("ratio") for r in balanced]),
        "certified_radius": _stats([(r.get("bound") or {}).get("radius") for r in balanced]),
        # The bound linearised along the periodic orbit (docs/bounds.md#orbit-bound), or its fallback.
        "orbit_ratio": _stats([(r.get("bound") or {}).get("ratio_orbit") for r in balanced]),
        "runs_bound_unavailable": int(unavailable),
        "mean_abs_error": {c: _stats([r["errors"].get(c) for r in balanced]) for c in coords},
        "error_norm": _stats([r["error_norm"] for r in balanced]),
        "radius": _stats(radii),
        "gamma": _stats([r["lyapunov"].get("gamma") for r in balanced if r.get("lyapunov")]),
        "diverged_at": _stats([r["diverged_at"] for r in done if r["diverged_at"] is not None]),
        "failures": [{"index": r["index"], "seed": r["seed"], "error": r["error"]} for r in failed],
    }
    return out
