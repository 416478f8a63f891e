"""GP-enhanced EIC, PEIC and NEIC (paper 000 sections 3–4, 6; docs/gp.md, docs/platforms.md).

Each experiment trains (or loads from the cache, :func:`eic_drake.gp.training.cached_model`)
a GP residual for its nominal model on data from *the same simulated robot* (same
reality-gap preset, options and seed, so the same parameter errors), then runs the
EIC-family controller unchanged on ``CorrectedDynamics(nominal, gp)`` (``H^gp = H̄ + μ``),
with a :class:`~eic_drake.gp.estimator.GpEstimator` feeding the variance-adaptive gains
``k̂ = k + k_n Σ`` (paper values, docs/platforms.md) and logging ``gp_mean``, ``gp_variance`` and
``a_est``.

- ``furuta-eic-gp``: ``--set nominal=n1|n2``, 400 Hz, motor in the loop (the nominal models
  are in volts, so the controller outputs volts), impact at 17 s;
- ``leg3-peic-gp``: PEIC with ``q_au = [theta2]`` on the 3-link nominal model;
- ``leg3-neic-gp``: NEIC (``--set alpha=...``).

Keys added to the EIC-family scenario: ``nominal``, ``points`` (training points), ``kn``
(``[k_n1, k_n2, k_n3, k_n4]``), ``variance_limit`` (``[Σ_a max, Σ_u max]``, raw units; the
gain bounds of paper section 4.1: ``Σ`` is clipped there before it scales the gains),
``gp_inputs`` (:data:`eic_drake.gp.data.INPUT_SETS`), ``data_duration`` (seconds per data
run) and ``select_channels`` (keep a channel's correction only when it beats the nominal
model on held-out data, :class:`eic_drake.gp.data.DataSettings`). ``nominal=physical`` puts
the GP on top of the URDF's own model (it then learns the reality gap alone). The leg runs in absolute link-3 coordinates like ``leg3-peic`` (docs/findings.md); the
nominal model (relative angles) gets the same coordinate change.
"""

import dataclasses
from typing import Optional

import numpy as np

from eic_drake.controllers.eic import VarianceGains
from eic_drake.dynamics import CorrectedDynamics
from eic_drake.eic_setup import EicScenario, NeicScenario, PeicScenario, build_eic_setup
from eic_drake.errors import ConfigurationError
from eic_drake.experiment import Experiment
from eic_drake.gp.data import FORMULATIONS, INPUT_SETS, NOMINAL_MODELS, default_settings, nominal_for
from eic_drake.gp.fast_predict import FastStructuredGp, fast_path_supports
from eic_drake.gp.sparse import METHODS as SPARSE_METHODS
from eic_drake.gp.sparse import sparse_model
from eic_drake.gp.structured import StructuredDynamics
from eic_drake.nominal import nominal_report
from eic_drake.gp.estimator import gp_extra
from eic_drake.gp.training import STRUCTURED_FORMULATIONS, cached_model
from eic_drake.scenario import robot_name

from .furuta import furuta_eic_scenario
from .leg3 import leg3_neic_scenario, leg3_peic_scenario

#: ``gp_approximation`` values: ``exact`` (the fast exact prediction, docs/gp-speed.md),
#: ``reference`` (the model's own prediction code), ``fitc`` / ``dtc`` (sparse GP).
APPROXIMATIONS = ("exact", "reference") + SPARSE_METHODS


