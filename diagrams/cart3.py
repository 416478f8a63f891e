"""Triple inverted pendulum on a cart (paper 001 section V; docs/controllers.md#ceic, docs/platforms.md, docs/findings.md#paper-results, docs/findings.md).

Cart ``x`` actuated by a horizontal force, links θ1..θ3 unactuated. The controllers work
in *absolute* link angles (``coordinates: absolute``: ``theta1``, ``theta2_abs = θ1 + θ2``,
``theta3_abs = θ1 + θ2 + θ3``, the paper's coordinates, docs/platforms.md, docs/findings.md); the scenario's
``initial_state`` is in the URDF's *relative* joint coordinates. Reference
``x^d = 2 sin 0.8t``. Default initial state: the paper's ``x = 2``, absolute
``θ = (−0.1, 0.1, 0.35)``, i.e. relative ``(−0.1, 0.2, 0.25)``, for ``cart3-ceic`` and
``cart3-eic`` (the paper's runs); the small :data:`SMALL_INITIAL_STATE` (``--set
initial_state="{x: 0.1, theta1: 0.02, theta2: 0.0, theta3: 0.0}"``) for ``cart3-ceic-tuned``
and ``cart3-lqr``: no controller tried recovers from the paper's state (a 0.25 rad kink
between links 2 and 3 and a 2 m cart error), not even LQR with an unlimited force. Reality
gap ``mild``.

Control rate 500 Hz: the published law's unstable pair is at ≈ 20 rad/s and the estimator
bandwidth is 100 rad/s, so at 200 Hz (ω T = 0.5) the sample-and-hold and the observer lag
would be a visible part of any result; at 500 Hz they are small (ω T ≤ 0.2), and a CEIC
step (≈ 0.1–0.3 ms) still fits the 2 ms period.

Experiments
-----------
- ``cart3-ceic``: the published CEIC, paper gains and order (x → θ1 → θ2 → θ3);
- ``cart3-ceic-tuned``: our flat cascade (``variant: flat``) with our gains;
- ``cart3-eic``: plain EIC with the least-squares inverse of the 3×1 ``D_ua`` (paper eq. 4,
  the opt-in ``EicChoice(allow_underactuated=True)``), to show that it fails;
- ``cart3-lqr``: Drake's ``DiscreteTimeLinearQuadraticRegulator`` on the linearised plant
  (:class:`~eic_drake.controllers.lqr.LqrController`), tracking by output regulation
  (``lqr_feedforward: regulator``, docs/baselines.md#lqr) or the steady-state map;
- ``cart3-ceic-gp``: the flat cascade on a GP-corrected model (registered when
  :mod:`eic_drake.gp` can train one for the cart).

Gains of the CEIC scenarios: the cascade's gains are the keys ``a0..a3, b0..b3`` (level i:
``v_i = … − a_i e_i − b_i ė_i``). The contract keys ``gains.kp1, kd1`` *are* ``a0, b0`` (the
tracking level) and ``gains.kp2, kd2`` *are* ``a3, b3`` (the deepest level): one value,
two names. Set either; :meth:`CeicScenario.validate` copies the one that changed onto the
other and raises if both changed to different values.
"""

import dataclasses
import sys
from typing import Optional

import numpy as np
from pydrake.systems.analysis import SimulatorConfig

from eic_drake.closed_loop import build_closed_loop
from eic_drake.controllers.ceic import VARIANTS, CascadeGains, CeicController
from eic_drake.controllers.eic import EicChoice, EicFamilyController, EicGains
from eic_drake.controllers.lqr import LqrController
from eic_drake.dynamics import DynamicsModel, MultibodyDynamics
from eic_drake.eic_setup import physical_model
from eic_drake.errors import ConfigurationError
from eic_drake.experiment import Experiment, Setup, closed_loop_setup, initial_conditions, reference_terms
from eic_drake.robots import make_plant, partition_of
from eic_drake.scenario import Gains, Scenario
from eic_drake.simulation import fixed_step_rk2
from eic_drake.trajectory import SumOfSinusoids

