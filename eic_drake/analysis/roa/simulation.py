"""Checks by simulation of the sampled loop from the certificate boundary, ray basins (docs/bounds.md#region-of-attraction)."""

from __future__ import annotations

import math
import time

import numpy as np
import pydrake.symbolic as sym

from ...errors import ConfigurationError, ModelError
from .series import SOLVERS, _quadratic
from .loop import LoopSpecification, PolynomialLoop, polynomial_closed_loop
from .certificate import Certificate, _Balanced


# ----------------------------------------------------------------------------- simulation

class LoopSimulator:
    """The actual sampled closed loop (``furuta-eic`` with gap ``none``) from chosen states.

    Builds the experiment once per rate and runs :func:`~eic_drake.simulation.simulate`
    (Drake ``Simulator``, the library's blocks: encoders, estimator, controller,
    saturation, motor, plant) from each initial state.

    Parameters
    ----------
    spec : LoopSpecification
    rate : float
        Control rate (Hz) of the sampled loop.
    duration : float
        Simulated seconds per run.
    """

    def __init__(self, spec: LoopSpecification, rate: float, duration: float = 5.0):
        from ...experiment import get_experiment
        from ...scenario import apply_overrides

        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"check rate must be positive, got {rate}")
        if not (np.isfinite(duration) and duration > 0):
            raise ConfigurationError(f"check duration must be positive, got {duration}")
        self.spec = spec
        self.rate = float(rate)
        self.duration = float(duration)
        scenario = apply_overrides(spec.scenario, {"rate": float(rate), "start_at_reference_velocity": False,
                                                   "initial_state": {}, "initial_velocity": {}})
        self.scenario = scenario
        self.setup = get_experiment(spec.name).build(scenario)
        self.coords = spec.model.coordinates

    def run(self, x0) -> dict:
        """Simulate from controller-coordinate state ``x0``; ``converged``, final state, max |u|.

        Parameters
        ----------
        x0 : (4,) array_like
            Initial state (controller coordinates).
        """
        from ...simulation import simulate

        c = self.coords
        x0 = np.asarray(x0, float)
        q0, v0 = c.to_plant(x0[:2]), c.to_plant(x0[2:])
        log = simulate(self.setup.loop, self.duration, q0, v0, unactuated_bound=self.setup.unactuated_bound,
                       actuated_bound=self.setup.actuated_bound)
        N = 2
        xT = np.concatenate([c.to_model(log.state[-1, :N]), c.to_model(log.state[-1, N:])])
        return {"status": log.status, "final_state": xT, "final_norm": float(np.linalg.norm(xT)),
                "max_abs_u": float(np.max(np.abs(log.u))) if len(log.u) else 0.0,
                "saturated": bool(np.any(np.abs(log.u) >= self.setup.loop.input_limit * (1 - 1e-9))),
                "reason": log.reason}

    def converges(self, x0, cert: Certificate, tolerance: float = 1e-3) -> tuple:
        """``(converged, run)``: status ok and ``V(x(T)) ≤ tolerance · ρ``.

        Parameters
        ----------
        x0 : (4,) array_like
            Initial state (controller coordinates).
        cert : Certificate
            Defines ``V`` and ``ρ``.
        tolerance : float
            Final ``V`` must be below ``tolerance · ρ``.
        """
        r = self.run(x0)
        ok = r["status"] == "ok" and float(cert.V(r["final_state"])[0]) <= tolerance * cert.rho
        return ok, r


def boundary_check(sim: LoopSimulator, cert: Certificate, count: int = 16, seed: int = 0) -> dict:
    """Simulate the actual loop from ``count`` seeded states on ``V = ρ``: all must converge.

    Parameters
    ----------
    sim : LoopSimulator
        The actual sampled loop.
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    count : int
        Number of samples.
    seed : int
        Seed of the samples.

    Returns
    -------
    dict
        ``rate``, ``converged``, ``count``, ``max_abs_u``, ``saturated_runs``, ``max_final_norm``,
        ``failures`` (states that did not converge), ``wall_s``.
    """
    start = time.perf_counter()
    X = cert.boundary_samples(count, seed)
    ok, umax, sat, worst, failures = 0, 0.0, 0, 0.0, []
    for x in X:
        conv, r = sim.converges(x, cert)
        ok += int(conv)
        umax = max(umax, r["max_abs_u"])
        sat += int(r["saturated"])
        worst = max(worst, r["final_norm"])
        if not conv:
            failures.append({"state": x.tolist(), "status": r["status"], "reason": r["reason"]})
    return {"rate": sim.rate, "converged": ok, "count": int(count), "max_abs_u": umax, "saturated_runs": sat,
            "max_final_norm": worst, "failures": failures, "wall_s": time.perf_counter() - start}


def default_rays(cert: Certificate, count: int = 4, seed: int = 0) -> list:
    """Directions for :func:`ray_basin`: pure pendulum tilt, pure arm offset, then seeded random.

    Parameters
    ----------
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    count : int
        Number of directions.
    seed : int
        Seed of the random ones.
    """
    names = cert.state_names
    rays = [("tilt " + names[1], np.eye(4)[1]), ("offset " + names[0], np.eye(4)[0])]
    rng = np.random.default_rng([seed, 6161])
    k = 0
    while len(rays) < count:
        d = rng.normal(size=4)
        rays.append((f"random {k}", d / np.linalg.norm(d)))
        k += 1
    return rays[:count]