def _validate_gp(scenario):
    if scenario.nominal not in NOMINAL_MODELS and scenario.nominal != "physical":
        raise ConfigurationError(f"unknown nominal model '{scenario.nominal}': use one of "
                                 f"{', '.join(NOMINAL_MODELS)} or physical")
    platform = NOMINAL_MODELS[scenario.nominal][0] if scenario.nominal != "physical" else robot_name(scenario.robot)
    if platform != robot_name(scenario.robot):
        raise ConfigurationError(f"nominal model '{scenario.nominal}' is for '{platform}', not '{scenario.robot}'")
    if not (isinstance(scenario.points, int) and scenario.points >= 5):
        raise ConfigurationError(f"points must be an integer >= 5, got {scenario.points}")
    if len(scenario.kn) != 4 or any(not np.isfinite(k) or k < 0 for k in scenario.kn):
        raise ConfigurationError(f"kn needs four finite values >= 0 (k_n1..k_n4), got {scenario.kn}")
    if len(scenario.variance_limit) != 2 or any(not (v > 0) for v in scenario.variance_limit):
        raise ConfigurationError(f"variance_limit needs two positive values [Σ_a max, Σ_u max], "
                                 f"got {scenario.variance_limit}")
    if scenario.gp_inputs not in INPUT_SETS:
        raise ConfigurationError(f"unknown gp_inputs '{scenario.gp_inputs}': use one of {', '.join(INPUT_SETS)}")
    if scenario.gp_channels not in ("all", "actuated"):
        raise ConfigurationError(f"gp_channels must be 'all' or 'actuated', got '{scenario.gp_channels}'")
    if scenario.gp_formulation not in FORMULATIONS:
        raise ConfigurationError(f"unknown gp_formulation '{scenario.gp_formulation}': use one of "
                                 f"{', '.join(FORMULATIONS)}")
    if scenario.gp_approximation not in APPROXIMATIONS:
        raise ConfigurationError(f"unknown gp_approximation '{scenario.gp_approximation}': use one of "
                                 f"{', '.join(APPROXIMATIONS)}")
    if scenario.gp_approximation in SPARSE_METHODS and scenario.gp_formulation != "structured":
        raise ConfigurationError(f"gp_approximation {scenario.gp_approximation} needs gp_formulation structured, "
                                 f"not '{scenario.gp_formulation}'")
    if not (isinstance(scenario.gp_inducing, int) and not isinstance(scenario.gp_inducing, bool)
            and scenario.gp_inducing >= 1):
        raise ConfigurationError(f"gp_inducing must be an integer >= 1, got {scenario.gp_inducing!r}")
    if not (scenario.data_duration > 0):
        raise ConfigurationError(f"data_duration must be positive, got {scenario.data_duration}")


@dataclasses.dataclass
class GpOptions:
    """GP settings shared by the GP-enhanced experiments (mixed into their scenarios).

    Attributes
    ----------
    nominal : str
        Nominal model under the GP (:data:`eic_drake.gp.data.NOMINAL_MODELS`, or ``physical``).
    points : int
        Training points.
    kn : list of float
        ``[k_n1, k_n2, k_n3, k_n4]`` of the variance-adaptive gains.
    variance_limit : list of float
        ``[Σ_a max, Σ_u max]``: ``Σ`` is clipped there before it scales the gains (normalised
        units with ``variance_normalised``, else raw).
    variance_normalised : bool
        The gains use ``Σ̃ = Σ / σ²`` (0 on the data, → 1 far from it; docs/gp.md#variance).
    gp_formulation : str
        ``structured`` (default of the leg: ``D̂ = D̄ + A(q)``, ``Ĥ = H̄ + b(q, q̇)`` at the
        commanded acceleration), ``structured-iv`` (default of the Furuta: ``A`` a constant
        from 2SLS on the known excitation, a URDF basis, a GP on the rest;
        docs/gp.md#instrumental-variables), ``inertial-iv`` (``nominal=physical`` only: the URDF with
        its bodies' mass, inertia and centre-of-mass factors identified by ridge 2SLS, a GP on
        the rest; docs/gp.md#inertial-basis) or ``literal`` (``H̄ + μ([q; q̇; q̈])`` at the
        measured one); docs/gp.md#formulations.
    gp_channels : str
        ``all`` (default) or ``actuated``: correct only the actuated rows and keep the
        nominal's unactuated rows (for ``nominal=physical``, whose unactuated row is already
        the robot's; docs/gp.md#results).
    training_gap_options : dict, optional
        Reality-gap options of the data run when they differ from the run's (``analyze``
        turns noise and friction off in the loop but keeps the model trained on the gap).
    gp_inputs : str
        GP input set (:data:`eic_drake.gp.data.INPUT_SETS`).
    data_duration : float
        Seconds per data run.
    select_channels : bool
        Keep a channel's correction only when it beats the nominal model on held-out data.
    gp_approximation : str
        How the structured GP predicts in the loop (docs/gp-speed.md): ``exact`` (default;
        fast, equal to the model's own code to rounding), ``reference`` (the model's own
        code), ``fitc`` or ``dtc`` (sparse GP on ``points`` samples with ``gp_inducing``
        inducing inputs, hyperparameters of the exact fit on 500).
    gp_inducing : int
        Inducing inputs per channel of the sparse GP.
    """

    nominal: str = "leg3"
    points: int = 500
    kn: list[float] = dataclasses.field(default_factory=lambda: [20.0, 10.0, 20.0, 10.0])
    variance_limit: list[float] = dataclasses.field(default_factory=lambda: [1.0, 1.0])
    variance_normalised: bool = True
    gp_formulation: str = "structured"
    training_gap_options: Optional[dict] = None
    gp_channels: str = "all"
    gp_inputs: str = "q,v,a_a"
    data_duration: float = 15.0
    select_channels: bool = True
    gp_approximation: str = "exact"
    gp_inducing: int = 100

    def validate(self):
        """The base scenario's checks, then the GP settings'."""
        super().validate()
        _validate_gp(self)
        return self