#: Paper 001's gains (section V) and initial state (absolute angles → relative joints).
PAPER_A = (0.8, 35.0, 38.0, 50.0)
PAPER_B = (2.5, 3.5, 4.85, 15.0)
PAPER_INITIAL_STATE = {"x": 2.0, "theta1": -0.1, "theta2": 0.2, "theta3": 0.25}
#: A small initial offset (relative joints: every link leans 0.02 rad, cart at 0.1 m).
SMALL_INITIAL_STATE = {"x": 0.1, "theta1": 0.02, "theta2": 0.0, "theta3": 0.0}
#: Gains of ``cart3-ceic-tuned`` (flat cascade): level j is ``s² + b_j s + a_j`` with natural
#: frequencies ω = (1.2, 5, 8, 11) rad/s and damping 0.7 (a_j = ω_j², b_j = 1.4 ω_j). Chosen for
#: a spectral radius below 1 on the exact plant and five mild-gap draws (``eic-drake tune
#: … --exact --seeds 0,1,2,3,4`` evaluates it; the paper's gains are unstable on draw 1),
#: with a cart loop fast enough for the 0.8 rad/s reference and a force noise that stays low.
TUNED_A = (1.44, 25.0, 64.0, 121.0)
TUNED_B = (1.68, 7.0, 11.2, 15.4)
#: Gains with which the *published* law is locally stable on the exact plant and on three mild-gap
#: draws (``eic-drake tune cart3-ceic --exact --seeds 0,1,2 --spread 50 --maxiter 25 --popsize 6``,
#: tune seed 0): (a0..a3), (b0..b3). Use with ``--set`` on ``cart3-ceic``.
PUBLISHED_TUNED = ((0.890026, 703.873, 22.9219, 279.214), (0.747781, 13.2523, 0.201376, 20.4392))
#: LQR weights (controller coordinates [x, θ1, θ2, θ3, ẋ, θ̇1, θ̇2, θ̇3]; input in N).
LQR_Q = [1000.0, 100.0, 100.0, 100.0, 10.0, 1.0, 1.0, 1.0]
LQR_R = [0.01]


@dataclasses.dataclass
class Cart3Scenario(Scenario):
    """Settings shared by the triple-cart experiments."""

    robot: str = "triple_cart"
    duration: float = 30.0
    reference: dict[str, list[list[float]]] = dataclasses.field(default_factory=lambda: {"x": [[2.0, 0.8]]})
    initial_state: dict[str, float] = dataclasses.field(default_factory=lambda: dict(PAPER_INITIAL_STATE))
    rate: float = 500.0
    estimator_bandwidth: float = 100.0
    #: Cart force limit (N).
    input_limit: float = 200.0
    steady_window: float = 5.0
    unactuated_bound: float = 1.2
    #: Stop when the cart leaves ±10 m.
    actuated_bound: Optional[float] = 10.0
    #: ``absolute`` link angles (the paper's) or the URDF's ``joint`` angles.
    coordinates: str = "absolute"
    #: Fixed-step RK2 at the control period (docs/simulation.md#integrator).
    simulator_config: SimulatorConfig = dataclasses.field(default_factory=fixed_step_rk2)

    def validate(self):
        super().validate()
        if self.coordinates not in ("joint", "absolute"):
            raise ConfigurationError(f"coordinates must be 'joint' or 'absolute', got '{self.coordinates}'")
        return self


