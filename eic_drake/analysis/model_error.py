"""A certified bound that covers the model error: nothing simulated (docs/bounds.md#model-error-bound).

The one-period map ``Φ`` of the *true* loop (the robot with the seed's parameter errors,
the controller with its nominal model) holds the model error exactly. With the reference
``ρ_k = [q_a^d; q̇_a^d; q̈_a^d](t_k)`` as an input,

    x_{k+1} = Φ(x_k, ρ_k) = x* + A δx_k + B_r ρ_k + r(x_k, ρ_k) + B w_k,
    e_{k+1} = e* + E_x δx_k + E_r ρ_k − [q_a^d(t_{k+1}); 0] + r_e(x_k, ρ_k) + E_w w_k,

- ``A, B, E_x, E_w``: :func:`~eic_drake.analysis.bound.loop_channels` (friction and encoder
  channels ``w``, bounded as in docs/bounds.md#certified-bound);
- ``B_r, E_r``: central differences of ``Φ`` in the reference, one probe reference at
  several sample times (:func:`reference_channels`);
- the reference is a known sum of sinusoids, so the linear part's steady response is
  analytic: per term ``ρ(t) = Im{ĉ e^{iωt}}``, ``X = (e^{iωT} I − A)⁻¹ B_r ĉ`` and
  ``e_lin(t_{k+1}) = Im{(E_x X + E_r ĉ − e^{iωT} ĉ_q) e^{iωkT}}`` (frequency response of
  the discrete map; the terms add);
- the nonlinear remainder ``r, r_e``: for a periodic reference (frequencies multiples of a
  fundamental ``ω0``) it is a function of the phase along the linear steady trajectory;
  sampled over one period and fitted by a Fourier series, its response goes through the
  same frequency response (``e_2``, :func:`periodic_remainder_response`). What is left,
  sampled again on the corrected trajectory, is written as a few main directions (SVD of
  the samples) with bounded amplitudes plus a small rest bounded per component, and enters
  through the exact ℓ1 bound (:func:`structured_remainder_bound`). When the correction does
  not shrink the remainder (or the reference is not periodic), the remainder at the linear
  points is bounded that way instead and ``e_2 = 0``.

Then per sample and component ``|e_j(k)| ≤ |e_lin,j(k) + e_2,j(k)| + b_rem,j + ε_e,j + b_j`` and the
radius is the largest ``‖·‖₂`` of that envelope over the steady window. What it assumes
(listed in ``bound.model_error.assumptions``): the remainder on the true trajectory is
within its sampled maximum on the linear one (a sampling argument, not a proof); the
disturbance channels as in the existing bound; no push (its response is not bounded here).
"""

from __future__ import annotations

import copy
from typing import Optional

import numpy as np
from pydrake.systems.analysis import Simulator

from ..errors import EicError
from .bound import LoopChannels, l1_bound
from .periodic import fundamental_frequency  # noqa: F401 (public here)


class TimedPeriodMap:
    """``Φ(x, t_k)``: the loop's state one period after ``x`` at ``t_k`` (the reference at ``t_k``).

    Like :class:`~eic_drake.analysis.linearize.PeriodMap`, at any sample time; the end of
    the period is the next event time as Drake computes it, ``(k + 1) T``.

    Parameters
    ----------
    loop : ClosedLoop
        The loop (its own context and simulator are created here).
    N : int
        Plant positions.
    """

    def __init__(self, loop, N: int):
        from .linearize import StateLayout
        self.loop = loop
        self.period = loop.period
        self.context = loop.create_context(np.zeros(N), np.zeros(N))
        loop.controller.use_exact_bem()
        self.layout = StateLayout(loop.diagram, self.context)
        self.simulator = Simulator(loop.diagram, self.context)
        integ = self.simulator.get_mutable_integrator()
        integ.set_maximum_step_size(self.period / 4)
        integ.request_initial_step_size_target(self.period / 8)
        integ.set_target_accuracy(1e-10)

    def __call__(self, x: np.ndarray, k: int = 0) -> np.ndarray:
        """The state one period after ``x`` at ``t_k = k T``.

        Parameters
        ----------
        x : ndarray
            Whole state.
        k : int
            Sample index.
        """
        self.context.SetTime(k * self.period)
        self.layout.set(self.context, x)
        self.simulator.Initialize()
        self.simulator.AdvanceTo((k + 1) * self.period)
        return self.layout.get(self.context)


