"""Gain tuning by the sampled loop's spectral radius (``eic-drake tune NAME``).

The objective is the spectral radius ``ρ`` of the linearised one-period map of the whole
closed loop at the upright (:mod:`eic_drake.analysis.linearize`: plant with the reality
gap's parameter errors and viscous friction, encoders, estimator, controller, holds;
noise, quantisation and Coulomb friction off). ``ρ < 1`` is local stability, and a
smaller ``ρ`` a faster slowest mode. ``scipy.optimize.differential_evolution`` (seeded,
so a run is repeatable) searches the chosen scenario keys in log space within bounds.

When the controller keeps its gains in a numeric parameter (:class:`CeicController`:
``a0..a3, b0..b3``) the diagram is built once and each candidate only rewrites that
parameter; otherwise every candidate rebuilds the experiment with ``--set`` overrides.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Callable, Optional, Sequence

import numpy as np
from scipy.optimize import differential_evolution

from ..controllers.ceic import CeicController
from ..errors import ConfigurationError
from ..experiment import get_experiment, make_scenario
from .linearize import PeriodMap, analysis_scenario, analyze_setup, eigen_report, linearize

#: Keys tuned by default: the cascade's gains for CEIC scenarios, else the EIC gains.
CEIC_KEYS = ("a0", "a1", "a2", "a3", "b0", "b1", "b2", "b3")
EIC_KEYS = ("gains.kp1", "gains.kd1", "gains.kp2", "gains.kd2")


@dataclasses.dataclass
class TuneResult:
    """Outcome of a tuning run.

    Attributes
    ----------
    experiment : str
        Experiment name.
    keys : list of str
        Scenario keys tuned.
    bounds : list of tuple
        ``(low, high)`` per key.
    values : dict
        Key -> best value found.
    spectral_radius : float
        ``ρ`` at the best values (worst loop over the seeds).
    max_real_part : float
        Largest ``Re s`` at the best values (1/s).
    initial_spectral_radius : float
        ``ρ`` at the scenario's own gains.
    evaluations : int
        Objective evaluations.
    wall_s : float
        Wall-clock seconds.
    report : dict
        :func:`~eic_drake.analysis.linearize.eigen_report` at the best values.
    """

    experiment: str
    keys: list
    bounds: list
    values: dict
    spectral_radius: float
    max_real_part: float
    initial_spectral_radius: float
    evaluations: int
    wall_s: float
    report: dict

    def overrides(self) -> list:
        """``--set KEY=VALUE`` strings reproducing the result."""
        return [f"{k}={_fmt(v)}" for k, v in self.values.items()]


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def _get(scenario, key: str):
    obj = scenario
    for part in key.split(".")[:-1]:
        obj = getattr(obj, part)
    name = key.split(".")[-1]
    if not hasattr(obj, name):
        raise ConfigurationError(f"tune: scenario has no key '{key}'")
    value = getattr(obj, name)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ConfigurationError(f"tune: key '{key}' is not a number ({value!r})")
    return float(value)


def _nested(key: str, value: float) -> dict:
    out: dict = {}
    node = out
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = float(value)
    return out


def _merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def default_keys(scenario) -> list:
    """The cascade gains for a CEIC scenario, else the four EIC gains.

    Parameters
    ----------
    scenario : Scenario
        The experiment's scenario.
    """
    return list(CEIC_KEYS) if all(hasattr(scenario, k) for k in CEIC_KEYS) else list(EIC_KEYS)


class _Loop:
    """One linearisable closed loop of an experiment (built once when gains are a parameter)."""

    def __init__(self, experiment, name, keys, overrides, eps):
        self.experiment, self.name, self.keys, self.eps = experiment, name, list(keys), eps
        self.overrides = copy.deepcopy(overrides)
        self.scenario = analysis_scenario(name, self.overrides)
        setup = experiment.build(self.scenario)
        ctrl = setup.loop.controller
        self.fast = isinstance(ctrl, CeicController) and set(self.keys) <= set(CEIC_KEYS) \
            and hasattr(self.scenario, "cascade_gains")
        if self.fast:
            N = len(setup.loop.partition.joint_names)
            q_star = np.zeros(N) if setup.upright is None else setup.upright
            self.pm = PeriodMap(setup.loop, q_star, np.zeros(N), setup.bem_guess)
            self.ctrl = ctrl
            self.x_star = self.pm.settle(6)

    def report(self, values):
        if self.fast:
            scenario = copy.deepcopy(self.scenario)
            for k, v in zip(self.keys, values):
                setattr(scenario, k, float(v))
            pm = self.pm
            self.ctrl.set_gains(self.ctrl.GetMyMutableContextFromRoot(pm.context), scenario.cascade_gains())
            return eigen_report(linearize(pm, self.x_star, self.eps), pm.period)

        over = self.overrides
        for k, v in zip(self.keys, values):
            over = _merge(over, _nested(k, v))
        return analyze_setup(self.experiment.build(analysis_scenario(self.name, over)), self.eps)


class SpectralRadius:
    """``ρ`` of an experiment's sampled loop as a function of scenario keys (worst case over loops).

    Parameters
    ----------
    name : str
        Experiment name.
    keys : sequence of str
        Scenario keys to vary.
    overrides : dict, optional
        Fixed scenario overrides.
    eps : float
        Finite-difference step of the linearisation.
    seeds : sequence of int, optional
        Reality-gap draws to take the worst case over (default: the scenario's seed only).
    exact : bool
        Also include the loop without parameter errors (``gap: none``).
    """

    def __init__(self, name: str, keys: Sequence[str], overrides: Optional[dict] = None, eps: float = 1e-6,
                 seeds: Optional[Sequence[int]] = None, exact: bool = False):

        self.name = name
        self.keys = list(keys)
        self.overrides = copy.deepcopy(overrides) if overrides else {}
        self.eps = eps
        self.experiment = get_experiment(name)
        variants = [self.overrides] if not seeds else [_merge(self.overrides, {"seed": int(s)}) for s in seeds]
        if exact:
            variants.append(_merge(self.overrides, {"gap": "none"}))
        self.loops = [_Loop(self.experiment, name, self.keys, over, eps) for over in variants]
        self.scenario = self.loops[0].scenario
        self.start = [_get(self.scenario, k) for k in self.keys]
        self.evaluations = 0

    def report(self, values: Sequence[float]) -> dict:
        """Eigen report of the worst loop with ``keys = values`` (``worst_loop`` names its index).

        Parameters
        ----------
        values : sequence of float
            One value per tuned key.
        """
        self.evaluations += 1
        worst = None
        for i, loop in enumerate(self.loops):
            rep = loop.report(values)
            rep["worst_loop"] = i
            if worst is None or rep["spectral_radius"] > worst["spectral_radius"]:
                worst = rep
        return worst

    def __call__(self, values: Sequence[float]) -> float:
        try:
            return float(self.report(values)["spectral_radius"])
        except Exception:  # noqa: BLE001 - an infeasible candidate (e.g. a singular model) is just bad
            return 10.0


def tune(name: str, keys: Optional[Sequence[str]] = None, bounds: Optional[Sequence[tuple]] = None,
         overrides: Optional[dict] = None, seed: int = 0, maxiter: int = 20, popsize: int = 6,
         spread: float = 20.0, eps: float = 1e-6, progress: Optional[Callable] = None,
         seeds: Optional[Sequence[int]] = None, exact: bool = False) -> TuneResult:
    """Minimise the sampled loop's spectral radius over scenario keys.

    Parameters
    ----------
    name : str
        Experiment name.
    keys : sequence of str, optional
        Keys to tune (default: :func:`default_keys`).
    bounds : sequence of (low, high), optional
        Bounds per key (positive); default: for the generic experiments the bounds scaled by
        the robot's falling rate (:func:`eic_drake.auto_gains.scaled_bounds`), else
        ``[v / spread, v · spread]`` around each default.
    overrides : dict, optional
        Fixed scenario overrides (as from ``--set``).
    seed : int
        Seed of the differential evolution.
    maxiter, popsize : int
        Differential-evolution generations and population factor.
    spread : float
        Default bound factor (> 1).
    eps : float
        Linearisation step.
    progress : callable, optional
        ``progress(generation, best_rho)``.
    seeds, exact : optional
        Take the worst case over these reality-gap draws (and the exact plant), see
        :class:`SpectralRadius`: a spectral radius below 1 at a single draw can rest on
        that draw's parameter errors.

    Returns
    -------
    TuneResult
    """

    if not (spread > 1):
        raise ConfigurationError(f"--spread must be > 1, got {spread}")
    if maxiter < 1 or popsize < 1:
        raise ConfigurationError("--maxiter and --popsize must be >= 1")

    base = make_scenario(name, overrides)
    keys = default_keys(base) if not keys else list(keys)
    f = SpectralRadius(name, keys, overrides, eps, seeds, exact)
    if hasattr(base, "gains_auto") and list(keys) == list(EIC_KEYS):
        from ..auto_gains import scaled_bounds_for

        if bounds is None:
            bounds = scaled_bounds_for(base)  # the robot's own time scale (docs/robots.md#auto-gains)
        resolved = getattr(f.experiment.build(f.scenario), "resolved_scenario", None)
        if resolved is not None:  # start from the gains the experiment would use (auto-designed or given)
            f.start = [_get(resolved, k) for k in keys]
    if bounds is None:
        bounds = [(v / spread, v * spread) for v in f.start]
    bounds = [(float(lo), float(hi)) for lo, hi in bounds]
    if len(bounds) != len(keys):
        raise ConfigurationError(f"tune: {len(keys)} keys but {len(bounds)} bounds")
    for k, (lo, hi) in zip(keys, bounds):
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ConfigurationError(f"tune: bounds of '{k}' must satisfy 0 < low < high, got {lo}, {hi}")
    rho0 = f(f.start)
    start = time.perf_counter()
    generation = [0]

    def objective(z):
        return f(np.exp(z))

    def callback(xk, convergence=None):
        generation[0] += 1
        if progress is not None:
            progress(generation[0], objective(xk))
        return False

    lb = np.log([b[0] for b in bounds])
    ub = np.log([b[1] for b in bounds])
    x0 = np.clip(np.log(f.start), lb, ub)
    res = differential_evolution(objective, list(zip(lb, ub)), seed=seed, maxiter=maxiter, popsize=popsize,
                                 tol=1e-10, polish=False, init="latinhypercube", x0=x0, callback=callback,
                                 updating="immediate")
    best = np.exp(res.x)
    report = f.report(best)
    return TuneResult(experiment=name, keys=keys, bounds=bounds, values=dict(zip(keys, map(float, best))),
                      spectral_radius=float(report["spectral_radius"]), max_real_part=float(report["max_real_part"]),
                      initial_spectral_radius=float(rho0), evaluations=f.evaluations,
                      wall_s=time.perf_counter() - start, report=report)