#: Bound of the Furuta's ``Σ̃_u`` (docs/gp.md#gain-bound): with the paper's ``k_n3, k_n4 = 500, 200``
#: the balance gains reach ``k̂_p2, k̂_d2 = 1250, 200``, where the linearised sampled loop
#: (``eic-drake analyze furuta-eic --set gap=hardware``) keeps its ≈ 150 rad/s mode damped
#: (ζ = 0.12); at ``Σ̃_u = 0.8`` (``k̂_d2 = 260``) that mode is unstable, at 1 (1500, 300) the
#: input chatters at its limit without any push and holds the state outside the data.
FURUTA_BALANCE_VARIANCE_LIMIT = 0.5


@dataclasses.dataclass
class GpEicScenario(GpOptions, EicScenario):
    """EIC on a GP-corrected nominal model (Furuta defaults: the paper's k_n, S^n1, the ``structured-iv``
    formulation (docs/gp.md#instrumental-variables); ``Σ̃_a`` bounded at 0.1, so ``k̂_p1 ≤ 15``, and
    ``Σ̃_u`` at 0.5, so ``k̂_p2 ≤ 1250``, ``k̂_d2 ≤ 200``: the gain bounds of paper section 4.1, ``Σ̃_u``'s
    from the sampled loop's stability at the bound, docs/gp.md#gain-bound)."""

    nominal: str = "n1"
    kn: list[float] = dataclasses.field(default_factory=lambda: [50.0, 10.0, 500.0, 200.0])
    variance_limit: list[float] = dataclasses.field(default_factory=lambda: [0.1, FURUTA_BALANCE_VARIANCE_LIMIT])
    data_duration: float = 60.0
    gp_formulation: str = "structured-iv"


@dataclasses.dataclass
class GpPeicScenario(GpOptions, PeicScenario):
    """PEIC on a GP-corrected nominal model."""


@dataclasses.dataclass
class GpNeicScenario(GpOptions, NeicScenario):
    """NEIC on a GP-corrected nominal model."""


def data_settings(scenario):
    """The data run that trains the scenario's model (same robot, gap, seed, sensing).

    Parameters
    ----------
    scenario : GpEicScenario, GpPeicScenario or GpNeicScenario
        The GP scenario.

    Returns
    -------
    DataSettings
    """
    return default_settings(
        scenario.robot, nominal=scenario.nominal, gap=scenario.gap,
        gap_options=dict(scenario.gap_options if scenario.training_gap_options is None
                         else scenario.training_gap_options),
        seed=scenario.seed, rate=scenario.rate, estimator_bandwidth=scenario.estimator_bandwidth,
        input_limit=scenario.input_limit, motor=scenario.motor, coordinates=scenario.coordinates,
        inputs=scenario.gp_inputs, duration=scenario.data_duration, select_channels=scenario.select_channels,
        formulation=scenario.gp_formulation)


