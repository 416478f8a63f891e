"""Checks of a certificate: validity box, sampled level bounds, a-posteriori sampling (docs/bounds.md#region-of-attraction)."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ...errors import ConfigurationError
from .loop import ExactLoop, LoopSpecification, PolynomialLoop, polynomial_closed_loop


# ----------------------------------------------------------------------------- checks

def acceleration_error(loop: PolynomialLoop, exact: "ExactLoop", x) -> float:
    """Relative error of the polynomial's accelerations, ``‖q̈_poly − q̈‖ / ‖q̈‖`` at ``x``.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    exact : ExactLoop
        The true closed loop.
    x : (4,) array_like
        State (controller coordinates).
    """
    xdot, _, _ = exact.vector_field(x)
    f = loop.evaluate(x)[0]
    return float(np.linalg.norm(f[2:] - xdot[2:]) / max(np.linalg.norm(xdot[2:]), 1e-12))


#: Largest magnitudes tried by :func:`validity_box` (angles, rates).
VALIDITY_CAPS = (math.pi / 2, math.pi / 2, 50.0, 50.0)


def validity_box(loop: PolynomialLoop, spec: LoopSpecification, tolerance: float = 0.02,
                 points: int = 40) -> np.ndarray:
    """Per-coordinate bounds where the polynomial matches the true loop to ``tolerance``.

    Along each coordinate axis (both signs, the other coordinates zero) the relative
    acceleration error (:func:`acceleration_error`, unsaturated true loop) is evaluated on
    a geometric grid up to :data:`VALIDITY_CAPS`; ``b_i`` is the last magnitude before it
    first exceeds ``tolerance`` (``inf`` if it never does). For the Furuta this is
    ``|θ̇1| ≲ 2.5 rad/s``: the BEM's centrifugal denominator ``c + b θ̇1²`` puts a complex
    pole at ``|θ̇1| ≈ 6.7 rad/s``, the radius of convergence of its Taylor series, so no
    degree helps beyond it.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    spec : LoopSpecification
        The loop's specification (for the true loop).
    tolerance : float
        Largest relative acceleration error accepted.
    points : int
        Grid points per axis and sign.

    Returns
    -------
    (4,) ndarray
    """
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise ConfigurationError(f"approximation tolerance must be positive, got {tolerance}")
    exact = ExactLoop(spec, saturate=False)
    out = np.full(4, np.inf)
    for i, cap in enumerate(VALIDITY_CAPS):
        grid = np.geomspace(cap / 200.0, cap, points)
        for sign in (1.0, -1.0):
            last = 0.0
            for g in grid:
                x = np.zeros(4)
                x[i] = sign * g
                if acceleration_error(loop, exact, x) > tolerance:
                    out[i] = min(out[i], last if last > 0 else g)
                    break
                last = g
    return out


def sampled_level_bound(loop: PolynomialLoop, P: np.ndarray, input_limit: Optional[float] = None,
                        count: int = 4000, seed: int = 0, scales: int = 400,
                        level_range: tuple = (1e-8, 1e6)) -> dict:
    """Sampled upper bound on any certifiable level of ``V = xᵀPx`` for the polynomial.

    Along ``count`` random directions (balanced coordinates) the first level where
    ``V̇ ≥ 0`` (or ``|u| ≥ u_max``) is found on a geometric grid of levels in
    ``level_range``; the smallest over the directions bounds every valid ``ρ`` from above
    (a certificate above it is wrong). Levels beyond the range count as ``inf``.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    P : (4, 4) ndarray
        The candidate ``V = xᵀPx``.
    input_limit : float, optional
        ``u_max`` (V); also bound the level where ``|u|`` reaches it.
    count : int
        Number of samples.
    seed : int
        Seed of the samples.
    scales : int
        Levels of the geometric grid.
    level_range : tuple of float
        ``(lowest, highest)`` level searched.

    Returns
    -------
    dict
        ``rho_bound`` (min of both), ``rho_vdot``, ``rho_input``, ``directions``.
    """
    rng = np.random.default_rng([seed, 5151])
    L = np.linalg.cholesky(P)
    d = rng.normal(size=(count, 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Xd = np.linalg.solve(L.T, d.T).T  # V(Xd) = 1
    s = np.sqrt(np.geomspace(level_range[0], level_range[1], scales))
    first_v = np.full(count, np.inf)
    first_u = np.full(count, np.inf)
    for si in s:
        X = si * Xd
        vd = 2.0 * np.sum((X @ P) * loop.evaluate(X), axis=1)
        hit = (vd >= 0) & ~np.isfinite(first_v)
        first_v[hit] = si * si
        if input_limit is not None:
            hit_u = (np.abs(loop.evaluate_input(X)) >= input_limit) & ~np.isfinite(first_u)
            first_u[hit_u] = si * si
        if np.isfinite(first_v).all() and (input_limit is None or np.isfinite(first_u).all()):
            break
    rv, ru = float(first_v.min()), float(first_u.min())
    return {"rho_bound": min(rv, ru), "rho_vdot": rv, "rho_input": ru, "directions": count}


def a_posteriori_check(loop: PolynomialLoop, cert: Certificate, count: int = 20000, seed: int = 0) -> dict:
    """Sample the certified set: ``V̇ < 0`` and ``|u| ≤ u_max`` for the polynomial.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    count : int
        Number of samples.
    seed : int
        Seed of the samples.

    Returns
    -------
    dict
        ``samples``, ``max_vdot_ratio`` (max of ``V̇ / V``, must be < 0), ``max_abs_u``,
        ``inside_box``, ``ok`` (all of these hold and ``ρ`` is below the sampled bound),
        the sampled bounds of :func:`sampled_level_bound` (Lyapunov, input, both), and
        ``fraction_of_sampled_limit`` (``ρ`` over the smallest of the sampled bound and
        the box level: how much the SOS relaxation gives away).
    """
    X = np.vstack([cert.interior_samples(count // 2, seed), cert.boundary_samples(count - count // 2, seed)])
    V = cert.V(X)
    vd = 2.0 * np.sum((X @ cert.P) * loop.evaluate(X), axis=1)
    ratio = float(np.max(vd / V))
    umax = float(np.max(np.abs(loop.evaluate_input(X))))
    bound = sampled_level_bound(loop, cert.P, cert.input_limit, count=4000, seed=seed, scales=300,
                                level_range=(0.1 * cert.rho, 100.0 * cert.rho))
    ext = cert.extents
    inside = bool(np.all(ext <= cert.bounds * (1 + 1e-6)))
    ok = ratio < 0 and (cert.input_limit is None or umax <= cert.input_limit * (1 + 1e-6)) \
        and cert.rho <= bound["rho_bound"] * (1 + 1e-6) and inside
    limit = min(bound["rho_bound"], cert.rho_box)
    return {"samples": int(len(X)), "max_vdot_ratio": ratio, "max_abs_u": umax, "inside_box": inside,
            "ok": bool(ok), "sampled_level_bound": bound["rho_bound"], "sampled_lyapunov_bound": bound["rho_vdot"],
            "sampled_input_bound": bound["rho_input"],
            "fraction_of_sampled_limit": cert.rho / limit}


def approximation_report(loop: PolynomialLoop, exact: ExactLoop, cert: Certificate, count: int = 200,
                         seed: int = 0) -> dict:
    """Polynomial against the true closed loop at states in the certified set.

    At ``count`` states (half on the boundary ``V = ρ``, half inside) compares ``f`` with
    the true ``ẋ`` (library controller + Drake forward dynamics), ``u`` with the
    controller's voltage, the BEM with the library's solver, and ``V̇`` of both.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    exact : ExactLoop
        The true closed loop.
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    count : int
        Number of samples.
    seed : int
        Seed of the samples.

    Returns
    -------
    dict
        ``relative_error`` (accelerations, ``‖q̈_poly − q̈‖ / ‖q̈‖``: max, median), ``input_error_V`` (max),
        ``bem_error_rad`` (max), ``margin_ratio`` (max of ``|∇V·(f − ẋ)| / (−V̇_poly)``: < 1
        means the true loop also decreases V there), ``true_vdot_negative`` (all samples),
        ``max_true_u``, ``bem_failures``, ``damped``.
    """
    X = np.vstack([cert.boundary_samples(count // 2, seed + 1), cert.interior_samples(count - count // 2, seed + 1)])
    F = loop.evaluate(X)
    U = loop.evaluate_input(X)
    B = loop.evaluate_bem(X)
    rel, du, db, ratio, vd_true = [], [], [], [], []
    fails = damped = 0
    umax = 0.0
    for x, f, u, b in zip(X, F, U, B):
        xdot, u_true, diag = exact.vector_field(x)
        rel.append(np.linalg.norm(f[2:] - xdot[2:]) / max(np.linalg.norm(xdot[2:]), 1e-12))
        du.append(abs(u - u_true))
        name = [k for k in diag if k.startswith("q_bem[")][0]
        db.append(abs(b - diag[name]))
        g = 2.0 * cert.P @ x
        vp, vt = float(g @ f), float(g @ xdot)
        ratio.append(abs(vt - vp) / max(-vp, 1e-300))
        vd_true.append(vt)
        fails += int(diag["bem_converged"] < 0.5)
        damped += int(diag["Dua_damped"] > 0.5)
        umax = max(umax, abs(u_true))
    rel = np.array(rel)
    return {"samples": int(len(X)), "relative_error": {"max": float(rel.max()), "median": float(np.median(rel))},
            "input_error_V": float(max(du)), "bem_error_rad": float(max(db)),
            "margin_ratio": float(max(ratio)), "true_vdot_negative": bool(np.all(np.array(vd_true) < 0)),
            "max_true_u": float(umax), "bem_failures": int(fails), "damped": int(damped)}