@dataclasses.dataclass
class CeicScenario(Cart3Scenario):
    """CEIC on the triple cart: ``variant``, elimination ``order``, gains ``a0..a3, b0..b3``.

    Attributes
    ----------
    a0, a1, a2, a3 : float
        Position gains of cascade levels 0..3 (``v_i = … − a_i e_i − b_i ė_i``); ``a0`` is
        also ``gains.kp1`` and ``a3`` ``gains.kp2``.
    b0, b1, b2, b3 : float
        Velocity gains of levels 0..3; ``b0`` is also ``gains.kd1`` and ``b3`` ``gains.kd2``.
    """

    #: ``published`` (paper 001) or ``flat`` (ours, see :mod:`eic_drake.controllers.ceic`).
    variant: str = "published"
    #: Elimination order (joint or coordinate names, actuated first).
    order: list[str] = dataclasses.field(default_factory=lambda: ["x", "theta1", "theta2", "theta3"])
    a0: float = PAPER_A[0]
    a1: float = PAPER_A[1]
    a2: float = PAPER_A[2]
    a3: float = PAPER_A[3]
    b0: float = PAPER_B[0]
    b1: float = PAPER_B[1]
    b2: float = PAPER_B[2]
    b3: float = PAPER_B[3]
    gains: Gains = dataclasses.field(default_factory=lambda: Gains(PAPER_A[0], PAPER_B[0], PAPER_A[3], PAPER_B[3]))
    #: Nested BEM formation tried with the published law: ``measured`` (paper) or ``chained``.
    bem_reference: str = "measured"
    #: Acceleration of the BEM's own level in ``Γ``: ``zero`` (paper) or ``designed``.
    bem_acceleration: str = "zero"
    #: Actuated velocities in the BEM terms: ``measured`` or ``reference``.
    bem_velocity: str = "measured"

    _MIRROR = (("kp1", "a0"), ("kd1", "b0"), ("kp2", "a3"), ("kd2", "b3"))

    def __post_init__(self):
        self._synced = self._pair() if self._consistent() else None

    def _pair(self):
        return (tuple(float(getattr(self.gains, g)) for g, _ in self._MIRROR),
                tuple(float(getattr(self, k)) for _, k in self._MIRROR))

    def _consistent(self):
        g, k = self._pair()
        return g == k

    def cascade_gains(self) -> CascadeGains:
        """The cascade's gains (levels 0..3)."""
        return CascadeGains([self.a0, self.a1, self.a2, self.a3], [self.b0, self.b1, self.b2, self.b3])

    def validate(self):
        g, k = self._pair()
        if g != k:
            synced = getattr(self, "_synced", None)
            if synced is None:
                raise ConfigurationError(
                    f"gains (kp1, kd1, kp2, kd2) = {g} disagree with (a0, b0, a3, b3) = {k}: they are the same "
                    "gains in CEIC scenarios (level 0 and the deepest level); set one of them")
            g_changed, k_changed = g != synced[0], k != synced[1]
            if g_changed and k_changed:
                raise ConfigurationError(
                    f"gains (kp1, kd1, kp2, kd2) = {g} and (a0, b0, a3, b3) = {k} were both set to different "
                    "values: they are the same gains in CEIC scenarios; set one of them")
            if g_changed:
                for (gname, kname), value in zip(self._MIRROR, g):
                    setattr(self, kname, value)
            else:
                for (gname, kname), value in zip(self._MIRROR, k):
                    setattr(self.gains, gname, value)
        self._synced = self._pair()
        super().validate()
        if self.variant not in VARIANTS:
            raise ConfigurationError(f"variant must be one of {', '.join(VARIANTS)}, got '{self.variant}'")
        for key, allowed in (("bem_reference", ("measured", "chained")), ("bem_acceleration", ("zero", "designed")),
                             ("bem_velocity", ("measured", "reference"))):
            if getattr(self, key) not in allowed:
                raise ConfigurationError(f"{key} must be one of {', '.join(allowed)}, got '{getattr(self, key)}'")
        if not isinstance(self.order, list) or not all(isinstance(x, str) for x in self.order):
            raise ConfigurationError(f"order must be a list of joint names, got {self.order!r}")
        self.cascade_gains().vector([1, 1, 1, 1])  # positive and finite
        return self


