"""A certified bound linearised along the periodic orbit (docs/bounds.md#orbit-bound).

With a periodic reference (every frequency a multiple of ``ω0``, period ``P = 2π/ω0``) the
deterministic *true* loop — the robot with the seed's parameter errors (so the model error
is inside it), the controller with its model, viscous friction and delay; Coulomb friction,
quantisation, noise and any push off — settles to a periodic orbit: its state just before
the control update at ``t_k`` is a function of the reference's phase, ``x_k = X(θ_k)``,
``θ_k = ω0 k T mod 2π``. The run's error is split as

    e(k) = e_orb(θ_k) + δe(k),

- ``e_orb``: the orbit's error, **computed** (:func:`periodic_orbit`: the deterministic loop
  from the run's initial state for the settling time, then one period recorded, and one
  more to measure the closure ``‖e(θ) − e(θ + 2π)‖``);
- ``δe``: the deviation from the orbit driven by the disturbance channels (Coulomb friction,
  quantisation, noise; the same channels and bounds as docs/bounds.md#certified-bound),
  through the one-period map **linearised at samples of the orbit**
  (:func:`orbit_linearisation`):

      δx_{k+1} = A(θ_k) δx_k + B(θ_k) w_k,   δe_{k+1} = E_x(θ_k) δx_k + E_w(θ_k) w_k,

  with the matrices between the linearisation points given by their Fourier series in the
  phase (:func:`fourier_fit`; linear interpolation converges far slower, docs/bounds.md#orbit-bound).

The deviation is bounded by the exact ℓ1 bound of this periodic system at every phase
(:func:`periodic_l1_bound`), the noise through its Gaussian response at ``κ σ``; its
stability by the monodromy ``Φ_P = Π A(θ_k)`` over one period and a periodic discrete
Lyapunov function ``P_k = A_kᵀ P_{k+1} A_k + Q``, ``P_M = P_0``
(:func:`periodic_lyapunov`, Drake's ``RealDiscreteLyapunovEquation`` on the lifted system).
Then per sample and component

    |e_j(k)| ≤ |e_orb,j(θ_k)| + ε_j + b_j(θ_k),   radius = max over the steady window of ‖·‖₂,

``ε`` the orbit's closure plus its phase-interpolation error.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from ..errors import EicError
from .orbit import (MAX_PERIOD_SAMPLES, _orbit_setup, deterministic_errors_from_orbit,  # noqa: F401
                    orbit_applicable, periodic_orbit)
from .periodic import (fourier_fit, interpolation_error, monodromy, periodic_l1_bound, periodic_lyapunov,  # noqa: F401
                       phase_bracket_max, phase_interpolate, sample_matrices, uniform_table)
def orbit_linearisation(name: str, scenario, ch, orbit: dict, points: int = 64, eps: float = 1e-6) -> dict:
    """``A, B, E_x, E_w`` of the one-period map at ``points`` samples of the orbit, evenly in phase.

    Central differences of :class:`~eic_drake.analysis.model_error.TimedPeriodMap` (the true
    deterministic loop, exact BEM, tight integrator) at ``(x_k, t_k)``; the torque channels by
    a joint couple on the plant's force port (as :func:`~eic_drake.analysis.bound.loop_channels`),
    the encoder channels exactly from the estimator's filter.

    Parameters
    ----------
    name : str
        Experiment name.
    scenario : Scenario
        The deterministic true scenario (:func:`_orbit_setup`).
    ch : LoopChannels
        The linearisation at the upright (layout, ``error_of``).
    orbit : dict
        :func:`periodic_orbit`.
    points : int
        Linearisation points over one period.
    eps : float
        Relative central-difference step.

    Returns
    -------
    dict
        ``theta`` (M,), ``A`` (M, k, k), ``B`` (M, k, c), ``E_x`` (M, N, k), ``E_w`` (M, N, c).
    """
    from ..experiment import get_experiment
    from .bound import _encoder_channels, _group_offsets, joint_couple
    from .model_error import TimedPeriodMap

    loop = get_experiment(name).build(scenario).loop
    N = len(ch.error_names)
    pm = TimedPeriodMap(loop, N)
    layout, idx, error_of = pm.layout, ch.included, ch.error_of
    offsets = _group_offsets(layout)
    plant = loop.plant
    names = list(loop.partition.joint_names)
    force_port = plant.get_applied_spatial_force_input_port()
    plant_context = plant.GetMyMutableContextFromRoot(pm.context)
    M = len(orbit["k"]) - 1
    picks = np.unique(np.rint(np.linspace(0, M, points, endpoint=False)).astype(int))
    out = {"theta": [], "A": [], "B": [], "E_x": [], "E_w": []}
    for m in picks:
        x0, k = orbit["x"][m], int(orbit["k"][m])

        def central(fun, size, step):
            cx, ce = [], []
            for j in range(size):
                xp, xm = fun(j, step[j]), fun(j, -step[j])
                cx.append((xp[idx] - xm[idx]) / (2 * step[j]))
                ce.append((error_of(xp) - error_of(xm)) / (2 * step[j]))
            return np.array(cx).T.reshape(idx.size, size), np.array(ce).T.reshape(N, size)

        def perturb_state(j, h):
            x = x0.copy()
            x[idx[j]] += h
            return pm(x, k)

        def perturb_torque(j, h):
            layout.set(pm.context, x0)
            force_port.FixValue(plant_context, joint_couple(plant, plant_context, names[j], h))
            try:
                return pm(x0, k)
            finally:
                force_port.FixValue(plant_context, [])

        A, E_x = central(perturb_state, idx.size, eps * (1.0 + np.abs(x0[idx])))
        B_tau, E_tau = central(perturb_torque, N, np.full(N, 1e-4))
        B_enc, E_enc = _encoder_channels(loop, layout, offsets, A, E_x, idx)
        out["theta"].append(orbit["theta"][m])
        out["A"].append(A)
        out["B"].append(np.hstack([B_tau, B_enc]))
        out["E_x"].append(E_x)
        out["E_w"].append(np.hstack([E_tau, E_enc]))
    return {key: np.array(v) for key, v in out.items()}


def orbit_bound(result, ch, samples_lin: int = 64, kappa: float = 4.0, output_phases: int = 256) -> dict:
    """The bound of the module docstring for a finished run (the ``bound.orbit`` section).

    Parameters
    ----------
    result : RunResult
        A finished run with a periodic reference and no push.
    ch : LoopChannels
        The linearisation of the run's analysis scenario at the upright (layout, ``error_of``).
    samples_lin : int
        Linearisation points over one reference period.
    kappa : float
        Noise bound in standard deviations.
    output_phases : int
        Phases (evenly over the period) at which the deviation bound is computed; between
        two of them the larger is used.
    """
    from ..metrics import steady_mask
    from .bound import _two_sided_tail, channel_bounds, error_of_arrays
    from .periodic import fundamental_frequency

    start = time.perf_counter()
    scenario = result.scenario
    why = orbit_applicable(result)
    if why is not None:
        raise EicError(why)
    loop = result.setup.loop
    terms = [np.asarray(tt, float).reshape(-1, 3) for tt in loop.reference._terms]
    w0 = fundamental_frequency(terms)
    T = loop.period
    t = np.asarray(result.arrays["t"], float)
    mask = steady_mask(t, scenario.steady_window)
    if not mask.any():
        raise EicError("no steady samples: no bound")
    setup, s_true = _orbit_setup(result)
    orbit = periodic_orbit(setup, s_true, ch, w0)
    t_orbit = time.perf_counter() - start
    lin = fourier_fit(orbit_linearisation(result.name, s_true, ch, orbit, samples_lin))
    t_lin = time.perf_counter() - start - t_orbit
    # Monodromy and the periodic Lyapunov function over the orbit's samples (phase order of time).
    seq = sample_matrices(lin, orbit["theta"][:-1])["A"]
    Phi = monodromy(seq)
    rho_P = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    if not rho_P < 1.0:
        raise EicError(f"the orbit is not stable (monodromy spectral radius {rho_P:.6g})")
    P = periodic_lyapunov(seq)
    lyap_res = max(float(np.max(np.abs(seq[m].T @ P[m + 1] @ seq[m] + np.eye(seq.shape[1]) - P[m])))
                   for m in range(len(seq))) / float(np.max(np.abs(P)))  # relative to the largest entry
    P_eigs = np.array([np.linalg.eigvalsh(p) for p in P[:-1]])
    # Deviation bound at every orbit phase.
    gap = scenario.reality_gap()
    N = len(ch.error_names)
    W_worst, notes = channel_bounds(loop, gap, kappa)
    W = W_worst.copy()
    W[N:] -= kappa * gap.noise_std
    theta_o = orbit["theta"][:-1]
    theta_b = np.linspace(0.0, 2 * np.pi, min(len(theta_o), output_phases), endpoint=False)
    table = uniform_table(lin, max(4 * len(theta_o), 1024))  # the Fourier series on a fine grid (fast look-up)
    l1 = periodic_l1_bound(table, theta_b, w0 * T, W, rho_P, n_noise=N)
    b_phase = l1["b"] + kappa * gap.noise_std * l1["l2"]
    # Envelope at the run's samples: orbit error and deviation bound by phase.
    e_orb = orbit["e"][:-1]
    eps = orbit["closure"] + interpolation_error(e_orb)
    theta_run = np.mod(w0 * np.rint(t / T) * T, 2 * np.pi)
    e_orb_run = phase_interpolate(theta_o, e_orb, theta_run)
    b_run = phase_bracket_max(theta_b, b_phase, theta_run)
    env = np.abs(e_orb_run) + eps + b_run
    e = error_of_arrays(result.arrays)
    k = min(len(e), len(env))
    m = mask[:k]
    radius = float(np.linalg.norm(env[:k], axis=1)[m].max())
    e_norm = np.linalg.norm(e[:k], axis=1)
    observed = float(e_norm[m].max())
    contained = np.all(np.abs(e[:k]) <= env[:k] * (1 + 1e-9), axis=1)
    assumptions = [
        f"periodic reference: fundamental {w0:g} rad/s, period {2 * np.pi / w0:.6g} s "
        f"({2 * np.pi / w0 / T:.1f} control periods); the deterministic true loop (robot with the seed's parameter "
        "errors, so the model error is inside it; Coulomb friction, quantisation, noise off) settles to an orbit "
        f"that is a function of the reference's phase: computed by simulating it for {orbit['settle']:g} s from the "
        f"run's initial state, then one period recorded; closure against the start of the next period "
        f"{float(np.max(orbit['closure'])):.2e} (added to the envelope)",
        "the orbit's error at the run's phases by linear interpolation between its samples; the interpolation "
        "error is estimated from second differences (added): a sampling argument",
        f"the one-period map linearised (central differences) at {len(lin['theta'])} points of the orbit, evenly "
        f"in phase, and between them its Fourier series in the phase ({lin['harmonics']} harmonics, through the "
        "points): a sampling argument, not a proof (docs/bounds.md#orbit-bound compares it with the "
        "linearisation at every sample)",
        f"the deviation from the orbit is first order (the disturbances' response is small): monodromy spectral "
        f"radius {rho_P:.3e} over one period; periodic Lyapunov function P_k > 0 (relative residual {lyap_res:.1e})",
        "the transient from the initial state has decayed by the steady window (the orbit contracts by the "
        "monodromy per period)",
        "Coulomb friction <= F_c on every joint and quantisation <= step/2 (exact, worst case in the l1 bound); "
        f"encoder noise white Gaussian, its filtered response within {kappa:g} standard deviations per component "
        f"(probability {_two_sided_tail(kappa):.1e} per sample of exceeding)",
        "no push",
    ]
    return {
        "available": True,
        "method": "orbit",
        "radius": radius,
        "ratio": radius / observed if observed > 0 else float("inf"),
        "observed_max": observed,
        "orbit_max": float(np.linalg.norm(e_orb, axis=1).max()),
        "orbit_period": float(2 * np.pi / w0),
        "samples_per_period": float(orbit["samples_per_period"]),
        "orbit_closure": [float(v) for v in orbit["closure"]],
        "interpolation_error": [float(v) for v in (eps - orbit["closure"])],
        "b_max": [float(v) for v in b_phase.max(axis=0)],
        "b_min": [float(v) for v in b_phase.min(axis=0)],
        "monodromy_spectral_radius": rho_P,
        "lyapunov_residual": lyap_res,
        "lyapunov_min_eigenvalue": float(P_eigs.min()),
        "lyapunov_max_eigenvalue": float(P_eigs.max()),
        "linearisation_points": int(len(lin["theta"])),
        "impulse_steps": int(l1["steps"]),
        "contained_fraction": float(np.mean(contained[m])),
        "inside_fraction": float(np.mean(e_norm[m] <= radius)),
        "assumptions": assumptions,
        "seconds": float(time.perf_counter() - start),
        "seconds_orbit": float(t_orbit),
        "seconds_linearisation": float(t_lin),
    }


def orbit_metrics(result) -> dict:
    """Metrics hook after the model-error bound: adds the orbit bound to ``bound``.

    Adds ``bound.orbit`` (:func:`orbit_bound`), ``bound.radius_orbit``, ``bound.ratio_orbit``,
    ``bound.orbit_period``, and the section's assumptions to ``bound.assumptions`` (prefixed
    "orbit bound"). When the orbit bound does not apply (no periodic reference, too long a
    period, a push, TVLQR, or a run shorter than the orbit's own simulation, the steady
    window plus 1.25 reference periods), it falls back: ``radius_orbit`` is the model-error bound's
    radius where that is available, else the certified bound's, and the section says so.
    Never raises.

    Parameters
    ----------
    result : RunResult
        A finished run whose metrics hold the ``bound`` section.
    """
    from ..experiment import get_experiment
    from .bound import analysis_copy, loop_channels

    from .periodic import fundamental_frequency

    bound = dict(result.metrics.get("bound") or {})
    if not bound.get("available"):
        return {}
    try:
        why = orbit_applicable(result)
        if why is not None:
            raise EicError(why)
        terms = [np.asarray(tt, float).reshape(-1, 3) for tt in result.setup.loop.reference._terms]
        P = 2 * np.pi / fundamental_frequency(terms)
        sc = result.scenario
        if float(sc.steady_window) + 1.25 * P > float(sc.duration) + 1e-9:
            # Cost: the orbit's simulation would be longer than the run (orbit_bound computes it on demand).
            raise EicError(f"run shorter than the orbit's simulation (steady window + 1.25 reference periods = "
                           f"{float(sc.steady_window) + 1.25 * P:.4g} s)")
        ch = loop_channels(get_experiment(result.name).build(analysis_copy(result.scenario)))
        ob = orbit_bound(result, ch)
    except Exception as exc:  # a run must finish even if the analysis fails
        reason = str(exc) if isinstance(exc, EicError) else f"{type(exc).__name__}: {exc}"
        me = bound.get("model_error") or {}
        if me.get("available"):
            ob = {"available": False, "method": "fallback: model-error bound", "reason": reason,
                  "radius": me["radius"], "ratio": me["ratio"],
                  "assumptions": [f"not available ({reason}): falls back to the model-error bound (radius_model_error)"]}
        else:
            ob = {"available": False, "method": "fallback: certified bound", "reason": reason,
                  "radius": bound.get("radius"), "ratio": bound.get("ratio"),
                  "assumptions": [f"not available ({reason}): falls back to the certified bound (radius; the "
                                  "deterministic loop simulated)"]}
    bound["orbit"] = ob
    bound["radius_orbit"] = ob.get("radius")
    bound["ratio_orbit"] = ob.get("ratio")
    bound["orbit_period"] = ob.get("orbit_period")
    bound["assumptions"] = list(bound.get("assumptions", [])) + [f"orbit bound (radius_orbit): {a}"
                                                                 for a in ob.get("assumptions", [])]
    return {"bound": bound}
