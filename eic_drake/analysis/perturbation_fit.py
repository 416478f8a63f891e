"""Fit of the perturbation bound ``‖O‖ ≤ d1 + d2 ‖e‖`` for Theorem 1 (docs/bounds.md).

:func:`fit_perturbation_bound` finds ``d1, d2 ≥ 0`` by linear programming on the samples
``(‖e‖, ‖O‖)`` of a run; :func:`upper_hull` reduces an envelope fit to the vertices of the
samples' upper convex hull. Used by :func:`eic_drake.analysis.lyapunov.theorem1_bound`;
both names are re-exported from :mod:`eic_drake.analysis.lyapunov`.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..errors import ConfigurationError, ModelError

#: Fits of ``‖O‖ ≤ d1 + d2 ‖e‖`` (see :func:`fit_perturbation_bound`).
FITS = ("radius", "mean", "quantile")


def upper_hull(x, y) -> tuple:
    """Vertices ``(hx, hy)`` of the upper convex hull of points ``(x_k, y_k)`` (monotone chain).

    Parameters
    ----------
    x, y : (K,) array_like
        The points.
    """
    order = np.lexsort((-np.asarray(y), np.asarray(x)))
    px, py = np.asarray(x, float)[order], np.asarray(y, float)[order]
    hx, hy = [], []
    last_x = None
    for xi, yi in zip(px, py):
        if last_x is not None and xi == last_x:
            continue  # same x: the first (largest y) is kept
        last_x = xi
        while len(hx) >= 2 and (hx[-1] - hx[-2]) * (yi - hy[-2]) - (hy[-1] - hy[-2]) * (xi - hx[-2]) >= 0:
            hx.pop()
            hy.pop()
        hx.append(xi)
        hy.append(yi)
    return np.array(hx), np.array(hy)


def fit_perturbation_bound(x, y, *, fit: str = "radius", quantile: float = 0.99,
                           c: Optional[float] = None, lam_p: Optional[float] = None) -> dict:
    """``d1, d2 ≥ 0`` with ``y ≤ d1 + d2 x`` (``x = ‖e‖``, ``y = ‖O‖``) by linear programming.

    Fits (all with :func:`scipy.optimize.linprog`, HiGHS):

    - ``"radius"`` (default): the upper envelope (every sample bounded) that gives the
      smallest ball radius ``r = 2 λmax(P) d1 / (c − 2 λmax(P) d2)``, ``c = λmin(Q) −
      λmax(Q_Σ)``. Theorem 1 needs a bound valid at every instant, and it holds for *any*
      valid ``(d1, d2)``; its conclusion depends on them only through ``r`` (and ``γ``), so
      the tightest conclusion is the envelope that minimises ``r``. The linear-fractional
      objective becomes an LP by the Charnes–Cooper substitution ``s = 1 / (c − 2 λmax(P)
      d2)``, ``y_1 = s d1``, ``y_2 = s d2``: minimise ``y_1`` subject to ``y_1 + y_2 x_k ≥
      s y_k``, ``c s − 2 λmax(P) y_2 = 1``, ``y, s ≥ 0``. Needs ``c > 0``; otherwise no
      envelope gives a positive denominator and the ``"mean"`` envelope is returned.
    - ``"mean"``: the classic upper-envelope LP, minimise the mean of ``d1 + d2 x_k`` subject
      to bounding every sample.
    - ``"quantile"``: linear quantile regression at level ``quantile`` (pinball loss,
      Koenker–Bassett), for the probabilistic form ``Pr{‖O‖ ≤ d1 + d2‖e‖} ≥ η`` of
      paper eq. 26: a fraction ``1 − quantile`` of samples may lie above.

    Parameters
    ----------
    x, y : (K,) array_like
        ``‖e‖`` and ``‖O‖`` per sample (non-finite samples are dropped).
    fit : {"radius", "mean", "quantile"}
    quantile : float
        Level in (0, 1) for ``fit="quantile"``.
    c, lam_p : float
        ``λmin(Q) − λmax(Q_Σ)`` and ``λmax(P)`` (needed by ``"radius"``).

    Returns
    -------
    dict with ``d1``, ``d2``, ``fit`` (the fit actually used), ``coverage`` (fraction of
    samples with ``y ≤ d1 + d2 x``), ``samples``, ``note``.
    """
    from scipy.optimize import linprog

    if fit not in FITS:
        raise ConfigurationError(f"fit must be one of {', '.join(FITS)}, got '{fit}'")
    x = np.asarray(x, float).ravel()
    y = np.asarray(y, float).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 3:
        raise ModelError(f"only {x.size} finite samples: too few to fit ‖O‖ ≤ d1 + d2‖e‖")
    note = ""
    used = fit
    if fit == "quantile":
        if not (0.0 < quantile < 1.0):
            raise ConfigurationError(f"quantile must be in (0, 1), got {quantile}")
        from scipy import sparse

        K = x.size
        # variables [d1, d2, u+ (K), u- (K)]: y = d1 + d2 x + u+ - u-
        cost = np.concatenate([[0.0, 0.0], np.full(K, quantile), np.full(K, 1.0 - quantile)]) / K
        eye = sparse.identity(K, format="csr")
        A_eq = sparse.hstack([sparse.csr_matrix(np.column_stack([np.ones(K), x])), eye, -eye], format="csr")
        res = linprog(cost, A_eq=A_eq, b_eq=y, bounds=[(0, None)] * (2 + 2 * K), method="highs")
        if res.status != 0:
            raise ModelError(f"quantile fit failed: {res.message}")
        d1, d2 = float(res.x[0]), float(res.x[1])
    else:
        scale = max(float(y.max()), 1e-300)
        # An affine function bounds every sample iff it bounds the vertices of their upper
        # convex hull: the LP needs only those (exact, and ~100× faster on a 30 s log).
        hx, hy = upper_hull(x, y)
        ys = hy / scale
        x_all, x = x, hx
        if fit == "radius":
            if c is None or lam_p is None:
                raise ConfigurationError("fit='radius' needs c = λmin(Q) − λmax(Q_Σ) and λmax(P)")
            if c > 0:
                # variables [y1, y2, s]; minimise y1; -(y1 + y2 x_k - s ys_k) <= 0; c s - 2 λP y2 = 1
                A_ub = np.column_stack([-np.ones_like(x), -x, ys])
                res = linprog([1.0, 0.0, 0.0], A_ub=A_ub, b_ub=np.zeros_like(x),
                              A_eq=[[0.0, -2.0 * lam_p * scale, c]], b_eq=[1.0],
                              bounds=[(0, None)] * 3, method="highs")
                if res.status != 0:
                    raise ModelError(f"envelope fit (radius) failed: {res.message}")
                y1, y2, s = res.x
                d1, d2 = float(y1 / s) * scale, float(y2 / s) * scale
            else:
                used = "mean"
                note = "λmin(Q) − λmax(Q_Σ) <= 0: no envelope gives a positive denominator; mean envelope used"
        if used == "mean":
            A_ub = np.column_stack([-np.ones_like(x), -x])
            res = linprog([1.0, float(x_all.mean())], A_ub=A_ub, b_ub=-ys, bounds=[(0, None)] * 2, method="highs")
            if res.status != 0:
                raise ModelError(f"envelope fit (mean) failed: {res.message}")
            d1, d2 = float(res.x[0]) * scale, float(res.x[1]) * scale
        x = x_all
        # LP tolerances: make the envelope bound every sample exactly (a rounding-level lift).
        excess = float(np.max(y - (d1 + d2 * x)))
        if excess > 0:
            d1 += excess + 1e-12 * scale
    coverage = float(np.mean(y <= d1 + d2 * x))
    return {"d1": d1, "d2": d2, "fit": used, "coverage": coverage, "samples": int(x.size), "note": note}