@dataclasses.dataclass
class Cart3EicScenario(Cart3Scenario):
    """Plain EIC on the cart (n < m opt-in): ``gains`` are EIC's ``k_p1, k_d1`` (cart), ``k_p2, k_d2`` (links).

    Attributes
    ----------
    bem_velocity : str
        Velocities in the BEM's centrifugal terms: ``measured`` or ``reference``.
    """

    gains: Gains = dataclasses.field(default_factory=lambda: Gains(PAPER_A[0], PAPER_B[0], PAPER_A[3], PAPER_B[3]))
    bem_velocity: str = "measured"


@dataclasses.dataclass
class Cart3LqrScenario(Cart3Scenario):
    """LQR on the cart: weights ``lqr_q`` (8), ``lqr_r`` (1). ``gains.kp1, kd1``: the comparison BEM's
    tracking gains in the diagnostics (not used by the control); ``kp2, kd2`` unused.

    Attributes
    ----------
    lqr_q : list of float
        Diagonal state weights (8: ``[x, θ1, θ2, θ3, ẋ, θ̇1, θ̇2, θ̇3]``, controller coordinates).
    lqr_r : list of float
        Input weight (1).
    lqr_feedforward : str
        ``regulator`` (output regulation, default) or ``steady_state`` (docs/baselines.md#lqr).
    """

    lqr_q: list[float] = dataclasses.field(default_factory=lambda: list(LQR_Q))
    lqr_r: list[float] = dataclasses.field(default_factory=lambda: list(LQR_R))
    lqr_feedforward: str = "regulator"
    gains: Gains = dataclasses.field(default_factory=lambda: Gains(PAPER_A[0], PAPER_B[0], PAPER_A[3], PAPER_B[3]))


def cart_model(scenario: Cart3Scenario) -> MultibodyDynamics:
    """The controller's physical model: the URDF (no gap) in the scenario's coordinates.

    Parameters
    ----------
    scenario : Cart3Scenario
        The scenario.
    """
    return physical_model(scenario)


def _setup(scenario: Cart3Scenario, factory, model: DynamicsModel, extra=None) -> Setup:
    return closed_loop_setup(scenario, lambda partition: factory(), model, extra=extra)


def make_ceic_controller(scenario: CeicScenario, model: Optional[DynamicsModel] = None) -> CeicController:
    """The scenario's CEIC block on ``model`` (default :func:`cart_model`).

    Parameters
    ----------
    scenario : CeicScenario
        The scenario.
    model : DynamicsModel, optional
        The controller's model.
    """
    model = cart_model(scenario) if model is None else model
    return CeicController(model, scenario.cascade_gains(), scenario.rate, order=scenario.order,
                          variant=scenario.variant, bem_reference=scenario.bem_reference,
                          bem_acceleration=scenario.bem_acceleration, bem_velocity=scenario.bem_velocity)


def build_ceic(scenario: CeicScenario, model: Optional[DynamicsModel] = None, extra=None) -> Setup:
    """Closed loop of a CEIC scenario.

    Parameters
    ----------
    scenario : CeicScenario
        The scenario.
    model : DynamicsModel, optional
        The controller's model (default :func:`cart_model`).
    extra : callable, optional
        Passed to :func:`~eic_drake.closed_loop.build_closed_loop`.
    """
    model = cart_model(scenario) if model is None else model
    return _setup(scenario, lambda: make_ceic_controller(scenario, model), model, extra)


def build_eic(scenario: Cart3EicScenario) -> Setup:
    """Closed loop of plain EIC on the cart (least-squares inverse of ``D_ua``).

    Parameters
    ----------
    scenario : Cart3EicScenario
        The scenario.
    """
    model = cart_model(scenario)
    g = scenario.gains
    choice = EicChoice(model.n, model.m, allow_underactuated=True)
    return _setup(scenario, lambda: EicFamilyController(
        model, choice, EicGains(g.kp1, g.kd1, g.kp2, g.kd2), scenario.rate, bem_velocity=scenario.bem_velocity),
        model)