def _reference_vector(terms_by_coordinate, n: int, t: float) -> np.ndarray:
    rho = np.zeros(3 * n)
    for j, terms in enumerate(terms_by_coordinate):
        for A, w, phi in terms:
            s, c = np.sin(w * t + phi), np.cos(w * t + phi)
            rho[j] += A * s
            rho[n + j] += A * w * c
            rho[2 * n + j] -= A * w * w * s
    return rho


def reference_channels(name: str, scenario, ch: LoopChannels, h: float = 1e-4) -> tuple:
    """``(B_r, E_r, names)``: ``∂Φ/∂ρ`` over the dynamic states and ``∂e/∂ρ``, by a probe reference.

    The loop is built twice, with the reference ``±h Σ_p sin(ω_jp t + φ_jp)`` on every
    actuated coordinate ``j`` (two terms each, frequencies distinct across coordinates),
    and ``Φ(x*, t_m)`` evaluated at ``6n`` sample times: the controller is time-invariant
    apart from the reference, so ``Φ(x*, t_m) − Φ(x*, t_m)|_{−h}`` is ``2 B_r ρ(t_m)`` to
    second order, and the ``ρ(t_m)`` span the ``3n`` reference entries (least squares).

    Parameters
    ----------
    name : str
        Experiment name.
    scenario : Scenario
        The analysis scenario of ``ch`` (zero reference).
    ch : LoopChannels
        The linearisation (with ``x_star``, ``included``, ``error_of``).
    h : float
        Probe amplitude.
    """
    from ..experiment import get_experiment
    idx, x_star = ch.included, ch.x_star
    base = get_experiment(name).build(scenario)
    part = base.loop.partition
    n, N = part.n, len(part.joint_names)
    actuated = list(part.actuated_names)
    probe = [[[1.0, 1.0 + 0.7 * j, 0.3 * j], [1.0, 2.3 + 0.9 * j, 1.1 + 0.5 * j]] for j in range(n)]
    ks = np.rint(np.arange(6 * n) * 0.29 / ch.period).astype(int)
    rho = np.array([_reference_vector([np.asarray(p) for p in probe], n, k * ch.period) for k in ks])  # (6n, 3n)
    outs = []
    for sign in (1.0, -1.0):
        s = copy.deepcopy(scenario)
        s.reference = {joint: [[sign * h * A, w, p] for A, w, p in probe[j]] for j, joint in enumerate(actuated)}
        s.validate()
        pm = TimedPeriodMap(get_experiment(name).build(s).loop, N)
        outs.append([pm(x_star, int(k)) for k in ks])
    dX = np.array([(a[idx] - b[idx]) / (2 * h) for a, b in zip(*outs)])           # (6n, k)
    dE = np.array([(ch.error_of(a) - ch.error_of(b)) / (2 * h) for a, b in zip(*outs)])
    if np.linalg.cond(rho) > 1e8:
        raise EicError("the probe reference does not span the reference entries")
    B_r = np.linalg.lstsq(rho, dX, rcond=None)[0].T
    E_r = np.linalg.lstsq(rho, dE, rcond=None)[0].T
    return B_r, E_r, actuated


def linear_reference_response(ch: LoopChannels, B_r, E_r, terms_by_coordinate, t: np.ndarray) -> tuple:
    """Steady linear response to the reference at the times ``t``: ``(e_lin, δx_lin)``.

    ``e_lin[k]`` is the error logged at ``t[k]`` (module docstring); ``δx_lin[k]`` the
    dynamic state at ``t[k]``.

    Parameters
    ----------
    ch : LoopChannels
        The linearisation.
    B_r, E_r : ndarray
        :func:`reference_channels`.
    terms_by_coordinate : list of (k, 3) array_like
        ``[A, ω, φ]`` per term and actuated coordinate.
    t : (K,) ndarray
        Sample times (multiples of the period).
    """
    n = len(terms_by_coordinate)
    N = ch.E_x.shape[0]
    T = ch.period
    k = np.rint(np.asarray(t) / T)
    e = np.zeros((len(k), N))
    dx = np.zeros((len(k), ch.A.shape[0]))
    I = np.eye(ch.A.shape[0])
    for j, terms in enumerate(terms_by_coordinate):
        for A, w, phi in terms:
            c = np.zeros(3 * n, complex)
            c[[j, n + j, 2 * n + j]] = A * np.exp(1j * phi) * np.array([1.0, 1j * w, -w * w])
            z = np.exp(1j * w * T)
            X = np.linalg.solve(z * I - ch.A, B_r @ c)
            cq = np.zeros(N, complex)
            cq[j] = c[j]
            Ehat = ch.E_x @ X + E_r @ c - z * cq
            phase = np.exp(1j * w * (k - 1)[:, None] * T)
            e += np.imag(Ehat[None, :] * phase)
            dx += np.imag(X[None, :] * np.exp(1j * w * k[:, None] * T))
    return e, dx


