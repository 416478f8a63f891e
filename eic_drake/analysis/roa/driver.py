"""The ``eic-drake roa`` driver: every step in order (docs/bounds.md#region-of-attraction)."""

from __future__ import annotations

import math
import time
from typing import Optional, Sequence

import numpy as np

from ...errors import ConfigurationError
from .loop import ExactLoop, loop_specification, polynomial_closed_loop
from .certificate import certify
from .checks import a_posteriori_check, approximation_report, validity_box
from .simulation import LoopSimulator, boundary_check, default_rays, drake_region_of_attraction, polynomial_ray_basin, ray_basin


# ----------------------------------------------------------------------------- driver

def analyze_roa(name: str = "furuta-eic", overrides: Optional[dict] = None, *, degree: int = 3,
                solver: str = "clarabel", iterations: int = 8, multiplier_degree: int = 2,
                input_limit: bool = True, tolerance: Optional[float] = 0.02, samples: int = 16, rates: Sequence[float] = (400.0, 2000.0),
                rays: int = 4, duration: float = 5.0, approximation_samples: int = 200, seed: int = 0,
                drake_check: bool = False, progress=None) -> dict:
    """Build, certify and check the region of attraction (the ``eic-drake roa`` verb).

    Parameters
    ----------
    name : str
        Experiment (``furuta-eic``).
    overrides : dict, optional
        Scenario overrides (gains, input limit, bem_velocity, ...).
    degree : int
        Taylor degree of the polynomial loop.
    solver : str
        SDP solver.
    iterations : int
        V-steps of the alternation.
    multiplier_degree : int
        Degree of ``λ``.
    input_limit : bool
        Impose ``|u| ≤`` the scenario's input limit on the set (constraint U).
    tolerance : float or None
        Keep the set inside the :func:`validity_box` of this relative acceleration error
        (None: no box).
    samples : int
        Boundary states simulated per rate.
    rates : sequence of float, optional
        Control rates of the simulated check (Hz); default the scenario's rate and 5× it.
    rays : int
        Rays of the empirical-basin search (first rate only).
    duration : float
        Simulated seconds per run.
    approximation_samples : int
        States compared with the true closed loop.
    seed : int
        Seed of all samples.
    drake_check : bool
        Also run Drake's ``RegionOfAttraction`` on the final candidate (slow: ~1–2 min).
    progress : callable, optional
        ``progress(message)`` for status lines.

    Returns
    -------
    dict
        ``polynomial``, ``certificate``, ``a_posteriori``, ``approximation``, ``boundary``
        (per rate), ``rays``, optional ``drake``.
    """
    say = progress or (lambda msg: None)
    if not (isinstance(samples, int) and samples >= 0) or not (isinstance(rays, int) and rays >= 0):
        raise ConfigurationError("samples and rays must be integers >= 0")
    spec = loop_specification(name, overrides)
    if rates is None:
        rates = (float(spec.scenario.rate), 5.0 * float(spec.scenario.rate))
    say(f"building the degree-{degree} Taylor polynomial of the continuous-time loop")
    loop = polynomial_closed_loop(spec, degree)
    box = validity_box(loop, spec, tolerance) if tolerance is not None else None
    say(f"searching the certificate ({solver}, {iterations} alternation steps)")
    cert = certify(loop, solver=solver, iterations=iterations, multiplier_degree=multiplier_degree,
                   input_limit=spec.input_limit if input_limit else None, bounds=box)
    report = {"experiment": name, "state_names": list(loop.state_names),
              "polynomial": {"degree": degree, "seconds": loop.seconds,
                             "eigenvalues": [[float(e.real), float(e.imag)] for e in np.linalg.eigvals(loop.A)],
                             "f": [str(p.ToExpression()) for p in loop.f], "u": str(loop.u.ToExpression()),
                             "bem": str(loop.bem.ToExpression())},
              "certificate": cert.to_dict(), "tolerance": tolerance}
    report["a_posteriori"] = a_posteriori_check(loop, cert, seed=seed)
    say("comparing the polynomial with the true closed loop")
    exact = ExactLoop(spec)
    report["approximation"] = approximation_report(loop, exact, cert, approximation_samples, seed)
    report["boundary"] = []
    for k, rate in enumerate(rates):
        say(f"simulating {samples} boundary states at {rate:g} Hz")
        sim = LoopSimulator(spec, rate, duration)
        report["boundary"].append(boundary_check(sim, cert, samples, seed))
        if k == 0 and rays:
            report["rays"] = []
            for label, d in default_rays(cert, rays, seed):
                say(f"ray '{label}'")
                r = ray_basin(sim, cert, d)
                r["label"] = label
                r["rate"] = rate
                r["polynomial_scale"] = polynomial_ray_basin(loop, cert, d)
                report["rays"].append(r)
    if drake_check:
        say("Drake RegionOfAttraction on the final candidate")
        report["drake"] = drake_region_of_attraction(loop, cert.P, solver)
    return report
