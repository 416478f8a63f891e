"""A run's record: the ``log.npz`` arrays and the ``metrics.json`` content.

:func:`log_arrays` turns a :class:`~eic_drake.simulation.RunLog` into the arrays of the
public ``log.npz`` contract (see :mod:`eic_drake.experiment`); :func:`compute_metrics`
builds the metrics of a run from them (errors, effort, balance verdict, docs/robots.md#status)
before the metrics hooks run. Both are re-exported from :mod:`eic_drake.experiment`.
"""

from __future__ import annotations

import numpy as np

from .closed_loop import ClosedLoop
from .metrics import balance_metrics, effort, error_stats, steady_mask
from .run_inputs import reference_terms
from .scenario import Scenario, to_dict
from .simulation import RunLog


def log_arrays(loop: ClosedLoop, log: RunLog) -> dict:
    """The ``log.npz`` arrays of a run.

    Parameters
    ----------
    loop : ClosedLoop
        The loop that was simulated (partition, controller coordinates).
    log : RunLog
        Its log.
    """
    part = loop.partition
    N, n = len(part.joint_names), part.n
    m = N - n
    ctrl = loop.controller  # a ControllerContract (eic_drake.controllers.base)
    coords = ctrl.model.coordinates
    T = coords.T
    names = list(coords.names)
    layout = ctrl.diagnostics_layout
    diag_names = list(layout.names)
    q = log.state[:, :N]
    v = log.state[:, N:]
    q_bem_cols = layout.columns("q_bem")
    null_cols = layout.columns("null")
    arrays = {
        "t": log.t,
        "q": q,
        "v": v,
        "u": log.u,
        "q_ref": log.reference[:, :n],
        "v_ref": log.reference[:, n:2 * n],
        "q_bem": log.diagnostics[:, q_bem_cols] if q_bem_cols else np.full((len(log.t), m), np.nan),
        "joint_names": np.array(part.joint_names),
        "actuated": np.array(part.actuated),
        "q_ctrl": q @ T.T,
        "coordinate_names": np.array(names),
        "q_est": log.estimate[:, :N],
        "v_est": log.estimate[:, N:],
        "null_space": log.diagnostics[:, null_cols] if null_cols else np.zeros((len(log.t), 0)),
        "diagnostics": log.diagnostics,
        "diagnostics_names": np.array(diag_names),
    }
    from .metrics import joint_units

    units = joint_units(loop.plant, part.joint_names)
    arrays["joint_units"] = np.array(units)
    arrays["coordinate_units"] = np.array([units[part.joint_names.index(nm)] if nm in part.joint_names
                                           else "rad" for nm in names])
    for key, value in log.extra.items():
        arrays[key] = value
    return arrays


def impact_windows(t, mask, e_q, names, impact) -> dict:
    """Errors before and after a push: ``errors_before_impact``, ``errors_after_impact``.

    The steady window split at the impact's time ``t_i``: ``[steady_window, t_i)`` and
    ``[t_i, end]``, each ``{coordinate: {mean, std}, ..., "norm": {mean, std}}`` in the
    ``errors`` convention (docs/gp.md#push-window). Empty (``{}``) without an impact inside
    the steady window, or when a window has no sample.

    Parameters
    ----------
    t : (T,) ndarray
        Sample times (s).
    mask : (T,) ndarray of bool
        The steady window.
    e_q : (T, N) ndarray
        Errors (actuated to the reference, unactuated to the BEM).
    names : list of str
        Controller coordinate names (actuated, then unactuated).
    impact : Impact or None
        The run's push.
    """
    if impact is None or not len(t):
        return {}
    t_i = float(impact.time)
    out = {}
    for key, window in (("errors_before_impact", mask & (t < t_i)), ("errors_after_impact", mask & (t >= t_i))):
        if not window.any():
            continue
        stats = {names[i]: error_stats(e_q[window, i]) for i in range(e_q.shape[1])}
        stats["norm"] = error_stats(np.linalg.norm(e_q[window], axis=1))
        out[key] = stats
    return out


