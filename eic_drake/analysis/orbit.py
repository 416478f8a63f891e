"""The periodic orbit of the deterministic loop under a periodic reference (docs/bounds.md#orbit-bound).

With a periodic reference the deterministic loop (Coulomb friction, quantisation, noise and
any push off) settles to an orbit whose state just before each control update is a function
of the reference's phase ``θ_k = ω0 k T mod 2π``. :func:`periodic_orbit` computes it by
simulating the loop for the settling time and recording one period (and part of the next,
for the closure); :func:`deterministic_errors_from_orbit` gives the deterministic loop's
error at a run's samples from it (the certified bound's ``e_nom`` without a whole-run
re-simulation).
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from ..errors import EicError
from .periodic import fundamental_frequency, interpolation_error, phase_interpolate

#: Longest reference period handled, in control samples (longer: fall back).
MAX_PERIOD_SAMPLES = 20000


def _orbit_setup(result):
    """The deterministic true loop of a run (no push) and its scenario."""
    from ..experiment import get_experiment
    from .scenario_copies import deterministic_copy

    s = deterministic_copy(result.scenario)
    s.disturbance = None
    s.validate()
    return get_experiment(result.name).build(s), s


def _reference_q(terms, n: int, t: np.ndarray) -> np.ndarray:
    """``q_a^d(t)`` (K × n) of a sum of sinusoids ``[A, ω, φ]`` per actuated coordinate."""
    t = np.asarray(t, float)
    q = np.zeros((len(t), n))
    for j, tt in enumerate(terms):
        for A, w, p in np.asarray(tt, float).reshape(-1, 3):
            q[:, j] += A * np.sin(w * t + p)
    return q


def periodic_orbit(setup, scenario, ch, w0: float, settle: Optional[float] = None,
                   closure_fraction: float = 0.25) -> dict:
    """The orbit of the deterministic loop: states and errors over one reference period.

    The loop (the run's integrator settings, from the run's initial state) is simulated for
    ``settle`` seconds (rounded up to whole control periods), then one reference period is
    recorded (the orbit) and ``closure_fraction`` of the next; that part gives the closure:
    the largest difference of the errors at equal phase (linear interpolation in phase).

    Parameters
    ----------
    setup : Setup
        The deterministic true loop (:func:`_orbit_setup`).
    scenario : Scenario
        Its scenario (for the integrator settings).
    ch : LoopChannels
        The linearisation at the upright (for ``error_of`` and the state layout).
    w0 : float
        Fundamental frequency of the reference (rad/s).
    settle : float, optional
        Settling time (default: the scenario's steady window, the run's own premise that the
        transient has decayed by then; the closure measures what is left).
    closure_fraction : float
        Part of the next period compared with the orbit.

    Returns
    -------
    dict
        ``k`` (sample indices of the recorded period), ``x`` (whole states), ``e`` (errors
        as logged at those samples), ``theta`` (phases), ``closure`` (per component),
        ``samples_per_period``.
    """
    from ..simulation import make_simulator
    from .linearize import StateLayout

    loop = setup.loop
    T = loop.period
    P = 2 * np.pi / w0
    M = int(np.ceil(P / T))
    if settle is None:
        settle = float(scenario.steady_window)
    k0 = int(np.ceil(settle / T))
    context = loop.create_context(np.asarray(setup.q0, float), np.asarray(setup.v0, float))
    if setup.bem_guess is not None:
        ctrl = loop.controller
        ctrl.initial_bem_guess(ctrl.GetMyMutableContextFromRoot(context), setup.bem_guess)
    layout = StateLayout(loop.diagram, context)
    if layout.size != ch.x_star.size:
        raise EicError("the true loop's state layout differs from the analysis loop's")
    sim = make_simulator(loop, context, scenario.simulator_config)
    sim.Initialize()
    sim.AdvanceTo(k0 * T)
    closure_samples = max(2, min(M + 1, int(np.ceil(closure_fraction * M))))
    xs = []
    for k in range(k0, k0 + M + 1 + closure_samples):
        if k > k0:
            sim.AdvanceTo(k * T)
        xs.append(layout.get(context))
    xs = np.array(xs)
    ks = np.arange(k0, k0 + M + 1 + closure_samples)
    terms = loop.reference._terms
    n = loop.partition.n
    qd = _reference_q(terms, n, ks * T)
    e = np.array([ch.error_of(x) for x in xs])
    e[:, :n] -= qd
    if not np.all(np.isfinite(e)) or np.max(np.abs(e)) > 10.0:
        raise EicError("the deterministic loop does not settle to an orbit (diverged)")
    theta = np.mod(w0 * ks * T, 2 * np.pi)
    first = slice(0, M + 1)
    # Closure: the second period against the first at equal phase.
    second = e[M + 1:M + 1 + closure_samples]
    interp = phase_interpolate(theta[first], e[first], theta[M + 1:M + 1 + closure_samples])
    closure = np.max(np.abs(second - interp), axis=0)
    return {"k": ks[first], "x": xs[first], "e": e[first], "theta": theta[first], "closure": closure,
            "samples_per_period": P / T, "settle": k0 * T}


def orbit_applicable(result) -> Optional[str]:
    """Why the orbit does not apply to a run (``None`` if it does).

    Parameters
    ----------
    result : RunResult
        A finished run.
    """
    if result.scenario.disturbance is not None:
        return "a push: the response is not periodic (the orbit does not cover it)"
    if getattr(result.setup.loop.controller, "feedforward", None) == "trajectory":
        return "time-varying controller (TVLQR)"
    loop = result.setup.loop
    w0 = fundamental_frequency([np.asarray(tt, float).reshape(-1, 3) for tt in loop.reference._terms])
    if w0 <= 0:
        return "the reference is not periodic"
    if 2 * np.pi / w0 / loop.period > MAX_PERIOD_SAMPLES:
        return f"the reference period ({2 * np.pi / w0:g} s) exceeds {MAX_PERIOD_SAMPLES} control periods"
    return None


def deterministic_errors_from_orbit(result, ch, closure_fraction: float = 0.25) -> Optional[dict]:
    """The deterministic loop's error at the run's samples, from its orbit instead of a whole re-simulation.

    The deterministic loop (:func:`~eic_drake.analysis.bound.deterministic_copy`, no push) is
    simulated from the run's initial state to the end of the steady window's first
    reference period (and ``closure_fraction`` of the next), exactly as the whole
    re-simulation would; later samples take the orbit's value at their phase. The
    difference to the re-simulation there is below the closure (the orbit contracts by the
    monodromy every period) plus the phase-interpolation error, returned as ``eps``, which
    the caller adds to the envelope. ``None`` when the orbit does not apply
    (:func:`orbit_applicable`) or the run is shorter than the orbit's simulation (then the
    re-simulation is cheaper).

    Parameters
    ----------
    result : RunResult
        A finished run.
    ch : LoopChannels
        The linearisation at the upright (layout, ``error_of``).
    closure_fraction : float
        Part of the next period simulated for the closure.

    Returns
    -------
    dict or None
        ``e`` (run samples × N), ``eps`` (N,), ``orbit`` (:func:`periodic_orbit`), ``seconds``.
    """
    if orbit_applicable(result) is not None:
        return None
    start = time.perf_counter()
    loop = result.setup.loop
    w0 = fundamental_frequency([np.asarray(tt, float).reshape(-1, 3) for tt in loop.reference._terms])
    P = 2 * np.pi / w0
    sw = float(result.scenario.steady_window)
    if sw + (1 + closure_fraction) * P > float(result.scenario.duration):
        return None
    setup, s_true = _orbit_setup(result)
    orbit = periodic_orbit(setup, s_true, ch, w0, settle=sw, closure_fraction=closure_fraction)
    T = loop.period
    t = np.asarray(result.arrays["t"], float)
    e_orb = orbit["e"][:-1]
    theta_o = orbit["theta"][:-1]
    e = phase_interpolate(theta_o, e_orb, np.mod(w0 * np.rint(t / T) * T, 2 * np.pi))
    # Samples of the simulated stretch take its values exactly.
    k_run = np.rint(t / T).astype(int)
    pos = k_run - int(orbit["k"][0])
    exact = (pos >= 0) & (pos < len(orbit["k"]))
    e[exact] = orbit["e"][pos[exact]]
    return {"e": e, "eps": orbit["closure"] + interpolation_error(e_orb), "orbit": orbit,
            "seconds": float(time.perf_counter() - start)}