def build_lqr(scenario: Cart3LqrScenario) -> Setup:
    """Closed loop of the LQR baseline.

    Parameters
    ----------
    scenario : Cart3LqrScenario
        The scenario.
    """
    model = cart_model(scenario)
    terms = reference_terms(scenario, model.partition)
    return _setup(scenario, lambda: LqrController(model, scenario.rate, scenario.lqr_q, scenario.lqr_r,
                                                  bem_gains=(scenario.gains.kp1, scenario.gains.kd1),
                                                  reference_terms=terms, feedforward=scenario.lqr_feedforward),
                  model)


def cart3_ceic_scenario() -> CeicScenario:
    """Default of ``cart3-ceic``: the published law, paper gains and order."""
    return CeicScenario()


def cart3_ceic_tuned_scenario() -> CeicScenario:
    """Default of ``cart3-ceic-tuned``: our flat cascade and gains."""
    a, b = TUNED_A, TUNED_B
    return CeicScenario(variant="flat", a0=a[0], a1=a[1], a2=a[2], a3=a[3], b0=b[0], b1=b[1], b2=b[2], b3=b[3],
                        gains=Gains(a[0], b[0], a[3], b[3]), initial_state=dict(SMALL_INITIAL_STATE))


def cart3_eic_scenario() -> Cart3EicScenario:
    """Default of ``cart3-eic``."""
    return Cart3EicScenario()


def cart3_lqr_scenario() -> Cart3LqrScenario:
    """Default of ``cart3-lqr`` (small initial offset, like ``cart3-ceic-tuned``)."""
    return Cart3LqrScenario(initial_state=dict(SMALL_INITIAL_STATE))


def cart3_metrics(result) -> dict:
    """Extra metrics: time to fall, largest link angle, a summary line.

    Parameters
    ----------
    result : RunResult
        A triple-cart run.
    """
    arrays = result.arrays
    q = arrays["q_ctrl"]
    n = int(np.sum(arrays["actuated"]))
    out = {"time_to_fall": result.metrics["diverged_at"],
           "max_abs_link_angle": float(np.max(np.abs(q[:, n:]))) if len(q) else 0.0}
    status = "balanced" if result.metrics["status"] == "ok" else f"fell at {result.metrics['diverged_at']:.2f} s"
    out["summary_lines"] = [("outcome", status)]
    return out


cart3_ceic = Experiment("cart3-ceic", "triple cart, CEIC as published (paper gains and order x → θ1 → θ2 → θ3)",
                        cart3_ceic_scenario, build_ceic, cart3_metrics)
cart3_ceic_tuned = Experiment("cart3-ceic-tuned", "triple cart, our flat cascade (CEIC variant 'flat') and gains",
                              cart3_ceic_tuned_scenario, build_ceic, cart3_metrics)
cart3_eic = Experiment("cart3-eic", "triple cart, plain EIC (least-squares inverse of D_ua): fails",
                       cart3_eic_scenario, build_eic, cart3_metrics)
cart3_lqr = Experiment("cart3-lqr", "triple cart, discrete LQR with output-regulation feed-forward (baseline)",
                       cart3_lqr_scenario, build_lqr, cart3_metrics)