def gp_model(scenario, progress: bool = False):
    """``(CorrectedDynamics, GpResidual)`` of a GP scenario (trained or cached).

    Parameters
    ----------
    scenario : GpEicScenario, GpPeicScenario or GpNeicScenario
        The GP scenario.
    progress : bool
        Progress lines on stderr while training.
    """
    settings = data_settings(scenario)
    if scenario.gp_approximation in SPARSE_METHODS:
        gp = sparse_model(settings, scenario.points, scenario.gp_inducing, scenario.gp_approximation,
                          progress=progress)
    else:
        gp = cached_model(settings, scenario.points, progress=progress)
    if scenario.gp_channels == "actuated":
        plant_actuated = np.asarray(nominal_for(settings).partition.actuated, bool)
        gp.set_active(np.asarray(gp.active, bool) & plant_actuated)
    if scenario.gp_formulation in STRUCTURED_FORMULATIONS:
        if scenario.gp_approximation == "exact" and fast_path_supports(gp):
            gp = FastStructuredGp(gp)
        return StructuredDynamics(nominal_for(settings), gp, name=f"gp {scenario.nominal} ({scenario.gp_formulation})"), gp
    return CorrectedDynamics(nominal_for(settings), gp, name=f"gp {scenario.nominal}"), gp


def gp_metrics(result) -> dict:
    """Metrics of a GP run: the formulation and the nominal's C1–C3 and ``ρ(I − D⁻¹D̄)``.

    Parameters
    ----------
    result : RunResult
        The run.
    """
    sc = result.scenario
    settings = data_settings(sc)
    out = {"gp_formulation": sc.gp_formulation, "variance_normalised": bool(sc.variance_normalised)}
    if sc.nominal != "physical":
        physical = nominal_for(settings.robot, "physical", settings.coordinates, settings.motor, settings.input_limit)
        out["nominal_report"] = dict(nominal_report(nominal_for(settings), physical), nominal=sc.nominal)
    return out


def build_gp_setup(scenario):
    """Closed loop of an EIC-family controller on the GP-corrected nominal model.

    Parameters
    ----------
    scenario : GpEicScenario, GpPeicScenario or GpNeicScenario
        The GP scenario.

    Returns
    -------
    Setup
    """
    model, gp = gp_model(scenario)
    N = gp.C
    n = model.n
    actuated = np.asarray(model.partition.actuated, bool)
    limit = np.where(actuated, scenario.variance_limit[0], scenario.variance_limit[1]).astype(float)
    assert limit.shape == (N,) and n == int(actuated.sum())
    return build_eic_setup(scenario, model=model, variance_gains=VarianceGains(*scenario.kn),
                           extra=gp_extra(gp, variance_limit=limit, normalise=scenario.variance_normalised))


def _like(cls, base, **values):
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(type(base))}
    fields.update(values)
    return cls(**fields)


def furuta_eic_gp_scenario() -> GpEicScenario:
    """Default of ``furuta-eic-gp``: ``furuta-eic`` with the ``hardware`` gap and ``S^n1``."""
    return _like(GpEicScenario, furuta_eic_scenario(), gap="hardware", nominal="n1", points=500,
                 kn=[50.0, 10.0, 500.0, 200.0])


def leg3_peic_gp_scenario() -> GpPeicScenario:
    """Default of ``leg3-peic-gp``: ``leg3-peic`` with the ``hardware`` gap on the GP model."""
    return _like(GpPeicScenario, leg3_peic_scenario(), gap="hardware", nominal="leg3", points=500,
                 kn=[20.0, 10.0, 20.0, 10.0])


def leg3_neic_gp_scenario() -> GpNeicScenario:
    """Default of ``leg3-neic-gp``: ``leg3-neic`` with the ``hardware`` gap on the GP model."""
    return _like(GpNeicScenario, leg3_neic_scenario(), gap="hardware", nominal="leg3", points=500,
                 kn=[20.0, 10.0, 20.0, 10.0])


furuta_eic_gp = Experiment("furuta-eic-gp", "Furuta pendulum, EIC on a GP-corrected nominal model (--set nominal=n1|n2)",
                           furuta_eic_gp_scenario, build_gp_setup, gp_metrics)
leg3_peic_gp = Experiment("leg3-peic-gp", "3-link leg, PEIC (q_au = theta2) on the GP-corrected nominal model",
                          leg3_peic_gp_scenario, build_gp_setup, gp_metrics)
leg3_neic_gp = Experiment("leg3-neic-gp", "3-link leg, NEIC (alpha) on the GP-corrected nominal model",
                          leg3_neic_gp_scenario, build_gp_setup, gp_metrics)
