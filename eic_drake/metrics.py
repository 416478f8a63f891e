"""Metrics of a run (the ``metrics.json`` contract of ``eic-drake run``).

- ``errors``: coordinate name → ``{mean, std}`` of ``|e|`` over the steady window,
  actuated coordinates against the reference, unactuated ones against the BEM (controller
  coordinates: for the leg the absolute link-3 angle, for the cart absolute link angles);
- ``steady_window``: start of that window (s); it ends at the end of the run (or where it
  diverged);
- ``effort``: ``∫ uᵀu dt`` of the applied (saturated) input, in the input's units² s;
- ``wall_s``, ``realtime_factor`` (simulated / wall seconds);
- ``status`` (``ok`` only when balanced, else ``diverged`` or ``unbalanced``),
  ``status_criterion``, ``simulation_status``, ``balance`` (:func:`balance_verdict`,
  docs/robots.md#status); ``units`` (``t``, ``q``, ``coordinates``, ``u``).
"""

from __future__ import annotations

import numpy as np


def steady_mask(t: np.ndarray, start: float) -> np.ndarray:
    """Samples at or after ``start``; all samples if the run ended before it.

    Parameters
    ----------
    t : (T,) ndarray
        Sample times (s).
    start : float
        Start of the window (s).

    Returns
    -------
    (T,) ndarray of bool
    """
    mask = t >= start - 1e-12
    return mask if mask.any() else np.ones_like(t, dtype=bool)


def error_stats(values: np.ndarray) -> dict:
    """``{mean, std}`` of ``|values|`` (NaN-free floats, ``None`` if empty).

    Parameters
    ----------
    values : array_like
        Errors; non-finite entries are dropped.
    """
    a = np.abs(np.asarray(values, float))
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"mean": None, "std": None}
    return {"mean": float(a.mean()), "std": float(a.std())}


def effort(t: np.ndarray, u: np.ndarray) -> float:
    """``∫ uᵀu dt`` by the rectangle rule (``u`` is held between samples).

    Parameters
    ----------
    t : (T,) ndarray
        Sample times (s).
    u : (T, n) array_like
        Applied inputs.

    Returns
    -------
    float
        In the input's units² s.
    """
    if len(t) < 2:
        return 0.0
    dt = np.diff(t)
    uu = np.sum(np.asarray(u)[:-1] ** 2, axis=1)
    return float(np.sum(uu * dt))


#: Smallest default tracking bound per unit: one turn for a revolute joint, 2 m for a prismatic one.
TRACKING_FLOOR = {"rad": 2 * np.pi, "m": 2.0}


def tracking_bounds(reference_terms, units=None, factor: float = 5.0) -> np.ndarray:
    """Default bound on each actuated error: ``max(floor, factor · Σ|A_k|)`` of its reference.

    The bound tells a runaway from a recovery (an arm may swing 3 rad to catch a push):
    the floor is :data:`TRACKING_FLOOR` of the joint's unit.

    Parameters
    ----------
    reference_terms : list
        Sum-of-sinusoid terms per actuated coordinate (``[[A, ω], ...]``).
    units : sequence of str, optional
        ``rad`` or ``m`` per actuated coordinate (default ``rad``).
    factor : float
        Multiple of the reference's peak.
    """
    units = list(units) if units is not None else ["rad"] * len(reference_terms)
    return np.array([max(TRACKING_FLOOR.get(u, 2 * np.pi), factor * sum(abs(float(t[0])) for t in terms))
                     for terms, u in zip(reference_terms, units)])