# ----------------------------------------------------------------------------- GP-CEIC (part 5)
#
# The GP helper's data pipeline (eic_drake.gp.data.collect) is set up for the Furuta and the
# leg; the cart's data run is assembled here from its pieces: the robot with the reality gap
# under the physical-model flat CEIC (which balances it) plus an input dither, on a few
# variations of the reference; targets H^e = B ũ − D(q̂) q̂̈ − H(q̂, q̂̇) for the *physical*
# model (the URDF without the gap), with ũ and the inputs q̂, q̂̇ passed through the
# estimator's acceleration filter (eic_drake.gp.data.filter_like_acceleration, the GP
# helper's recipe); the GP inputs are [q; q̇; q̈_a] ("q,v,a_a"). The controller then runs on
# CorrectedDynamics(physical, gp): H = H_phys + μ.
#
# Measured (issue note): under the mild and the hardware gap the targets are dominated by the
# noise of the estimated accelerations (held-out RMSE of H^e itself 6.5 N / 3.1 N m on the x / θ1
# rows, mild). With gp_inputs "q,v" the GP learns nothing beyond that noise (held-out RMSE equal
# to the physical model's) and the loop balances as with the physical model; with "q,v,a_a" it
# fits the x row through the measured cart acceleration (12.5 → 5.9 N, hardware) and the
# correction feeds that noisy acceleration back into the input: the cart falls (1.8 s hardware,
# 0.9 s mild). Default "q,v".
#
# Since then the default formulation is ``inertial`` (diagrams/cart3_id.py): the cascade runs on the
# robot identified from the data runs (inertial parameters, linear in the URDF's features), which
# holds the hardware gap where the URDF's cascade is linearly unstable (docs/gp.md#triple-cart-reproduce-ceic-gp).

try:  # the GP package is optional for the rest of this module
    from eic_drake.gp.data import input_dims
    from .cart3_data import data_reference, training_scenario
    from eic_drake.gp.estimator import gp_extra
    from eic_drake.gp.fit import fit_gp
    from eic_drake.gp.regression import GpResidual
    from eic_drake.gp.cache import cached_arrays, cached_or_trained, settings_hash
    from eic_drake.gp.training import TRAINING_VERSION
    _HAVE_GP = True
except ImportError:  # pragma: no cover - registered only when the GP package is there
    _HAVE_GP = False


@dataclasses.dataclass
class CeicGpScenario(CeicScenario):
    """The flat CEIC on a GP-corrected physical model: ``points`` training points drawn from
    ``data_runs`` data runs of ``data_duration`` s (reference × ``[amplitude, frequency]``)
    with an input ``dither`` (``[amplitude N, frequency rad/s]`` terms).

    Attributes
    ----------
    points : int
        GP training points.
    data_duration : float
        Seconds per data run.
    data_runs : list of [float, float]
        Per data run, the reference's ``[amplitude factor, frequency factor]``.
    dither : list of [float, float]
        Input dither terms ``[amplitude (N), frequency (rad/s)]``.
    gp_inputs : str
        GP input set of the ``plain`` formulation.
    gp_formulation : str
        ``inertial`` (identified robot) or ``plain`` (GP over the URDF).
    id_rounds : int
        Identification rounds.
    id_prior : float
        Relative prior standard deviation of the inertial parameters.
    training_gap_options : dict, optional
        Gap options of the data runs (default: the run's).
    """

    points: int = 500
    data_duration: float = 20.0
    data_runs: list[list[float]] = dataclasses.field(
        default_factory=lambda: [[1.0, 1.0], [0.6, 1.4], [1.25, 0.7]])
    dither: list[list[float]] = dataclasses.field(default_factory=lambda: [[2.0, 5.0], [1.5, 11.0]])
    #: GP inputs (``eic_drake.gp.data.INPUT_SETS``): ``q,v`` keeps the noisy measured
    #: accelerations out of the control (see the issue note).
    gp_inputs: str = "q,v"
    #: ``inertial``: the cascade on the robot identified from the data runs (the URDF's
    #: mass-matrix and gravity features, re-weighted; :mod:`eic_drake.diagrams.cart3_id`);
    #: ``plain``: a GP on ``gp_inputs`` over the URDF (the previous formulation).
    gp_formulation: str = "inertial"
    #: Most identification rounds (``inertial``): round 1 collects with the URDF's cascade, the
    #: next ones with the previous round's model; they stop at the first identified model whose
    #: data runs all balance.
    id_rounds: int = 4
    #: Relative prior standard deviation of the identified inertial parameters.
    id_prior: float = 0.25
    #: Reality-gap options of the data runs when they differ from the run's (``analyze`` and the
    #: run's linearised metrics turn noise and friction off in the loop but keep the model).
    training_gap_options: Optional[dict] = None

    def validate(self):
        super().validate()
        if self.gp_formulation not in ("inertial", "plain"):
            raise ConfigurationError(f"gp_formulation must be 'inertial' or 'plain', got '{self.gp_formulation}'")
        if not (isinstance(self.id_rounds, int) and self.id_rounds >= 1):
            raise ConfigurationError(f"id_rounds must be an integer >= 1, got {self.id_rounds}")
        if not (np.isfinite(self.id_prior) and self.id_prior > 0):
            raise ConfigurationError(f"id_prior must be > 0, got {self.id_prior}")
        if self.gp_inputs not in ("q,v", "q,v,a_a", "q,v,a"):
            raise ConfigurationError(f"gp_inputs must be 'q,v', 'q,v,a_a' or 'q,v,a', got '{self.gp_inputs}'")
        if not (isinstance(self.points, int) and self.points >= 5):
            raise ConfigurationError(f"points must be an integer >= 5, got {self.points}")
        if not (self.data_duration > 1.0):
            raise ConfigurationError(f"data_duration must be > 1 s, got {self.data_duration}")
        if not self.data_runs or any(len(r) != 2 or not (r[0] > 0 and r[1] > 0) for r in self.data_runs):
            raise ConfigurationError(f"data_runs needs [amplitude factor, frequency factor] pairs, got {self.data_runs}")
        return self