def remainder_samples(pm: "TimedPeriodMap", ch: LoopChannels, B_r, E_r, terms, samples_k, e_star,
                      dx_extra=None, r_fit=None, re_fit=None) -> tuple:
    """Sampled remainders ``(R_x, R_e)`` of the map at points ``x* + δx_lin(t_k) (+ δx_extra)``.

    ``R_x[m] = Φ(x_m, t_k) − (x* + A δx_m + B_r ρ_k) − r_fit[m]`` over the dynamic states and
    ``R_e[m]`` the same for the error rows before the reference is subtracted
    (``e* + E_x δx_m + E_r ρ_k + re_fit[m]``), with ``δx_m = δx_lin(t_k) + δx_extra[m]``.

    Parameters
    ----------
    pm : TimedPeriodMap
        ``Φ`` of the true loop with the run's reference.
    ch : LoopChannels
        The linearisation.
    B_r, E_r : ndarray
        :func:`reference_channels`.
    terms : list
        Reference terms per actuated coordinate.
    samples_k : sequence of int
        Sample indices ``k`` of the points.
    e_star : (N,) ndarray
        Error at the fixed point.
    dx_extra, r_fit, re_fit : ndarray, optional
        A state offset per sample and a modelled remainder (states, error rows) per sample.
    """
    idx, x_star = ch.included, ch.x_star
    N = ch.E_x.shape[0]
    n = len(terms)
    T = ch.period
    ks = np.asarray(samples_k, int)
    _, dx = linear_reference_response(ch, B_r, E_r, terms, ks * T)
    if dx_extra is not None:
        dx = dx + dx_extra
    R_x = np.zeros((len(ks), idx.size))
    R_e = np.zeros((len(ks), N))
    for row, k in enumerate(ks):
        x = x_star.copy()
        x[idx] += dx[row]
        rho = _reference_vector(terms, n, k * T)
        y = pm(x, int(k))
        # error_of gives [q_a; q_u − q_u^e] (the reference is subtracted outside): its model
        # e* + E_x δx + E_r ρ has no q_a^d term either.
        R_x[row] = y[idx] - (x_star[idx] + ch.A @ dx[row] + B_r @ rho)
        R_e[row] = ch.error_of(y) - (e_star + ch.E_x @ dx[row] + E_r @ rho)
    if r_fit is not None:
        R_x -= r_fit
    if re_fit is not None:
        R_e -= re_fit
    return R_x, R_e


def structured_remainder_bound(ch: LoopChannels, R_x: np.ndarray, directions: int = 3) -> tuple:
    """ℓ1 bound of the remainder's response: its main directions as channels, the rest per component.

    With the SVD of the sampled remainders ``R_x = U Σ Vᵀ``, the remainder is written
    ``r = V_p s + ρ``: ``V_p`` the first ``p`` right singular vectors, ``|s_i| ≤ max |R_x V_p|_i``
    and ``|ρ_c| ≤ max |R_x − R_x V_p V_pᵀ|_c`` over the samples. The ℓ1 bound of the
    channels ``V_p`` plus that of the full-state channel ``ρ`` bounds the response of every
    remainder sequence inside that set (a far smaller set than a box on every component).

    Parameters
    ----------
    ch : LoopChannels
        The linearisation.
    R_x : (K, k) ndarray
        Sampled remainders (:func:`remainder_bound`).
    directions : int
        ``p``.

    Returns
    -------
    b : (N,) ndarray
        Bound per error component.
    info : dict
        ``directions``, ``direction_bounds``, ``residual_max``.
    """
    k = ch.A.shape[0]
    N = ch.E_x.shape[0]
    p = int(min(directions, R_x.shape[0], k))
    _, _, Vt = np.linalg.svd(R_x, full_matrices=False)
    V = Vt[:p].T
    S = R_x @ V
    W_s = np.max(np.abs(S), axis=0)
    res = np.max(np.abs(R_x - S @ V.T), axis=0)
    main = LoopChannels(ch.A, V, ch.E_x, np.zeros((N, p)), [f"remainder_direction[{i}]" for i in range(p)],
                        ch.error_names, ch.period, ch.fixed_point_residual)
    full = LoopChannels(ch.A, np.eye(k), ch.E_x, np.zeros((N, k)), [f"remainder[{i}]" for i in range(k)],
                        ch.error_names, ch.period, ch.fixed_point_residual)
    b = l1_bound(main, W_s)["b"] + l1_bound(full, res)["b"]
    return b, {"directions": p, "direction_bounds": [float(v) for v in W_s], "residual_max": float(res.max())}


