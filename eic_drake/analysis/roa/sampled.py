"""Region of attraction of the *sampled* loop: its one-period map (docs/bounds.md#sampled-roa).

The whole 400 Hz (or 200 Hz) loop — plant, friction, encoders, estimator, controller,
saturation, motor — is the map ``x_{k+1} = Φ(x_k)`` of
:class:`~eic_drake.analysis.linearize.PeriodMap` (noise, quantisation and Coulomb friction
off, parameter errors and viscous friction of the scenario's gap kept). With ``A = ∂Φ/∂x``
at the fixed point ``x*`` and ``P`` from Drake's ``RealDiscreteLyapunovEquation``
(``AᵀPA − P = −I``), ``V(x) = (x − x*)ᵀ P (x − x*)``.

Sampling argument, stated precisely: ``ρ`` is the largest level (bisection) at which every
one of ``samples`` states drawn uniformly on the level surface ``V = ρ'`` for each ``ρ' ≤ ρ``
tested, and ``samples`` states drawn uniformly inside ``{V ≤ ρ}``, satisfies the decrease
``V(Φ(x)) < V(x)`` of the *exact* nonlinear map. It is not a proof: by the scenario
argument, with ``M`` i.i.d. samples from the set all passing, the probability mass of
states in the set violating the decrease exceeds ``ε`` with probability at most
``(1 − ε)^M`` (reported as ``violation_mass_bound`` at 99.9 % confidence).

The radius along each coordinate axis is the distance to the boundary along that axis,
``r_i = (ρ / (e_iᵀ Eᵀ P E e_i))^½``, ``E`` the map from an initial plant state to the loop
state (the estimator started at it, as every run starts): the *minimum* of the set along
that direction, not its extent. Each ``±r_i e_i`` is then simulated with the full
continuous-time loop (Drake ``Simulator``) to check that it converges.
"""

from __future__ import annotations

import copy
from typing import Optional

import numpy as np
from pydrake.math import RealDiscreteLyapunovEquation

from ...errors import ConfigurationError, EicError


def _loop_state_map(loop, layout, idx, N, eps=1e-6):
    """``E``: included loop state per unit initial plant state (``create_context`` embedding)."""
    x0 = layout.get(loop.create_context(np.zeros(N), np.zeros(N)))[idx]
    E = np.zeros((idx.size, 2 * N))
    for j in range(2 * N):
        s = np.zeros(2 * N)
        s[j] = eps
        E[:, j] = (layout.get(loop.create_context(s[:N], s[N:]))[idx] - x0) / eps
    return E


def _ellipsoid_samples(L_inv_T, count, rng, surface):
    """Uniform samples on (or in) ``{δᵀPδ ≤ 1}``, ``P = L Lᵀ``."""
    k = L_inv_T.shape[0]
    z = rng.standard_normal((count, k))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    if not surface:
        z *= rng.random((count, 1)) ** (1.0 / k)
    return z @ L_inv_T.T