def balance_verdict(simulation_status: str, reason: str, q_ctrl: np.ndarray, q_ref: np.ndarray, upright_ctrl,
                    unactuated_bound: float, actuated_bounds) -> dict:
    """The run's status by what "balanced" means (docs/robots.md#status).

    ``ok`` only if the simulation ran to the end, every unactuated coordinate stayed within
    ``unactuated_bound`` of the upright and every actuated error within its bound;
    ``diverged`` when the simulation stopped (its reason); ``unbalanced`` otherwise.

    Parameters
    ----------
    simulation_status : str
        The simulator's status (``ok`` when it reached the end).
    reason : str
        Why the simulation stopped (empty when it did not).
    q_ctrl : (T, N) ndarray
        True state in controller coordinates (actuated first).
    q_ref : (T, n) ndarray
        Actuated references.
    upright_ctrl : (N,) array_like
        The upright in controller coordinates.
    unactuated_bound : float
        Bound on ``|q_u − q_u*|`` (rad).
    actuated_bounds : (n,) array_like
        Bound on each ``|q_a − q_a^d|``.

    Returns
    -------
    dict
        ``status``, ``status_criterion`` (which test decided) and ``balance`` (the maxima
        and bounds).
    """
    n = q_ref.shape[1]
    up = np.asarray(upright_ctrl, float)
    dev_u = np.abs(q_ctrl[:, n:] - up[n:]).max(axis=0) if len(q_ctrl) else np.zeros(q_ctrl.shape[1] - n)
    err_a = np.abs(q_ctrl[:, :n] - q_ref).max(axis=0) if len(q_ctrl) else np.zeros(n)
    bounds = np.broadcast_to(np.asarray(actuated_bounds, float), (n,))
    balance = {"max_unactuated_deviation": dev_u.tolist(), "unactuated_bound": float(unactuated_bound),
               "max_actuated_error": err_a.tolist(), "actuated_error_bound": bounds.tolist(),
               "upright": up.tolist()}
    if simulation_status != "ok":
        return {"status": simulation_status, "status_criterion": f"simulation stopped: {reason}", "balance": balance}
    if np.any(~np.isfinite(dev_u)) or np.any(dev_u > unactuated_bound):
        return {"status": "unbalanced", "balance": balance,
                "status_criterion": f"unactuated coordinate {float(dev_u.max()):.3g} rad from the upright "
                                    f"(bound {unactuated_bound:g})"}
    if np.any(~np.isfinite(err_a)) or np.any(err_a > bounds):
        k = int(np.argmax(err_a / bounds))
        return {"status": "unbalanced", "balance": balance,
                "status_criterion": f"actuated error {float(err_a[k]):.3g} beyond its bound {float(bounds[k]):.3g}"}
    return {"status": "ok", "balance": balance,
            "status_criterion": f"balanced: |q_u - upright| <= {unactuated_bound:g} rad, actuated errors in bounds"}


def joint_units(plant, joint_names) -> list:
    """Unit of each joint's position: ``rad`` (revolute) or ``m`` (prismatic), from the joint type.

    Parameters
    ----------
    plant : MultibodyPlant
        The robot.
    joint_names : sequence of str
        Joints (plant order).
    """
    return ["m" if plant.GetJointByName(nm).type_name() == "prismatic" else "rad" for nm in joint_names]


def balance_metrics(scenario, setup, log, arrays: dict, terms) -> dict:
    """Status by the balance criterion (:func:`balance_verdict`), plus ``simulation_status``.

    Parameters
    ----------
    scenario : Scenario
        Its optional ``tracking_bound``.
    setup : Setup
        The built loop (partition, controller coordinates, upright, unactuated bound).
    log : RunLog
        Simulation status and reason.
    arrays : dict
        The run's ``log.npz`` arrays (``q_ctrl``, ``q_ref``, ``coordinate_units``).
    terms : list
        Reference terms per actuated coordinate (for the default tracking bounds).
    """
    part = setup.loop.partition
    coords = getattr(getattr(setup.loop.controller, "model", None), "coordinates", None)
    T = coords.T if coords is not None else part.permutation()
    up = np.zeros(len(part.joint_names)) if setup.upright is None else setup.upright
    bound = getattr(scenario, "tracking_bound", None)
    units = [str(u) for u in arrays.get("coordinate_units", [])][:part.n] or None
    bounds = tracking_bounds(terms, units) if bound is None else bound
    out = balance_verdict(log.status, log.reason, arrays["q_ctrl"], arrays["q_ref"], T @ up,
                          setup.unactuated_bound, bounds)
    out["simulation_status"] = log.status
    return out