def _data_key(scenario: CeicGpScenario) -> dict:
    scenario = training_scenario(scenario)
    return {"robot": scenario.robot, "gap": scenario.gap, "gap_options": scenario.gap_options, "seed": scenario.seed,
            "rate": scenario.rate, "estimator_bandwidth": scenario.estimator_bandwidth,
            "input_limit": scenario.input_limit, "reference": data_reference(scenario), "gains": [TUNED_A, TUNED_B],
            "data_duration": scenario.data_duration, "data_runs": scenario.data_runs, "dither": scenario.dither,
            "cart3_data_version": 1}


def collect_cart_data(scenario: CeicGpScenario, model: Optional[DynamicsModel] = None):
    """Data runs of the cart for the ``plain`` GP: :func:`eic_drake.diagrams.cart3_data.collect_cart_data`.

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario.
    model : DynamicsModel, optional
        The model of the data controller and of the targets (default: the physical model).
    """
    from .cart3_data import collect_cart_data as collect

    return collect(scenario, cart_model(scenario) if model is None else model, (TUNED_A, TUNED_B), SMALL_INITIAL_STATE)


def cart_gp_model(scenario: CeicGpScenario, progress: bool = False) -> GpResidual:
    """The cart's GP residual, through the GP package's cache (:mod:`eic_drake.gp.cache`, docs/gp.md).

    Only the cart-specific parts are here (the data runs of :func:`collect_cart_data` and the
    fit); the settings hash, the load-or-train-and-save step and the atomic writes are the
    library's. The data runs are cached too (``triple_cart-data-<key>.npz``), so models with
    other ``points`` or ``gp_inputs`` reuse them.

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario.
    progress : bool
        Progress lines on stderr.
    """
    data_key = settings_hash(_data_key(scenario))
    key = settings_hash({"data": data_key, "points": scenario.points, "inputs": scenario.gp_inputs,
                         "training_version": TRAINING_VERSION})

    def collect():
        if progress:
            print("  collecting cart data for the GP ...", file=sys.stderr, flush=True)
        X, Y, _ = collect_cart_data(scenario)
        return {"X": X, "Y": Y}

    def train():
        data = cached_arrays(f"triple_cart-data-{data_key}.npz", collect, ("X", "Y"), progress)
        return _fit_cart_gp(scenario, data["X"], data["Y"], key)

    return cached_or_trained(f"triple_cart-physical-N{scenario.points}-{key}.npz", key, GpResidual,
                             train, platform="triple_cart", nominal="physical", progress=progress)