def sampled_roa(name: str = "furuta-eic", overrides: Optional[dict] = None, *, seed: Optional[int] = None,
                samples: int = 100, bisections: int = 8, check_duration: float = 5.0,
                rng_seed: int = 0) -> dict:
    """Region of attraction of an experiment's sampled loop (module docstring).

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict, optional
        Scenario overrides.
    seed : int, optional
        Seed of the parameter errors.
    samples : int
        Boundary and interior samples per tested level.
    bisections : int
        Bisection steps on ``log ρ``.
    check_duration : float
        Simulated seconds from each axis boundary point.
    rng_seed : int
        Seed of the sampled states.

    Returns
    -------
    dict
        ``rho``, ``axis_radius`` (per plant coordinate and velocity), ``axis_check``
        (simulation from ``±r_i e_i``), ``samples_checked``, ``violation_mass_bound``, ...
    """
    from ...experiment import get_experiment
    from ...simulation import simulate
    from ..linearize import PeriodMap, analysis_scenario, linearize, refine_fixed_point

    if samples < 10 or bisections < 1:
        raise ConfigurationError("sampled ROA needs samples >= 10 and bisections >= 1")
    scenario = analysis_scenario(name, overrides, seed)
    setup = get_experiment(name).build(scenario)
    loop = setup.loop
    names = list(loop.partition.joint_names)
    N = len(names)
    pm = PeriodMap(loop, np.zeros(N), np.zeros(N))
    x_star = pm.settle(6)
    idx = pm.layout.included
    # The exact fixed point: a residual of Φ(x*) − x*, through V, would dominate the
    # decrease at small levels.
    x_star = refine_fixed_point(pm, x_star, linearize(pm, x_star))
    A = linearize(pm, x_star)
    residual = float(np.linalg.norm(pm(x_star)[idx] - x_star[idx]))
    rho_A = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not rho_A < 1.0:
        raise EicError(f"sampled loop is not locally stable (spectral radius {rho_A:.5f}): no region of attraction")
    P = RealDiscreteLyapunovEquation(A, np.eye(A.shape[0]))
    P = 0.5 * (P + P.T)
    L = np.linalg.cholesky(P)
    L_inv_T = np.linalg.inv(L).T
    rng = np.random.default_rng(rng_seed)
    pm.simulator.get_mutable_integrator().set_target_accuracy(1e-7)  # checks need less than differences
    E = _loop_state_map(loop, pm.layout, idx, N)
    quads = np.array([float(E[:, j] @ P @ E[:, j]) for j in range(2 * N)])

    def V(d):
        return float(d @ P @ d)

    def decreases(delta) -> bool:
        x = x_star.copy()
        x[idx] += delta
        try:
            y = pm(x)
        except Exception:  # a state the loop cannot integrate is outside
            return False
        d1 = y[idx] - x_star[idx]
        return bool(np.all(np.isfinite(d1))) and V(d1) < V(delta)

    def level_ok(rho) -> bool:
        for surface in (True, False):
            for d in _ellipsoid_samples(L_inv_T, samples, rng, surface) * np.sqrt(rho):
                if not decreases(d):
                    return False
        return True

    # Bracket: grow until failure (or a cap), then bisect on log rho.
    # Start where the tightest axis radius is 5 mrad (or 5 mm).
    lo, hi = 0.0, float(np.max(quads[:N])) * 0.005 ** 2
    while level_ok(hi) and hi < 1e12:
        lo, hi = hi, hi * 4
    if lo == 0.0:
        raise EicError("no level passes the sampled decrease check (the linearisation's ellipsoid is too small)")
    for _ in range(bisections):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if level_ok(mid) else (lo, mid)
    rho = lo
    checked = 2 * samples
    labels = names + [f"d/dt {nm}" for nm in names]
    off = 0
    for system, kind, group, size in pm.layout.entries:
        if system is loop.plant and kind == "continuous":
            break
        off += size
    s_star = x_star[off:off + 2 * N]  # plant state at the fixed point (the leg sags a little)
    radii = {}
    checks = []
    for j, label in enumerate(labels):
        quad = quads[j]
        r = float(np.sqrt(rho / quad)) if quad > 0 else float("inf")
        radii[label] = r
        for sign in (1.0, -1.0):
            s = s_star.copy()
            s[j] += sign * r
            log = simulate(loop, check_duration, s[:N], s[N:], unactuated_bound=setup.unactuated_bound,
                           actuated_bound=setup.actuated_bound, bem_guess=setup.bem_guess,
                           label=f"{name} ROA axis check")
            final = np.abs(log.state[-1] - s_star) if len(log.state) else np.full(2 * N, np.inf)
            checks.append({"axis": label, "start": float(sign * r), "status": log.status,
                           "final_max_abs_state": float(final.max()),
                           "converged": bool(log.status == "ok" and final.max() < 0.05 * max(r, 1e-3) + 1e-3)})
    M = checked
    return {
        "experiment": name,
        "method": "sampled decrease of V = dx' P dx on the exact one-period map (not a proof)",
        "state_dimension": int(idx.size),
        "spectral_radius": rho_A,
        "fixed_point_residual": residual,
        "rho": float(rho),
        "failing_level": float(hi),
        "samples_checked": int(M),
        "violation_mass_bound": float(1 - 0.001 ** (1.0 / M)),
        "axis_radius": radii,
        "fixed_point_plant_state": [float(v) for v in s_star],
        "axis_check": checks,
        "all_axis_checks_converged": bool(all(c["converged"] for c in checks)),
        "scenario_overrides": copy.deepcopy(overrides) if overrides else {},
    }