def ray_basin(sim: LoopSimulator, cert: Certificate, direction, max_scale: float = 64.0,
              steps: int = 7) -> dict:
    """How far beyond the certified boundary the actual loop still converges along a ray.

    Along ``x = s · x_b`` (``x_b`` the boundary point in ``direction``), doubles ``s`` until
    a run fails (up to ``max_scale``), then bisects (``steps`` runs in all at most beyond
    the doubling). Returns ``scale`` (largest converging multiple found), ``point``.

    Parameters
    ----------
    sim : LoopSimulator
        The actual sampled loop.
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    direction : (4,) array_like
        The ray's direction.
    max_scale : float
        Largest multiple of the boundary point tried.
    steps : int
        Bisection runs after the doubling.
    """
    xb = cert.ray_point(direction)
    lo, hi = 1.0, None
    conv, _ = sim.converges(xb, cert)
    if not conv:
        return {"boundary": xb.tolist(), "scale": 0.0, "converged_at_boundary": False}
    s = 2.0
    while s <= max_scale:
        conv, _ = sim.converges(s * xb, cert)
        if conv:
            lo = s
            s *= 2.0
        else:
            hi = s
            break
    if hi is not None:
        for _ in range(steps):
            mid = math.sqrt(lo * hi)
            conv, _ = sim.converges(mid * xb, cert)
            if conv:
                lo = mid
            else:
                hi = mid
            if hi / lo < 1.05:
                break
    return {"boundary": xb.tolist(), "scale": float(lo), "bracket": [float(lo), None if hi is None else float(hi)],
            "converged_at_boundary": True, "point": (lo * xb).tolist()}


def polynomial_ray_basin(loop: PolynomialLoop, cert: Certificate, direction, max_scale: float = 64.0,
                         duration: float = 10.0) -> float:
    """The same ray search for the polynomial loop itself (``SymbolicVectorSystem``, Drake ``Simulator``).

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    direction : (4,) array_like
        The ray's direction.
    max_scale : float
        Largest multiple of the boundary point tried.
    duration : float
        Simulated seconds per run.
    """
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import SymbolicVectorSystem

    system = SymbolicVectorSystem(state=loop.variables, dynamics=loop.expressions())
    xb = cert.ray_point(direction)

    def converges(s):
        ctx = system.CreateDefaultContext()
        ctx.SetContinuousState(s * xb)
        simulator = Simulator(system, ctx)

        def monitor(c):
            from pydrake.systems.framework import EventStatus
            xv = c.get_continuous_state_vector().CopyToVector()
            if not np.all(np.isfinite(xv)) or np.abs(xv).max() > 1e3:
                return EventStatus.ReachedTermination(system, "diverged")
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
        try:
            simulator.AdvanceTo(duration)
        except RuntimeError:
            return False
        xv = ctx.get_continuous_state_vector().CopyToVector()
        return bool(np.all(np.isfinite(xv)) and float(cert.V(xv)[0]) <= 1e-3 * cert.rho)

    if not converges(1.0):
        return 0.0
    lo, hi, s = 1.0, None, 2.0
    while s <= max_scale:
        if converges(s):
            lo, s = s, 2 * s
        else:
            hi = s
            break
    if hi is not None:
        while hi / lo > 1.02:
            mid = math.sqrt(lo * hi)
            if converges(mid):
                lo = mid
            else:
                hi = mid
    return float(lo)


def drake_region_of_attraction(loop: PolynomialLoop, P: np.ndarray, solver: str = "clarabel") -> dict:
    """Drake's ``RegionOfAttraction`` for the candidate ``xᵀPx``, on the balanced system.

    Drake searches the largest level of the given candidate with its own multiplier
    choice (``λ`` of degree ``deg V̇``). A failure inside Drake (a check can surface as
    ``SystemExit``, docs/drake-notes.md) is reported as :class:`ModelError`.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    P : (4, 4) ndarray
        The candidate ``V = xᵀPx``.
    solver : str
        SDP solver (``clarabel``, ``scs``, ``csdp``).

    Returns
    -------
    dict
        ``rho`` (level of ``xᵀPx``), ``seconds``, ``solver``.
    """
    from pydrake.systems.analysis import RegionOfAttraction, RegionOfAttractionOptions
    from pydrake.systems.primitives import SymbolicVectorSystem

    if solver not in SOLVERS:
        raise ConfigurationError(f"unknown SDP solver '{solver}': use one of {', '.join(SOLVERS)}")
    z = np.array([sym.Variable(f"x{i}") for i in range(4)])
    b = _Balanced(loop, P, z)
    system = SymbolicVectorSystem(state=z, dynamics=[p.ToExpression() for p in b.f])
    context = system.CreateDefaultContext()
    context.SetContinuousState(np.zeros(4))
    options = RegionOfAttractionOptions()
    options.lyapunov_candidate = _quadratic(z)
    options.state_variables = z
    options.solver_id = SOLVERS[solver]().solver_id()
    start = time.perf_counter()
    try:
        V = RegionOfAttraction(system, context, options)
    except (RuntimeError, SystemExit) as exc:  # Drake checks can surface as SystemExit
        raise ModelError(f"Drake RegionOfAttraction failed: {str(exc).splitlines()[0] if str(exc) else exc}") \
            from None
    seconds = time.perf_counter() - start
    # V = zᵀz / ρ: read ρ from the coefficient of z0².
    coef = sym.Polynomial(V, sym.Variables(z)).monomial_to_coefficient_map()
    c00 = [float(c.Evaluate()) for m, c in coef.items() if m.total_degree() == 2 and m.degree(z[0]) == 2][0]
    return {"rho": 1.0 / c00, "seconds": seconds, "solver": solver}