def _fit_cart_gp(scenario: CeicGpScenario, X: np.ndarray, Y: np.ndarray, key: str) -> GpResidual:
    """Fit the cart's GP on a seeded draw of ``points`` samples, with its held-out error."""
    rng = np.random.default_rng([int(scenario.seed), 31337])
    order = rng.permutation(len(X))
    train, test = order[:scenario.points], order[scenario.points:scenario.points + 2000]
    partition = partition_of(make_plant(scenario.robot))
    names = list(partition.joint_names)
    meta = {"platform": "triple_cart", "nominal": "physical", "key": key, "seed": int(scenario.seed),
            "N": int(scenario.points), "inputs": scenario.gp_inputs,
            "input_names": [f"{p}[{nm}]" for p in ("q", "v", "a") for nm in names],
            "output_names": [f"H^e[{nm}]" for nm in names], "unit": "N",
            "coordinates": "plant joint coordinates (relative angles)"}
    model = fit_gp(X[train], Y[train], metadata=meta, seed=scenario.seed,
                   input_dims=input_dims(partition, scenario.gp_inputs))
    err = Y[test] - model.predict_batch(X[test])
    model.metadata["held_out"] = [{"channel": meta["output_names"][c],
                                   "gp_rmse": float(np.sqrt(np.mean(err[:, c] ** 2))),
                                   "physical_rmse": float(np.sqrt(np.mean(Y[test, c] ** 2)))}
                                  for c in range(Y.shape[1])]
    return model


def build_ceic_gp(scenario: CeicGpScenario) -> Setup:
    """Closed loop of the flat CEIC on ``CorrectedDynamics(physical, gp)``.

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario.
    """
    from eic_drake.dynamics import CorrectedDynamics

    if scenario.gp_formulation == "inertial":
        from .cart3_id import cart_identification

        model, info = cart_identification(scenario, _data_key(scenario), (TUNED_A, TUNED_B), SMALL_INITIAL_STATE,
                                          progress=True)
        model.identification = info
        return build_ceic(scenario, model)
    gp = cart_gp_model(scenario, progress=True)
    model = CorrectedDynamics(cart_model(scenario), gp)
    return build_ceic(scenario, model, extra=gp_extra(gp, wire_variance=False))


def cart3_ceic_gp_scenario() -> CeicGpScenario:
    """Default of ``cart3-ceic-gp``: ``cart3-ceic-tuned`` on the GP-corrected model."""
    base = cart3_ceic_tuned_scenario()
    return CeicGpScenario(**{f.name: getattr(base, f.name) for f in dataclasses.fields(CeicScenario)})


def cart3_gp_metrics(result) -> dict:
    """:func:`cart3_metrics` plus the GP's held-out error (``gp_held_out``).

    Parameters
    ----------
    result : RunResult
        A ``cart3-ceic-gp`` run.
    """
    out = cart3_metrics(result)
    model = getattr(result.setup.loop.controller, "model", None)
    if getattr(model, "identification", None) is not None:
        out["identification"] = model.identification
    gp = getattr(model, "residual", None)
    if gp is not None and "held_out" in gp.metadata:
        out["gp_held_out"] = gp.metadata["held_out"]
    return out


if _HAVE_GP:
    cart3_ceic_gp = Experiment("cart3-ceic-gp", "triple cart, our flat cascade on the GP-corrected physical model",
                               cart3_ceic_gp_scenario, build_ceic_gp, cart3_gp_metrics)