def _fourier_design(theta: np.ndarray, H: int) -> np.ndarray:
    cols = [np.ones_like(theta)]
    for h in range(1, H + 1):
        cols += [np.cos(h * theta), np.sin(h * theta)]
    return np.column_stack(cols)


def periodic_remainder_response(ch: LoopChannels, R_x, R_e, theta, w0: float, t, H: int = 12) -> tuple:
    """Steady response ``(e_2, δx_2)`` at times ``t`` to a remainder that is periodic in the phase ``θ = ω0 t``.

    The sampled remainders ``R_x`` (states) and ``R_e`` (error rows) are fitted by a Fourier
    series of ``H`` harmonics in ``θ`` (least squares), and each harmonic ``ĉ e^{ihω0 t}``
    goes through the discrete map's frequency response, ``X_h = (e^{ihω0 T} I − A)⁻¹ ĉ_h``
    (``h = 0``: ``(I − A)⁻¹ c_0``); ``e_2(t_{k+1}) = E_x δx_2(t_k) + r_e(t_k)``.

    Parameters
    ----------
    ch : LoopChannels
        The linearisation.
    R_x : (M, k) ndarray
        Sampled state remainders.
    R_e : (M, N) ndarray
        Sampled error-row remainders.
    theta : (M,) ndarray
        Phases of the samples.
    w0 : float
        Fundamental frequency (rad/s).
    t : (K,) ndarray
        Times (multiples of the period) of the output.
    H : int
        Harmonics.

    Returns
    -------
    e_2 : (K, N) ndarray
    dx_2 : (K, k) ndarray
    fit_residual : float
        Largest residual of the Fourier fit of ``R_x`` over the samples.
    """
    H = int(min(H, (len(theta) - 1) // 2))
    F = _fourier_design(np.asarray(theta, float), H)
    Cx = np.linalg.lstsq(F, R_x, rcond=None)[0]
    Ce = np.linalg.lstsq(F, R_e, rcond=None)[0]
    fit_residual = float(np.max(np.abs(F @ Cx - R_x)))
    T, I = ch.period, np.eye(ch.A.shape[0])
    k = np.rint(np.asarray(t, float) / T)
    X = [np.linalg.solve(I - ch.A, Cx[0])]
    for h in range(1, H + 1):  # a cos + b sin = Im{(b + i a) e^{ihθ}}
        X.append(np.linalg.solve(np.exp(1j * h * w0 * T) * I - ch.A, Cx[2 * h] + 1j * Cx[2 * h - 1]))

    def states(kk):
        out = np.tile(X[0], (len(kk), 1))
        for h in range(1, H + 1):
            out = out + np.imag(X[h][None, :] * np.exp(1j * h * w0 * kk[:, None] * T))
        return out

    def error_rows(kk):
        return _fourier_design(w0 * kk * T, H) @ Ce

    dx, dx_prev = states(k), states(k - 1)
    re_prev = error_rows(k - 1)
    e2 = dx_prev @ ch.E_x.T + re_prev
    return e2, dx, fit_residual


def model_error_bound(result, ch: LoopChannels, b_disturbance: np.ndarray, samples: int = 64) -> dict:
    """The bound of the module docstring for a finished run (the ``bound.model_error`` section).

    Parameters
    ----------
    result : RunResult
        A finished run (no push).
    ch : LoopChannels
        The linearisation of the run's analysis scenario (with ``x_star``).
    b_disturbance : (N,) ndarray
        ℓ1 (and noise) bound per component of the friction and encoder channels.
    samples : int
        Points of the linear steady trajectory where the remainder is evaluated.
    """
    import time

    from ..metrics import steady_mask
    from .bound import analysis_copy, deterministic_copy, error_of_arrays

    start = time.perf_counter()
    scenario = result.scenario
    if scenario.disturbance is not None:
        raise EicError("the model-error bound does not cover a push (its response is not bounded)")
    if ch.x_star is None:
        raise EicError("the linearisation has no operating point")
    name = result.name
    sc0 = analysis_copy(scenario)
    B_r, E_r, actuated = reference_channels(name, sc0, ch)
    loop = result.setup.loop
    terms = [np.asarray(tt, float).reshape(-1, 3) for tt in loop.reference._terms]
    t = np.asarray(result.arrays["t"], float)
    mask = steady_mask(t, scenario.steady_window)
    if not mask.any():
        raise EicError("no steady samples: no bound")
    e_star = ch.error_of(ch.x_star)
    e_lin, _ = linear_reference_response(ch, B_r, E_r, terms, t)
    e_lin = e_lin + e_star
    s_true = deterministic_copy(scenario)
    s_true.disturbance = None
    s_true.initial_state, s_true.initial_velocity = {}, {}
    s_true.validate()
    from ..experiment import get_experiment
    pm = TimedPeriodMap(get_experiment(name).build(s_true).loop, len(ch.error_names))
    k0 = int(np.rint(t[mask][0] / ch.period))
    w0 = fundamental_frequency(terms)
    if w0 > 0:  # the remainder is periodic in the phase ω0 t: its response is computed, the rest bounded
        steps = 2 * np.pi / w0 / ch.period
        picks = k0 + np.rint(np.arange(samples) * steps / samples).astype(int)
        R1_x, R1_e = remainder_samples(pm, ch, B_r, E_r, terms, picks, e_star)
        theta = w0 * picks * ch.period
        e_2, _, fit_residual = periodic_remainder_response(ch, R1_x, R1_e, theta, w0, t)
        _, dx2, _ = periodic_remainder_response(ch, R1_x, R1_e, theta, w0, picks * ch.period)
        H = int(min(12, (len(theta) - 1) // 2))
        F = _fourier_design(theta, H)
        r_fit = F @ np.linalg.lstsq(F, R1_x, rcond=None)[0]
        re_fit = F @ np.linalg.lstsq(F, R1_e, rcond=None)[0]
        R_x, R_e = remainder_samples(pm, ch, B_r, E_r, terms, picks, e_star, dx2, r_fit, re_fit)
        order = 2
        if not np.abs(R_x).max() < np.abs(R1_x).max():  # the correction does not shrink the remainder
            R_x, R_e, e_2, order = R1_x, R1_e, np.zeros_like(e_lin), 1
    else:
        ks = np.rint(t[mask] / ch.period).astype(int)
        picks = ks[np.linspace(0, len(ks) - 2, min(samples, len(ks) - 1)).astype(int)]
        R_x, R_e = remainder_samples(pm, ch, B_r, E_r, terms, picks, e_star)
        e_2, fit_residual, R1_x, order = np.zeros_like(e_lin), 0.0, R_x, 1
    eps_e = np.max(np.abs(R_e), axis=0)
    b_struct, info = structured_remainder_bound(ch, R_x)
    b_rem = b_struct + eps_e
    b_first, _ = structured_remainder_bound(ch, R1_x)
    env = np.abs(e_lin + e_2) + b_rem + b_disturbance
    env_first = np.abs(e_lin) + b_first + np.max(np.abs(R1_e), axis=0) + b_disturbance
    e = error_of_arrays(result.arrays)
    k = min(len(e), len(env))
    m = mask[:k]
    radius = float(np.linalg.norm(env[:k], axis=1)[m].max())
    radius_first = float(np.linalg.norm(env_first[:k], axis=1)[m].max())
    e_norm = np.linalg.norm(e[:k], axis=1)
    observed = float(e_norm[m].max())
    contained = np.all(np.abs(e[:k]) <= env[:k] * (1 + 1e-9), axis=1)
    assumptions = [
        "model error inside the map: the one-period map of the true loop (robot with the seed's parameter "
        "errors, controller with its nominal model) linearised at its fixed point",
        "reference response analytic: frequency response of the discrete map to the known sum of sinusoids",
        ("nonlinear remainder periodic in the reference's phase: its Fourier series (fitted on "
         f"{len(picks)} samples over one reference period) goes through the frequency response; what is left, "
         "sampled again on the corrected trajectory, " if order == 2 else
         f"nonlinear remainder, sampled at {len(picks)} points of the linear steady trajectory, ")
        + f"is taken to stay inside the set spanned by its samples ({info['directions']} main directions with "
        "their largest amplitudes, the rest per component): a sampling argument, not a proof; it enters "
        "through the exact l1 bound",
        "deviations from the computed trajectory (the disturbances' response) change the remainder only to "
        "first order (as in the disturbance bound)",
        "friction and encoder channels as in the disturbance bound",
        "no push; no simulation of the run",
    ]
    return {
        "available": True,
        "radius": radius,
        "ratio": radius / observed if observed > 0 else float("inf"),
        "observed_max": observed,
        "linear_max": float(np.linalg.norm(e_lin[:k], axis=1)[m].max()),
        "corrected_max": float(np.linalg.norm((e_lin + e_2)[:k], axis=1)[m].max()),
        "b_remainder": [float(v) for v in b_rem],
        "remainder_state_max": float(np.abs(R_x).max()),
        "remainder_directions": info,
        "order": order,
        "fundamental_frequency": float(w0),
        "first_order_remainder_state_max": float(np.abs(R1_x).max()),
        "fourier_fit_residual": float(fit_residual),
        "radius_first_order": radius_first,
        "ratio_first_order": radius_first / observed if observed > 0 else float("inf"),
        "remainder_samples": int(len(picks)),
        "contained_fraction": float(np.mean(contained[m])),
        "inside_fraction": float(np.mean(e_norm[m] <= radius)),
        "reference_coordinates": actuated,
        "assumptions": assumptions,
        "seconds": float(time.perf_counter() - start),
    }


def model_error_metrics(result) -> dict:
    """Metrics hook after :func:`~eic_drake.analysis.bound.bound_metrics`: adds the model-error bound to ``bound``.

    Adds ``bound.model_error`` (:func:`model_error_bound`, or why it is not available),
    ``bound.radius_model_error``, ``bound.ratio_model_error``, and the section's assumptions
    to ``bound.assumptions`` (prefixed "model-error bound"). Never raises.

    Parameters
    ----------
    result : RunResult
        A finished run whose metrics hold the ``bound`` section.
    """
    from ..controllers.eic import EicFamilyController
    from ..experiment import get_experiment
    from .bound import analysis_copy, loop_channels

    bound = dict(result.metrics.get("bound") or {})
    if not bound.get("available"):
        return {}
    ctrl = result.setup.loop.controller
    if not isinstance(ctrl, EicFamilyController):
        # The probe references need a law that sees the reference only through its input port
        # (the LQR's regulator feed-forward and the flat cascade are built from its terms).
        me = {"available": False, "reason": "covers the EIC family only (EIC, NEIC, PEIC)"}
    elif not getattr(ctrl.model, "plain", False):
        # Each probe rebuilds the loop, and a learned model would be rebuilt (trained) with it.
        me = {"available": False, "reason": "covers the URDF model only (a learned model is rebuilt by each probe)"}
    elif result.scenario.disturbance is not None:
        me = {"available": False, "reason": "the model-error bound does not cover a push (its response is not bounded)"}
    else:
        try:
            ch = loop_channels(get_experiment(result.name).build(analysis_copy(result.scenario)))
            me = model_error_bound(result, ch, np.asarray(bound["b"], float))
        except EicError as exc:
            me = {"available": False, "reason": str(exc)}
        except Exception as exc:  # a run must finish even if the analysis fails
            me = {"available": False, "reason": f"{type(exc).__name__}: {exc}"}
    bound["model_error"] = me
    bound["radius_model_error"] = me.get("radius")
    bound["ratio_model_error"] = me.get("ratio")
    if me.get("available"):
        bound["assumptions"] = list(bound.get("assumptions", [])) + [f"model-error bound (radius_model_error): {a}"
                                                                     for a in me["assumptions"]]
    return {"bound": bound}
