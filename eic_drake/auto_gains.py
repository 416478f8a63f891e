"""``gains: auto``: EIC gains designed from the robot's own linearised sampled loop.

For a robot nobody tuned (docs/robots.md#auto-gains). The time scale is the robot's own
falling rate ``λ`` at the upright (:func:`~eic_drake.operating_point.unstable_rate`), and
the gains are written in it::

    k_p1 = (c1 λ)²,  k_d1 = 2 ζ1 c1 λ,  k_p2 = (c2 λ)²,  k_d2 = 2 ζ2 c2 λ.

The design minimises the spectral radius ``ρ`` of the closed loop's one-period map
(:func:`~eic_drake.analysis.linearize.analyze_setup`: plant with the gap's parameter errors
and viscous friction, encoders, estimator, controller, holds) first over a grid of
``(c1, ζ1, c2, ζ2)``, then by Nelder–Mead in log space inside :func:`scaled_bounds`. The
result (gains, ``ρ``, ``λ``) is cached under ``$EIC_DRAKE_CACHE/auto_gains`` (default
``~/.cache/eic-drake/auto_gains``), keyed by the robot file, its description and every
scenario setting that the linearisation sees.
"""

import copy
import dataclasses
import hashlib
import itertools
import json
import os
from pathlib import Path

import numpy as np

from .operating_point import unstable_rate

#: Grid of the first design pass: tracking bandwidth c1 λ is slow (the acrobot's balance
#: needs k_p1 well below λ², docs/robots.md#auto-gains), balance bandwidth c2 λ fast and
#: well damped; (0.2, 2.2, 6.7, 3.3) is the shape that balances both Drake robots.
GRID = {"c1": (0.1, 0.2, 0.35), "z1": (0.8, 2.2), "c2": (2.5, 6.7), "z2": (1.0, 3.3)}
#: Version of the design (part of the cache key).
DESIGN_VERSION = 1


def scaled_bounds(rate: float) -> list:
    """Bounds of ``(k_p1, k_d1, k_p2, k_d2)`` scaled by the robot's falling rate ``λ`` (1/s).

    Parameters
    ----------
    rate : float
        ``λ`` (1/s); a robot that does not fall (``λ = 0``) uses ``λ = 1``.

    Returns
    -------
    list of (low, high)
        ``k_p1 ∈ [(0.02λ)², (2λ)²]``, ``k_d1 ∈ [0.02λ, 10λ]``, ``k_p2 ∈ [λ², (20λ)²]``,
        ``k_d2 ∈ [λ, 60λ]``.
    """
    lam = rate if rate > 1e-6 else 1.0
    return [((0.02 * lam) ** 2, (2 * lam) ** 2), (0.02 * lam, 10 * lam), (lam ** 2, (20 * lam) ** 2),
            (lam, 60 * lam)]


def gains_from_shape(lam: float, c1: float, z1: float, c2: float, z2: float) -> tuple:
    """``(k_p1, k_d1, k_p2, k_d2)`` of bandwidths ``c λ`` and damping ratios ``ζ``.

    Parameters
    ----------
    lam : float
        Falling rate (1/s).
    c1, z1 : float
        Tracking bandwidth factor and damping ratio.
    c2, z2 : float
        Balance bandwidth factor and damping ratio.
    """
    return ((c1 * lam) ** 2, 2 * z1 * c1 * lam, (c2 * lam) ** 2, 2 * z2 * c2 * lam)