def compute_metrics(name: str, scenario: Scenario, setup, log: RunLog, arrays: dict) -> dict:
    """The ``metrics.json`` content of a run.

    Parameters
    ----------
    name : str
        Experiment name.
    scenario : Scenario
        Its ``steady_window`` sets the averaging window.
    setup : Setup
        For the input unit and limit.
    log : RunLog
        Status, divergence time, wall time.
    arrays : dict
        The run's :func:`log_arrays`.
    """
    t = arrays["t"]
    n = int(np.sum(arrays["actuated"]))
    names = [str(x) for x in arrays["coordinate_names"]]
    mask = steady_mask(t, scenario.steady_window)
    errors = {}
    for i in range(n):
        errors[names[i]] = error_stats((arrays["q_ctrl"][:, i] - arrays["q_ref"][:, i])[mask])
    for j in range(arrays["q_bem"].shape[1]):
        errors[names[n + j]] = error_stats((arrays["q_ctrl"][:, n + j] - arrays["q_bem"][:, j])[mask])
    e_q = np.hstack([arrays["q_ctrl"][:, :n] - arrays["q_ref"], arrays["q_ctrl"][:, n:] - arrays["q_bem"]])
    diag_names = [str(x) for x in arrays["diagnostics_names"]]
    diag = arrays["diagnostics"]

    def diag_col(key):
        return diag[:, diag_names.index(key)] if key in diag_names else None

    metrics = {
        "experiment": name,
        "status": log.status,  # replaced below by the balance verdict (docs/robots.md#status)
        "diverged_at": log.diverged_at,
        "reason": log.reason,
        "errors": errors,
        "error_norm": error_stats(np.linalg.norm(e_q[mask], axis=1)),
        "steady_window": float(scenario.steady_window),
        "effort": effort(t, arrays["u"]),
        "wall_s": float(log.wall_s),
        "realtime_factor": float((t[-1] if len(t) else 0.0) / max(log.wall_s, 1e-9)),
        "final_time": float(t[-1]) if len(t) else 0.0,
        "samples": int(len(t)),
        "input_unit": setup.input_unit,
        "units": {"t": "s", "q": [str(x) for x in arrays.get("joint_units", [])],
                  "coordinates": [str(x) for x in arrays.get("coordinate_units", [])], "u": setup.input_unit},
    }
    metrics.update(impact_windows(t, mask, e_q, names, getattr(setup, "impact", None)))
    conv = diag_col("bem_converged")
    if conv is not None:
        metrics["bem_failures"] = int(np.sum(conv[1:] < 0.5))
    damped = diag_col("Dua_damped")
    if damped is not None:
        metrics["dua_damped_samples"] = int(np.sum(damped > 0.5))
    if "gp_far" in arrays:  # GP queried far from its data (GpEstimator.far_from_data)
        metrics["gp_far_samples"] = int(np.sum(np.any(np.asarray(arrays["gp_far"]) > 0.5, axis=1)))
    step = setup.loop.controller.profiler.summary()  # measured outside the state (log arrays stay deterministic)
    if step is not None:
        metrics["controller_step_us"] = step
    if arrays["null_space"].shape[1]:
        ns = np.abs(arrays["null_space"])
        metrics["null_space"] = {"mean_steady": float(ns[mask].mean()), "max": float(ns.max()),
                                 "final": float(ns[-1].max())}
    metrics["max_abs_u"] = float(np.max(np.abs(arrays["u"]))) if len(t) else 0.0
    metrics["saturated_fraction"] = float(np.mean(np.any(
        np.abs(arrays["u"]) >= setup.loop.input_limit * (1 - 1e-9), axis=1))) if len(t) else 0.0
    resolved = getattr(setup, "resolved_scenario", None) or scenario
    metrics.update(balance_metrics(scenario, setup, log, arrays, reference_terms(resolved, setup.loop.partition)))
    metrics["scenario"] = to_dict(scenario)
    return metrics
