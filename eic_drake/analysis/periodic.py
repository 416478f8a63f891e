"""Periodic linear systems along an orbit: interpolation in phase, monodromy, periodic Lyapunov, ℓ1 bound.

The building blocks of docs/bounds.md#orbit-bound: a linearisation sampled at points of a
periodic orbit (``theta`` and stacked ``A, B, E_x, E_w``), evaluated at any phase
(:func:`sample_matrices`: Fourier series through the points, :func:`fourier_fit`, or linear
interpolation), its monodromy, a periodic discrete Lyapunov function and the exact ℓ1
(peak-to-peak) bound of the periodic system.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..errors import EicError


def interpolation_error(e_orb: np.ndarray) -> np.ndarray:
    """Estimated error of linear interpolation between successive orbit samples, per component.

    ``max |Δ²e| / 8`` (second differences over the period, cyclic): the bound ``h² max|e''| / 8``
    of linear interpolation with ``h² e''`` estimated by a second difference.

    Parameters
    ----------
    e_orb : (M, N) ndarray
        The orbit's errors over one period, in time order.
    """
    d2 = np.abs(np.roll(e_orb, -1, 0) - 2 * e_orb + np.roll(e_orb, 1, 0))
    d2 = d2[1:-1] if len(d2) > 2 else d2  # the wrap joins two ends at slightly different phases
    return np.max(d2, axis=0) / 8.0


def phase_interpolate(theta_s: np.ndarray, values: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Linear interpolation, periodic in the phase, of ``values`` sampled at ``theta_s``.

    Parameters
    ----------
    theta_s : (M,) ndarray
        Sample phases (any order, in ``[0, 2π)``).
    values : (M, ...) ndarray
        Values at the samples.
    theta : (K,) ndarray
        Phases to interpolate at.
    """
    order = np.argsort(theta_s)
    ts = np.asarray(theta_s, float)[order]
    vs = np.asarray(values)[order]
    ts = np.concatenate([ts[-1:] - 2 * np.pi, ts, ts[:1] + 2 * np.pi])
    vs = np.concatenate([vs[-1:], vs, vs[:1]])
    th = np.mod(np.asarray(theta, float), 2 * np.pi)
    j = np.clip(np.searchsorted(ts, th, side="right") - 1, 0, len(ts) - 2)
    a = (th - ts[j]) / (ts[j + 1] - ts[j])
    shape = (-1,) + (1,) * (vs.ndim - 1)
    return (1 - a).reshape(shape) * vs[j] + a.reshape(shape) * vs[j + 1]


