"""Theorem 1 of paper 000 checked on a logged run (docs/bounds.md; paper 000 section 5, Appendix A4).

From a run's arrays (``log.npz``) and its constant gains this module builds

- the error ``e = [e_q; ė_q]``, ``e_q = [e_a; e_u]`` in controller coordinates:
  ``e_a = q_a − q_a^d`` (against the reference), ``e_u = q_u − q_u^e`` (against the logged
  BEM), ``ė_a = q̇_a − q̇_a^d`` and ``ė_u = q̇_u − q̇_u^e`` with ``q̇_u^e = 0``, exactly the
  error the controller feeds back (docs/controllers.md: the BEM's derivative is 0 by design). The
  BEM's true motion then appears in the first block row of the perturbation ``O`` below.
  Positions and velocities are the *true* plant states transformed to controller
  coordinates (``q_ctrl = T q``, ``v_ctrl = T v``), not the estimates: the theorem is about
  the robot's error (``states="estimated"`` uses ``q_est``, ``v_est`` instead);
- ``A0 = [[0, I], [−k_p, −k_d]]`` with ``k_p = diag(k_p1, k_p2)``, ``k_d = diag(k_d1, k_d2)``
  (the constant gains, scalars repeated per coordinate), and per sample ``A(t)`` with the
  variance-adapted gains the controller logged (``kp1_hat[name]`` … ``kd2_hat[name]``);
- ``P`` from ``A0ᵀP + P A0 + Q = 0`` (Drake's ``RealContinuousLyapunovEquation``), ``Q``
  symmetric positive definite, default ``I``; ``V(t) = eᵀ P e``;
- the perturbation ``O(t) = ė(t) − A(t) e(t)``, ``ė`` by central differences of the logged
  ``e`` (``numpy.gradient`` over the log times, one-sided at the ends);
- ``d1, d2`` with ``‖O‖ ≤ d1 + d2 ‖e‖`` (see :func:`fit_perturbation_bound`);
- ``Q_Σ(t) = (A − A0)ᵀP + P(A − A0)`` and its largest eigenvalue over the run;
- ``γ = (λmin(Q) − λmax(Q_Σ) − 2 d2 λmax(P)) / λmax(P)`` and
  ``r = 2 d1 λmax(P) / (λmin(Q) − λmax(Q_Σ) − 2 d2 λmax(P))``.

When the denominator is not positive Theorem 1 gives no bound for the run: the report says
so (``bound_exists = False``) and ``gamma``, ``r`` are ``None`` (never clipped).

Checks on the trajectory: the fraction of samples after convergence (``t ≥
converged_after``, default the scenario's ``steady_window``) with ``‖e‖ ≤ r`` (the paper's
η for one run), and whether ``V(t) ≤ max(V(0) e^{−γt}, V_r)`` with ``V_r = λmax(P) r²``
(paper Fig. 3e). Every run's ``metrics.json`` gets a ``lyapunov`` section with these
numbers (:func:`lyapunov_metrics`, a metrics hook named in
:data:`eic_drake.registry.METRICS_HOOKS`) and each saved run gets ``lyapunov.png`` (V and its envelope)
and ``error_phase.png`` (the ``‖e_q‖``–``‖ė_q‖`` plane with the ball, paper Fig. 3f).

The fit of ``d1, d2`` lives in :mod:`eic_drake.analysis.perturbation_fit` and the plots in
:mod:`eic_drake.analysis.lyapunov_plots`; their public names are re-exported here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np
from pydrake.math import RealContinuousLyapunovEquation

from ..errors import ConfigurationError, EicError, ModelError
from .lyapunov_plots import plot_report
from .perturbation_fit import FITS, fit_perturbation_bound, upper_hull

__all__ = ["FITS", "LyapunovReport", "adapted_gains", "coordinate_matrix", "error_matrix",
           "error_signals", "fit_perturbation_bound", "gain_vectors", "lyapunov_matrix",
           "lyapunov_metrics", "plot_lyapunov", "plot_report", "report_from_result", "section",
           "theorem1_bound", "upper_hull"]


# ----------------------------------------------------------------------------- matrices

def gain_vectors(gains, n: int, m: int) -> tuple:
    """``(k_p, k_d)`` as length-``n + m`` vectors from constant gains.

    Parameters
    ----------
    gains : object or dict
        With ``kp1, kd1`` (scalar or ``n`` values) and ``kp2, kd2`` (scalar or ``m`` values),
        e.g. a scenario's :class:`~eic_drake.scenario.Gains`.
    n, m : int
        Actuated and unactuated coordinates.

    Returns
    -------
    kp, kd : (n + m,) ndarray
    """
    def get(key):
        value = gains.get(key) if isinstance(gains, dict) else getattr(gains, key, None)
        if value is None:
            raise ConfigurationError(f"gains have no '{key}': Theorem 1 needs kp1, kd1, kp2, kd2")
        return value

    out = []
    for key, size in (("kp1", n), ("kd1", n), ("kp2", m), ("kd2", m)):
        value = np.atleast_1d(np.asarray(get(key), float)).ravel()
        if value.size == 1:
            value = np.full(size, value[0])
        if value.size != size:
            raise ConfigurationError(f"gain {key} needs 1 or {size} values, got {value.size}")
        if not np.all(np.isfinite(value)):
            raise ConfigurationError(f"gain {key} is not finite: {value.tolist()}")
        out.append(value)
    kp1, kd1, kp2, kd2 = out
    return np.concatenate([kp1, kp2]), np.concatenate([kd1, kd2])


def error_matrix(kp, kd) -> np.ndarray:
    """``A = [[0, I], [−diag(k_p), −diag(k_d)]]`` (paper eq. 24/32), size ``2N``.

    Parameters
    ----------
    kp, kd : (N,) array_like
        Position and velocity gains per coordinate (:func:`gain_vectors`).
    """
    kp = np.asarray(kp, float)
    kd = np.asarray(kd, float)
    N = kp.size
    A = np.zeros((2 * N, 2 * N))
    A[:N, N:] = np.eye(N)
    A[N:, :N] = -np.diag(kp)
    A[N:, N:] = -np.diag(kd)
    return A


def lyapunov_matrix(A0: np.ndarray, Q: Optional[np.ndarray] = None) -> np.ndarray:
    """``P`` solving ``A0ᵀP + P A0 + Q = 0`` (Drake's ``RealContinuousLyapunovEquation``).

    Parameters
    ----------
    A0 : (2N, 2N) ndarray
        Constant-gain error matrix; must be Hurwitz.
    Q : (2N, 2N) ndarray, optional
        Symmetric positive definite (default identity).

    Returns
    -------
    P : (2N, 2N) ndarray, symmetric positive definite.

    Raises
    ------
    ConfigurationError
        ``A0`` is not Hurwitz (the gains cannot give a Lyapunov function), or ``Q`` is not
        symmetric positive definite or has the wrong size.
    """
    A0 = np.asarray(A0, float)
    size = A0.shape[0]
    Q = np.eye(size) if Q is None else np.asarray(Q, float)
    if Q.shape != (size, size):
        raise ConfigurationError(f"Q must be {size}x{size} for this error state, got {Q.shape}")
    if not np.all(np.isfinite(Q)) or not np.allclose(Q, Q.T, atol=1e-12 * max(1.0, np.abs(Q).max())):
        raise ConfigurationError("Q must be a finite symmetric matrix")
    if np.linalg.eigvalsh(Q).min() <= 0:
        raise ConfigurationError("Q must be positive definite (smallest eigenvalue <= 0)")
    eig = np.linalg.eigvals(A0)
    worst = float(eig.real.max())
    if not worst < 0:
        raise ConfigurationError(
            f"A0 = [[0, I], [-k_p, -k_d]] is not Hurwitz (largest eigenvalue real part {worst:+.4g}): "
            "the constant gains admit no quadratic Lyapunov function; use k_p > 0 and k_d > 0")
    P = RealContinuousLyapunovEquation(A0, Q)
    P = 0.5 * (P + P.T)
    if np.linalg.eigvalsh(P).min() <= 0:
        raise ModelError("the Lyapunov equation returned a P that is not positive definite")
    return P


# ----------------------------------------------------------------------------- signals

def coordinate_matrix(arrays: dict) -> np.ndarray:
    """``T`` with ``q_ctrl = T q`` recovered from a log (exact least squares, checked).

    Parameters
    ----------
    arrays : dict
        A run's ``log.npz`` content (``q`` and ``q_ctrl``).
    """
    q = np.asarray(arrays["q"], float)
    qc = np.asarray(arrays["q_ctrl"], float)
    ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qc), axis=1)
    if ok.sum() < q.shape[1] + 1:
        raise ModelError("too few finite samples to recover the coordinate change q_ctrl = T q")
    Tt, *_ = np.linalg.lstsq(q[ok], qc[ok], rcond=None)
    T = Tt.T
    if np.abs(q[ok] @ T.T - qc[ok]).max() > 1e-8 * max(1.0, np.abs(qc[ok]).max()):
        raise ModelError("q_ctrl is not a constant linear change of q: pass the coordinate matrix T")
    return np.round(T, 12)


def error_signals(arrays: dict, T: Optional[np.ndarray] = None, states: str = "true") -> dict:
    """``e = [e_a; e_u; ė_a; ė_u]`` per sample (controller coordinates).

    Parameters
    ----------
    arrays : dict
        A run's ``log.npz`` content (``t, q, v, q_ctrl, q_ref, v_ref, q_bem, actuated``;
        ``q_est, v_est`` for ``states="estimated"``).
    T : (N, N) ndarray, optional
        Coordinate change ``q_ctrl = T q`` (default: recovered from the log).
    states : {"true", "estimated"}
        True plant states (default) or the estimator's.

    Returns
    -------
    dict with ``t`` (K,), ``e`` (K, 2N), ``n``, ``m``.
    """
    if states not in ("true", "estimated"):
        raise ConfigurationError(f"states must be 'true' or 'estimated', got '{states}'")
    for key in ("t", "q", "v", "q_ctrl", "q_ref", "v_ref", "q_bem", "actuated"):
        if key not in arrays:
            raise ModelError(f"the log has no '{key}' array")
    t = np.asarray(arrays["t"], float)
    n = int(np.sum(arrays["actuated"]))
    N = np.asarray(arrays["q"]).shape[1]
    m = N - n
    if T is None:
        T = coordinate_matrix(arrays)
    T = np.asarray(T, float)
    if states == "true":
        q, v = np.asarray(arrays["q"], float), np.asarray(arrays["v"], float)
    else:
        q, v = np.asarray(arrays["q_est"], float), np.asarray(arrays["v_est"], float)
    qc, vc = q @ T.T, v @ T.T
    q_bem = np.asarray(arrays["q_bem"], float)
    if q_bem.shape != (len(t), m) or not np.any(np.all(np.isfinite(q_bem), axis=1)):
        raise ModelError("the log has no BEM (q_bem): not an EIC-family run")
    e = np.hstack([qc[:, :n] - np.asarray(arrays["q_ref"], float),
                   qc[:, n:] - q_bem,
                   vc[:, :n] - np.asarray(arrays["v_ref"], float),
                   vc[:, n:]])  # q̇_u^e = 0 (docs/controllers.md)
    return {"t": t, "e": e, "n": n, "m": m}


def adapted_gains(arrays: dict, n: int, m: int) -> tuple:
    """Per-sample adapted gains ``(k̂_p, k̂_d)``, each (K, N), from the logged diagnostics.

    Raises :class:`ModelError` when the controller logged no ``kp1_hat[…]`` … ``kd2_hat[…]``
    (not an EIC/NEIC/PEIC controller).

    Parameters
    ----------
    arrays : dict
        A run's ``log.npz`` content (``diagnostics``, ``diagnostics_names``, ``coordinate_names``).
    n, m : int
        Actuated and unactuated coordinates.
    """
    names = [str(x) for x in arrays.get("diagnostics_names", [])]
    diag = np.asarray(arrays.get("diagnostics", np.zeros((0, 0))), float)
    coords = [str(x) for x in arrays["coordinate_names"]]
    cols = {}
    for key, sub in (("kp1", coords[:n]), ("kd1", coords[:n]), ("kp2", coords[n:]), ("kd2", coords[n:])):
        idx = []
        for nm in sub:
            label = f"{key}_hat[{nm}]"
            if label not in names:
                raise ModelError(f"the controller logged no '{label}': no EIC-family gain structure "
                                 "(Theorem 1 needs the EIC/NEIC/PEIC gains)")
            idx.append(names.index(label))
        cols[key] = diag[:, idx]
    kp = np.hstack([cols["kp1"], cols["kp2"]])
    kd = np.hstack([cols["kd1"], cols["kd2"]])
    return kp, kd


# ----------------------------------------------------------------------------- report

@dataclasses.dataclass
class LyapunovReport:
    """Theorem 1 on one run: the numbers (:meth:`summary`) and the series for the plots.

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates (``e`` has ``2(n + m)`` entries).
    Q, P, A0 : ndarray
        Lyapunov-equation matrices ``A0ᵀP + P A0 + Q = 0``.
    lambda_min_Q, lambda_max_P, lambda_min_P, lambda_max_Q_sigma : float
        Eigenvalues in ``γ`` and ``r`` (``λmax(Q_Σ)``: the largest over the run).
    d1, d2 : float
        ``‖O‖ ≤ d1 + d2‖e‖``; ``fit`` says how they were fitted.
    fit : dict
        The fit's report (:func:`fit_perturbation_bound`: ``fit``, ``coverage``, ...).
    denominator : float
        ``λmin(Q) − λmax(Q_Σ) − 2 d2 λmax(P)``.
    gamma, r, V_r : float or None
        Rate, ball radius, ``λmax(P) r²`` (``None`` when the denominator is not positive).
    converged_after : float
        Start (s) of the ball check.
    t, e, V, O_norm : ndarray
        Per-sample times, errors ``[e_q; ė_q]``, ``V = eᵀPe`` and ``‖O‖``.
    states : str
        ``"true"`` or ``"estimated"``.
    disturbance_time : float, optional
        Marked on the plots.
    """

    n: int
    m: int
    Q: np.ndarray
    P: np.ndarray
    A0: np.ndarray
    lambda_min_Q: float
    lambda_max_P: float
    lambda_min_P: float
    lambda_max_Q_sigma: float
    d1: float
    d2: float
    fit: dict
    denominator: float
    gamma: Optional[float]
    r: Optional[float]
    V_r: Optional[float]
    converged_after: float
    t: np.ndarray
    e: np.ndarray
    V: np.ndarray
    O_norm: np.ndarray
    states: str
    disturbance_time: Optional[float] = None

    @property
    def bound_exists(self) -> bool:
        """Whether ``λmin(Q) − λmax(Q_Σ) − 2 d2 λmax(P) > 0`` (Theorem 1 gives a ball)."""
        return self.denominator > 0

    @property
    def e_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e, axis=1)

    @property
    def eq_norm(self) -> np.ndarray:
        N = self.n + self.m
        return np.linalg.norm(self.e[:, :N], axis=1)

    @property
    def deq_norm(self) -> np.ndarray:
        N = self.n + self.m
        return np.linalg.norm(self.e[:, N:], axis=1)

    def envelope(self) -> Optional[np.ndarray]:
        """``max(V(0) e^{−γt}, V_r)`` (``None`` without a bound)."""
        if not self.bound_exists:
            return None
        t0 = self.t[0]
        return np.maximum(self.V[0] * np.exp(-self.gamma * (self.t - t0)), self.V_r)

    def summary(self) -> dict:
        """Plain-data numbers (the ``lyapunov`` section of ``metrics.json``)."""
        t = self.t
        en = self.e_norm
        after = t >= self.converged_after - 1e-12
        window = "after converged_after"
        if not after.any():  # the run ended first: the whole run (as metrics.steady_mask)
            after = np.ones_like(t, dtype=bool)
            window = "whole run (it ended before converged_after)"
        out = {
            "available": True,
            "states": self.states,
            "error_definition": "e_a = q_a - q_a^d, e_u = q_u - q_u^e, de_a = v_a - v_a^d, de_u = v_u "
                                "(q_u^e rate 0 as in the controller); controller coordinates",
            "Q_min_eigenvalue": self.lambda_min_Q,
            "P_max_eigenvalue": self.lambda_max_P,
            "P_min_eigenvalue": self.lambda_min_P,
            "Q_sigma_max_eigenvalue": self.lambda_max_Q_sigma,
            "A0_eigenvalue_max_real": float(np.linalg.eigvals(self.A0).real.max()),
            "d1": self.d1,
            "d2": self.d2,
            "fit": self.fit["fit"],
            "fit_coverage": self.fit["coverage"],
            "fit_samples": self.fit["samples"],
            "denominator": self.denominator,
            "denominator_positive": bool(self.bound_exists),
            "gamma": self.gamma,
            "r": self.r,
            "V_r": self.V_r,
            "V0": float(self.V[0]),
            "O_norm_max": float(np.nanmax(self.O_norm)),
            "O_norm_median": float(np.nanmedian(self.O_norm)),
            "e_norm_max": float(np.nanmax(en)),
            "converged_after": float(self.converged_after),
            "convergence_window": window,
            "samples_after_convergence": int(after.sum()),
        }
        if self.fit.get("note"):
            out["fit_note"] = self.fit["note"]
        if not self.bound_exists:
            out["reason"] = (f"λmin(Q) − λmax(Q_Σ) − 2 d2 λmax(P) = {self.denominator:.4g} <= 0: "
                             "Theorem 1 gives no bound for this run")
            out.update({"inside_fraction": None, "inside_fraction_all": None, "held_after_convergence": None,
                        "max_error_after_convergence": float(en[after].max()),
                        "envelope_holds": None, "envelope_fraction": None, "envelope_first_violation": None,
                        "predicted_convergence_time": None})
            return out
        r = self.r
        inside = en <= r
        env = self.envelope()
        ok = self.V <= env * (1 + 1e-9)
        viol = np.flatnonzero(~ok)
        out.update({
            "inside_fraction": float(inside[after].mean()),
            "inside_fraction_all": float(inside.mean()),
            "max_error_after_convergence": float(en[after].max()),
            "held_after_convergence": bool(inside[after].all()),
            "envelope_holds": bool(ok.all()),
            "envelope_fraction": float(ok.mean()),
            "envelope_first_violation": float(t[viol[0]]) if viol.size else None,
            "predicted_convergence_time": float(max(0.0, math.log(max(self.V[0], 1e-300) / self.V_r)) / self.gamma)
            if self.V_r > 0 else None,
        })
        return out


def theorem1_bound(arrays: dict, gains, *, T: Optional[np.ndarray] = None, Q: Optional[np.ndarray] = None,
                   fit: str = "radius", quantile: float = 0.99, converged_after: float = 0.0,
                   states: str = "true", disturbance_time: Optional[float] = None) -> LyapunovReport:
    """Theorem 1's ``γ``, ``r`` and the trajectory checks from a run's arrays (docs/bounds.md).

    Parameters
    ----------
    arrays : dict
        A run's ``log.npz`` content (:attr:`~eic_drake.experiment.RunResult.arrays`).
    gains : object or dict
        Constant gains ``kp1, kd1, kp2, kd2`` (e.g. ``scenario.gains``).
    T : (N, N) ndarray, optional
        Coordinate change ``q_ctrl = T q`` (default: recovered from the log).
    Q : (2N, 2N) ndarray, optional
        Symmetric positive definite matrix of the Lyapunov equation (default ``I``).
    fit : {"radius", "mean", "quantile"}
        How ``d1, d2`` are fitted (:func:`fit_perturbation_bound`).
    quantile : float
        Level of ``fit="quantile"``.
    converged_after : float
        Time (s) from which the trajectory should be inside the ball.
    states : {"true", "estimated"}
        Plant states (default) or estimates.
    disturbance_time : float, optional
        Marked on the plots.

    Returns
    -------
    LyapunovReport

    Raises
    ------
    ConfigurationError
        Non-Hurwitz ``A0`` (bad gains), bad ``Q`` or options.
    ModelError
        The log lacks what the bound needs (BEM, adapted gains, enough samples).
    """
    sig = error_signals(arrays, T, states)
    t, e, n, m = sig["t"], sig["e"], sig["n"], sig["m"]
    N = n + m
    kp_hat, kd_hat = adapted_gains(arrays, n, m)
    # Samples logged before the controller's first update (log sample 0: its diagnostics,
    # BEM included, are still the zero initial state) carry no controller data: drop them.
    ok = np.all(np.isfinite(e), axis=1) & np.all(kp_hat > 0, axis=1) & np.all(kd_hat > 0, axis=1)
    # A run stopped by the divergence monitor logs its last instant twice: keep the first.
    ok &= np.r_[True, np.diff(t) > 0]
    if ok.sum() < 5:
        raise ModelError(f"only {int(ok.sum())} finite samples in the log: too few for the bound")
    # Drop trailing/leading non-finite rows (e.g. a log cut at divergence); keep the time order.
    idx = np.flatnonzero(ok)
    span = slice(idx[0], idx[-1] + 1)
    repeated = np.r_[False, np.diff(t) <= 0][span]
    keep = ok[span] | repeated
    if not keep.all():
        raise ModelError("non-finite samples (or samples without controller output) inside the log: "
                         "cannot differentiate the error")
    sel = np.arange(len(t))[span][~repeated]
    t, e = t[sel], e[sel]
    if len(t) < 5 or not np.all(np.diff(t) > 0):
        raise ModelError("the log's times are not strictly increasing with at least 5 samples")
    kp0, kd0 = gain_vectors(gains, n, m)
    A0 = error_matrix(kp0, kd0)
    P = lyapunov_matrix(A0, Q)
    Qm = np.eye(2 * N) if Q is None else np.asarray(Q, float)
    kp_hat, kd_hat = kp_hat[sel], kd_hat[sel]
    dkp, dkd = kp_hat - kp0, kd_hat - kd0
    if not (np.all(np.isfinite(dkp)) and np.all(np.isfinite(dkd))):
        raise ModelError("the logged adapted gains are not finite")

    # Q_Σ(t) = ΔᵀP + PΔ, Δ = A − A0 = [[0, 0], [−diag Δk_p, −diag Δk_d]].
    if np.any(dkp != 0) or np.any(dkd != 0):
        delta = np.zeros((len(t), 2 * N, 2 * N))
        rows = np.arange(N)
        delta[:, N + rows, rows] = -dkp
        delta[:, N + rows, N + rows] = -dkd
        QS = np.transpose(delta, (0, 2, 1)) @ P + P @ delta
        lam_qs = float(np.linalg.eigvalsh(QS)[:, -1].max())
    else:
        lam_qs = 0.0

    # O = ė − A(t) e with A(t) from the adapted gains.
    edot = np.gradient(e, t, axis=0)
    Ae = np.empty_like(e)
    Ae[:, :N] = e[:, N:]
    Ae[:, N:] = -kp_hat * e[:, :N] - kd_hat * e[:, N:]
    O = edot - Ae
    O_norm = np.linalg.norm(O, axis=1)
    e_norm = np.linalg.norm(e, axis=1)

    lam_q = float(np.linalg.eigvalsh(Qm).min())
    eigP = np.linalg.eigvalsh(P)
    lam_p, lam_p_min = float(eigP[-1]), float(eigP[0])
    c = lam_q - lam_qs
    fitted = fit_perturbation_bound(e_norm, O_norm, fit=fit, quantile=quantile, c=c, lam_p=lam_p)
    d1, d2 = fitted["d1"], fitted["d2"]
    den = c - 2.0 * d2 * lam_p
    if den > 0:
        gamma = den / lam_p
        r = 2.0 * d1 * lam_p / den
        V_r = lam_p * r * r
    else:
        gamma = r = V_r = None
    V = np.einsum("ki,ij,kj->k", e, P, e)
    return LyapunovReport(n=n, m=m, Q=Qm, P=P, A0=A0, lambda_min_Q=lam_q, lambda_max_P=lam_p,
                          lambda_min_P=lam_p_min, lambda_max_Q_sigma=lam_qs, d1=d1, d2=d2, fit=fitted,
                          denominator=float(den), gamma=gamma, r=r, V_r=V_r,
                          converged_after=float(converged_after), t=t, e=e, V=V, O_norm=O_norm,
                          states=states, disturbance_time=disturbance_time)


def _coordinate_matrix_of(result) -> Optional[np.ndarray]:
    setup = getattr(result, "setup", None)
    return None if setup is None else np.asarray(setup.loop.controller.model.coordinates.T, float)


def report_from_result(result, **options) -> LyapunovReport:
    """:func:`theorem1_bound` for a :class:`~eic_drake.experiment.RunResult`.

    Uses ``scenario.gains``, the controller's coordinate change, the scenario's
    ``steady_window`` as ``converged_after`` and its disturbance time unless ``options``
    say otherwise.

    Parameters
    ----------
    result : RunResult
        A finished run.
    **options
        Keyword arguments of :func:`theorem1_bound` (``T``, ``Q``, ``fit``, ``quantile``,
        ``converged_after``, ``states``, ``disturbance_time``).
    """
    scenario = result.scenario
    gains = getattr(scenario, "gains", None)
    if gains is None:
        raise ConfigurationError("the scenario has no 'gains': Theorem 1 needs kp1, kd1, kp2, kd2")
    options.setdefault("T", _coordinate_matrix_of(result))
    options.setdefault("converged_after", float(getattr(scenario, "steady_window", 0.0)))
    dist = getattr(scenario, "disturbance", None)
    options.setdefault("disturbance_time", None if dist is None else float(dist.time))
    return theorem1_bound(result.arrays, gains, **options)


# ----------------------------------------------------------------------------- hooks

def lyapunov_metrics(result) -> dict:
    """Metrics hook: ``{"lyapunov": summary}``; never raises (an unavailable bound says why).

    Parameters
    ----------
    result : RunResult
        A finished run (:func:`~eic_drake.experiment.run_experiment`).
    """
    try:
        report = report_from_result(result)
    except EicError as exc:
        return {"lyapunov": {"available": False, "reason": str(exc)}}
    except Exception as exc:  # a run must finish even if its log defeats the analysis
        return {"lyapunov": {"available": False, "reason": f"{type(exc).__name__}: {exc}"}}
    return {"lyapunov": section(result, report)}


def section(result, report: LyapunovReport) -> dict:
    """The ``lyapunov`` metrics section of a run from its report (kept for the plots).

    Parameters
    ----------
    result : RunResult
        A finished run (:func:`~eic_drake.experiment.run_experiment`).
    report : LyapunovReport
        Its Theorem 1 report.
    """
    object.__setattr__(result, "_lyapunov_report", report)
    summary = report.summary()
    status = result.metrics.get("status") if isinstance(result.metrics, dict) else None
    if status is not None and status != "ok":
        summary["note"] = f"run {status} at {result.metrics.get('diverged_at')} s: bound fitted on the log up to there"
    return summary


def plot_lyapunov(result, out_dir) -> list:
    """Plot hook: ``lyapunov.png`` (V(t), envelope; Fig. 3e) and ``error_phase.png`` (Fig. 3f).

    Parameters
    ----------
    result : RunResult
        A finished run (:func:`~eic_drake.experiment.run_experiment`).
    out_dir : str or pathlib.Path
        Existing output folder.
    """
    report = getattr(result, "_lyapunov_report", None)
    if report is None:
        try:
            report = report_from_result(result)
        except Exception:
            return []
    return plot_report(report, out_dir, title=result.name)