def cache_dir() -> Path:
    """``$EIC_DRAKE_CACHE/auto_gains`` or ``~/.cache/eic-drake/auto_gains``."""
    root = os.environ.get("EIC_DRAKE_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "eic-drake"
    return base / "auto_gains"


def analysis_copy(scenario):
    """The scenario as linearised: no reference, push, noise, quantisation or Coulomb friction.

    Parameters
    ----------
    scenario : Scenario
        A resolved generic scenario.
    """
    s = copy.deepcopy(scenario)
    s.reference = {}
    s.disturbance = None
    s.initial_state = {}
    s.initial_velocity = {}
    s.gains_auto = False
    s.gap_options = dict(s.gap_options, noise_std=0.0, encoder_counts=0, coulomb_actuated=0.0,
                         coulomb_unactuated=0.0)
    return s


def _key(scenario, facts) -> str:
    from .robots import resolve_robot
    from .scenario import to_dict

    data = to_dict(analysis_copy(scenario))
    data.pop("gains", None)
    for k in ("duration", "steady_window", "seed_list"):
        data.pop(k, None)
    robot_path = resolve_robot(scenario.robot)[1]
    digest = hashlib.sha256(robot_path.read_bytes())
    source = facts["description"].source
    if source and Path(source).is_file():
        digest.update(Path(source).read_bytes())
    digest.update(json.dumps(data, sort_keys=True, default=str).encode())
    digest.update(str(DESIGN_VERSION).encode())
    return digest.hexdigest()[:16]


def design_gains(scenario, facts, build, use_cache: bool = True) -> dict:
    """Design ``(k_p1, k_d1, k_p2, k_d2)`` for a resolved scenario; cached.

    Parameters
    ----------
    scenario : Scenario
        Resolved (concrete robot facts), with ``gains_auto`` set.
    facts : dict
        ``plant``, ``partition``, ``upright``, ``description`` (from the generic resolver).
    build : callable
        ``build(scenario) -> Setup`` for a candidate (fixed gains).
    use_cache : bool
        Read and write the cache.

    Returns
    -------
    dict
        ``gains`` (4 floats), ``spectral_radius``, ``max_real_part`` (1/s),
        ``falling_rate`` ``λ`` (1/s), ``evaluations``, ``cached`` (bool), ``bounds``.
    """
    from scipy.optimize import minimize

    from .analysis.linearize import analyze_setup

    key = _key(scenario, facts)
    path = cache_dir() / f"{key}.json"
    if use_cache and path.is_file():
        try:
            report = json.loads(path.read_text())
            report["cached"] = True
            return report
        except (OSError, ValueError):
            pass
    lam = unstable_rate(facts["plant"], facts["partition"], facts["upright"])
    lam = lam if lam > 1e-6 else 1.0
    base = analysis_copy(scenario)
    bounds = scaled_bounds(lam)
    lo, hi = np.log([b[0] for b in bounds]), np.log([b[1] for b in bounds])
    count = [0]

    def rho(gains):
        count[0] += 1
        s = copy.deepcopy(base)
        s.gains.kp1, s.gains.kd1, s.gains.kp2, s.gains.kd2 = (float(g) for g in gains)
        try:
            report = analyze_setup(build(s))
        except Exception:  # noqa: BLE001 - an infeasible candidate is just bad
            return 10.0, None
        return float(report["spectral_radius"]), report

    best, best_rho = None, np.inf
    for c1, z1, c2, z2 in itertools.product(GRID["c1"], GRID["z1"], GRID["c2"], GRID["z2"]):
        g = np.clip(gains_from_shape(lam, c1, z1, c2, z2), np.exp(lo), np.exp(hi))
        r, _ = rho(g)
        if r < best_rho:
            best, best_rho = g, r

    def objective(z):
        return rho(np.exp(np.clip(z, lo, hi)))[0]

    res = minimize(objective, np.log(best), method="Nelder-Mead",
                   options={"maxfev": 40, "xatol": 1e-3, "fatol": 1e-5, "initial_simplex": None})
    if res.fun < best_rho:
        best = np.exp(np.clip(res.x, lo, hi))
    final_rho, final = rho(best)
    report = {"gains": [float(g) for g in best], "spectral_radius": final_rho,
              "max_real_part": float(final["max_real_part"]) if final else None,
              "falling_rate": float(lam), "evaluations": count[0], "bounds": [list(b) for b in bounds],
              "design": "grid + Nelder-Mead on the spectral radius (docs/robots.md#auto-gains)",
              "cached": False}
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(report, indent=2))
            tmp.replace(path)
        except OSError:
            pass
    return report


def scaled_bounds_for(scenario) -> list:
    """:func:`scaled_bounds` of a scenario's robot at its upright (``eic-drake tune``'s default).

    Parameters
    ----------
    scenario : Scenario
        Its ``robot``, ``description``, ``weld`` and ``upright``.
    """
    from .operating_point import upright_of
    from .robot_description import robot_weld
    from .robots import make_plant, partition_of

    plant = make_plant(scenario.robot, weld=robot_weld(scenario))
    part = partition_of(plant, source=scenario.robot)
    return scaled_bounds(unstable_rate(plant, part, upright_of(scenario, plant, part)))