def phase_bracket_max(theta_s: np.ndarray, values: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """At each phase of ``theta``, the larger of ``values`` at the two sample phases around it.

    Parameters
    ----------
    theta_s : (M,) ndarray
        Sample phases, increasing, in ``[0, 2π)``.
    values : (M, N) ndarray
        Values at the samples.
    theta : (K,) ndarray
        Phases.
    """
    ts = np.asarray(theta_s, float)
    vs = np.asarray(values)
    th = np.mod(np.asarray(theta, float), 2 * np.pi)
    j = np.searchsorted(ts, th, side="right") - 1  # -1: before the first sample (wraps)
    return np.maximum(vs[j % len(ts)], vs[(j + 1) % len(ts)])


_KEYS = ("A", "B", "E_x", "E_w")


def fourier_fit(lin: dict, harmonics: Optional[int] = None) -> dict:
    """Fourier series in the phase of the linearisation's matrices (least squares on the points).

    ``A(θ) ≈ C_0 + Σ_h (C_h cos hθ + S_h sin hθ)``, the same for ``B, E_x, E_w``; the orbit is
    smooth and periodic in ``θ``, so the series converges far faster than linear
    interpolation between the points (docs/bounds.md#orbit-bound).

    Parameters
    ----------
    lin : dict
        :func:`orbit_linearisation`.
    harmonics : int, optional
        Harmonics kept (default ``(points − 1) // 2``: interpolation).

    Returns
    -------
    dict
        ``lin`` with ``fourier`` (coefficients per key) and ``harmonics`` added.
    """
    th = np.asarray(lin["theta"], float)
    H = (len(th) - 1) // 2 if harmonics is None else int(min(harmonics, (len(th) - 1) // 2))
    F = _fourier_basis(th, H)
    coef = {}
    for key in _KEYS:
        V = np.asarray(lin[key])
        coef[key] = np.linalg.lstsq(F, V.reshape(len(th), -1), rcond=None)[0]
    out = dict(lin)
    out["fourier"], out["harmonics"] = coef, H
    return out


def _fourier_basis(theta: np.ndarray, H: int) -> np.ndarray:
    cols = [np.ones_like(theta)]
    for h in range(1, H + 1):
        cols += [np.cos(h * theta), np.sin(h * theta)]
    return np.column_stack(cols)


def uniform_table(lin: dict, points: int) -> dict:
    """The linearisation tabulated on ``points`` phases evenly over the period (fast look-up).

    :func:`sample_matrices` then interpolates linearly between neighbouring table phases by
    index (no search); with a table much finer than the linearisation points, of a
    :func:`fourier_fit`, this is the Fourier series to ``O((2π/points)²)``.

    Parameters
    ----------
    lin : dict
        A linearisation (usually with :func:`fourier_fit`'s coefficients).
    points : int
        Table size.
    """
    grid = np.arange(int(points)) * (2 * np.pi / int(points))
    out = sample_matrices(lin, grid)
    out["theta"] = grid
    out["grid_step"] = 2 * np.pi / int(points)
    return out


def sample_matrices(lin: dict, theta: np.ndarray) -> dict:
    """The linearisation at the phases ``theta``: its Fourier series if fitted, else linear interpolation.

    Parameters
    ----------
    lin : dict
        :func:`orbit_linearisation` (or any dict of ``theta`` and stacked matrices), optionally
        with :func:`fourier_fit`'s coefficients.
    theta : (K,) ndarray
        Phases.
    """
    if "grid_step" in lin:  # uniform table: linear interpolation by index
        x = np.mod(np.asarray(theta, float), 2 * np.pi) / lin["grid_step"]
        G = len(lin["theta"])
        j = np.floor(x).astype(int) % G
        a = x - np.floor(x)
        out = {}
        for key in _KEYS:
            V = lin[key]
            shape = (-1,) + (1,) * (V.ndim - 1)
            out[key] = (1 - a).reshape(shape) * V[j] + a.reshape(shape) * V[(j + 1) % G]
        return out
    if "fourier" in lin:
        F = _fourier_basis(np.asarray(theta, float), lin["harmonics"])
        return {key: (F @ lin["fourier"][key]).reshape((len(F),) + np.asarray(lin[key]).shape[1:]) for key in _KEYS}
    return {key: phase_interpolate(lin["theta"], lin[key], theta) for key in _KEYS}


def monodromy(A_seq: np.ndarray) -> np.ndarray:
    """``Φ = A_{M−1} ⋯ A_1 A_0``: the deviation's map over one period.

    Parameters
    ----------
    A_seq : (M, k, k) ndarray
        The sampled ``A_k`` over one period, in time order.
    """
    Phi = np.eye(A_seq.shape[1])
    for A in A_seq:
        Phi = A @ Phi
    return Phi


def periodic_lyapunov(A_seq: np.ndarray, Q: Optional[np.ndarray] = None) -> np.ndarray:
    """The periodic solution ``P_k = A_kᵀ P_{k+1} A_k + Q``, ``P_M = P_0`` (``k = 0 … M−1``).

    Lifted: ``P_0 = Φᵀ P_0 Φ + Σ_k Ψ_kᵀ Q Ψ_k`` (``Ψ_k = A_{k−1} ⋯ A_0``, ``Φ = Ψ_M``) is a
    discrete Lyapunov equation, solved by Drake's ``RealDiscreteLyapunovEquation``; the
    other ``P_k`` follow backwards from ``P_M = P_0``. Positive definite iff the monodromy is
    stable; ``V_k(δx) = δxᵀ P_k δx`` decreases by ``δxᵀ Q δx`` along every step.

    Parameters
    ----------
    A_seq : (M, k, k) ndarray
        ``A_k`` over one period.
    Q : (k, k) ndarray, optional
        Positive definite weight (default identity).

    Returns
    -------
    (M + 1, k, k) ndarray
        ``P_0 … P_M`` (``P_M = P_0``).

    Raises
    ------
    EicError
        If the monodromy is not stable.
    """
    from pydrake.math import RealDiscreteLyapunovEquation

    M, k = A_seq.shape[0], A_seq.shape[1]
    Q = np.eye(k) if Q is None else np.asarray(Q, float)
    Psi = np.eye(k)
    Qt = np.zeros((k, k))
    for A in A_seq:
        Qt += Psi.T @ Q @ Psi
        Psi = A @ Psi
    rho = float(np.max(np.abs(np.linalg.eigvals(Psi))))
    if not rho < 1.0:
        raise EicError(f"the orbit is not stable (monodromy spectral radius {rho:.6g}): no bound")
    P0 = RealDiscreteLyapunovEquation(Psi, 0.5 * (Qt + Qt.T))
    P = np.zeros((M + 1, k, k))
    P[M] = 0.5 * (P0 + P0.T)
    for m in range(M - 1, -1, -1):
        P[m] = A_seq[m].T @ P[m + 1] @ A_seq[m] + Q
        P[m] = 0.5 * (P[m] + P[m].T)
    return P


def periodic_l1_bound(lin: dict, theta_out: np.ndarray, step: float, W: np.ndarray, monodromy_radius: float,
                      n_noise: int = 0, tol: float = 1e-6, max_steps: int = 200000) -> dict:
    """ℓ1 bound of the periodic deviation system at output phases, and the noise's ℓ2 gains.

    For the error logged at a sample of phase ``θ`` (the update before it at ``θ − ω0 T``),
    ``|δe_j| ≤ Σ_i Σ_c |h_jc(θ, i)| W_c`` with ``h(θ, 0) = E_w(θ − s)`` and
    ``h(θ, i) = E_x(θ − s) A(θ − 2s) ⋯ A(θ − i s) B(θ − (i + 1) s)``, ``s = ω0 T`` the
    phase step; summed backwards for all output phases at once until a step's terms are
    below ``tol`` of the sum for 50 steps, the tail bounded by the last terms continued
    geometrically at the monodromy's average rate per step, ``ρ(Φ_P)^{s/2π}`` (as
    :func:`~eic_drake.analysis.bound.l1_bound` does with the spectral radius).

    Parameters
    ----------
    lin : dict
        :func:`orbit_linearisation`.
    theta_out : (K,) ndarray
        Phases of the outputs.
    step : float
        Phase advance per control period, ``ω0 T``.
    W : (c,) ndarray
        Channel bounds (worst case).
    monodromy_radius : float
        Spectral radius of the monodromy over one period (< 1).
    n_noise : int
        The last ``n_noise`` channels also get their ℓ2 gain (``l2``, K × N).
    tol : float
        Relative size of the terms at which the sum stops.
    max_steps : int
        Longest impulse response summed.

    Returns
    -------
    dict
        ``b`` (K × N), ``l2`` (K × N, noise channels), ``steps``, ``tail``.
    """
    W = np.asarray(W, float)
    th = np.asarray(theta_out, float) - step
    mats = sample_matrices(lin, th)
    b = np.abs(mats["E_w"]) @ W
    sq = np.sum(mats["E_w"][:, :, -n_noise:] ** 2, axis=2) if n_noise else np.zeros_like(b)
    L = mats["E_x"]  # (K, N, k)
    quiet, steps, last = 0, 0, None
    period = 2 * np.pi / step
    for steps in range(1, max_steps + 1):
        th = th - step
        m = sample_matrices(lin, th)
        G = L @ m["B"]  # (K, N, c)
        term = np.abs(G) @ W
        b += term
        if n_noise:
            sq += np.sum(G[:, :, -n_noise:] ** 2, axis=2)
        L = L @ m["A"]
        s = float(term.max())
        quiet = quiet + 1 if s <= tol * max(float(b.max()), 1e-300) else 0
        if quiet >= 50:
            last = term
            break
    if last is None:
        raise EicError("the periodic impulse response did not decay within max_steps")
    # Tail: the last terms continued geometrically at the monodromy's average rate per step.
    rho = float(monodromy_radius)
    if not rho < 1.0:
        raise EicError(f"the orbit is not stable (monodromy spectral radius {rho:.6g})")
    r = rho ** (1.0 / period)
    tail = last * r / (1.0 - r)
    return {"b": b + tail, "l2": np.sqrt(sq), "steps": steps, "tail": float(tail.max())}


def fundamental_frequency(terms, tol: float = 1e-9) -> float:
    """The reference's fundamental ``ω0`` (every term's frequency an integer multiple), or 0 if none.

    Parameters
    ----------
    terms : list of (k, 3) array_like
        ``[A, ω, φ]`` per term and actuated coordinate.
    tol : float
        Relative tolerance of the integer ratios.
    """
    ws = sorted({float(w) for tt in terms for _, w, _ in np.asarray(tt, float).reshape(-1, 3) if w > 0})
    if not ws:
        return 0.0
    for div in range(1, 65):  # ω0 = ω_min / div
        w0 = ws[0] / div
        if all(abs(w / w0 - round(w / w0)) < tol * w / w0 for w in ws):
            return w0
    return 0.0
