"""Training data for the GP residual: an exciting, stabilising run of the simulated robot.

docs/gp.md, paper 000 section 6.1. The robot *with the reality gap* (parameter errors,
friction, encoders, noise, delay, the DC motor) runs under an exciting, stabilising
controller (``DataSettings.controller``):

- ``lqr`` (the Furuta's default, the paper's choice): state feedback
  ``u = u* − K (x − x^t) + d(t)``, ``x^t = [q_a^t; q_u^t; q̇_a^t; q̇_u^t]``, ``K`` a discrete LQR
  on the physical model linearised at the upright
  (:func:`eic_drake.controllers.lqr.design_lqr`), ``q_a^t`` a sum of sinusoids (the paper's
  ``θ1^t``), ``q_u^t`` a small sum of sinusoids at other frequencies (the paper's ``θ2^t``:
  it moves the pendulum off its balance manifold, so that the data separate the effect of
  ``q_u`` from that of ``q̈_a``) and an input dither ``d(t)`` (sum of sinusoids);
- ``peic`` (the leg's default): the physical-model PEIC (``q_au = θ2``, docs/findings.md's
  recipe) on the paper's reference plus a small input dither (:class:`DitheredController`).
  An LQR linearised at the upright loses the leg within 2 s on references of the paper's
  size (0.5 rad at 1.5 rad/s, 0.4 rad at 3 rad/s) with or without the gap (measured over
  nine weight choices), so the data come from the controller family that can follow them;
  PEIC itself falls with extra reference terms or a dither of 0.2 N m under the
  ``hardware`` gap, hence the plain reference and a 0.05 N m dither.

The training set holds what
the controller sees: the state estimator's ``q̂, q̂̇, q̂̈`` (log keys ``q_est``, ``v_est``,
``a_est``) and the applied (saturated) ``u``. The targets are

    H^e = B ũ − D̄(q̂) q̂̈ − H̄(q̂, q̂̇)                                  (paper eq. 12–13)

for the chosen nominal model, in plant coordinates, where ``ũ`` is the applied input passed
through the *same* filter ``F`` that turns true accelerations into ``q̂̈`` (the estimator's
α-β-γ filter run on the input's double integral, :func:`filter_like_acceleration`).
Without it the targets compare a 400 Hz input with a 150 rad/s-filtered acceleration; on
the Furuta log (``hardware`` gap) the spread of ``u − (D q̂̈ + H)`` under the exact physical
model drops from 1.79 V to 0.48 V with it (measured; no shift of the filtered input fits
better). For the same reason the training inputs ``q̂, q̂̇`` go through ``F`` too
(``filter_inputs``): then ``(F q̂, F q̂̇, q̂̈)`` are a position, its velocity and its
acceleration with one common lag (``q̂̈ = d²/dt² F q``), and the relation
``F u ≈ D q̂̈ + H(F q̂, F q̂̇)`` the GP learns is the robot's; with unfiltered ``q̂`` the
acceleration lags the position by the filter's delay (≈ 20 ms at 150 rad/s) and, on the
Furuta, the learned gravity slope of the unactuated row nearly cancels the nominal one.
At run time the GP is evaluated at the controller's (unfiltered) estimates.

Inputs of the GP (:data:`INPUT_SETS`). ``"q,v,a_a"`` (the default) is ``[q; q̇; q̈_a]``:
the unactuated accelerations are left out. With them (``"q,v,a"``, the paper's literal
``x = [q; q̇; q̈]``) the unactuated target ``H^e_u = −D̄_ua q̂̈_a − D̄_uu q̂̈_u − H̄_u`` is an exact,
noise-free function of the input, the GP learns it (held-out error ~1e-6) and the corrected
unactuated row ``D̄_u q̈ + H̄_u + μ_u`` vanishes identically: the BEM problem of paper
eq. 17 has every ``q_u`` as a solution. Without ``q̈_u`` the GP learns
``E[H^e_u | q, q̇, q̈_a]``, and the corrected row is the true one scaled by ``D̄_uu / D_uu``
(the physics fixes ``q̈_u`` from the rest), so the BEM is that of the robot.

Points: ``points`` (default 500) samples drawn at random (seeded) from the log after
``skip`` seconds; a disjoint random set is kept for the held-out error.
"""

import dataclasses
import sys
from typing import Optional

import numpy as np

from ..closed_loop import build_closed_loop
from ..controllers.eic import EicGains, make_eic_family_controller
from ..dynamics import DynamicsModel, MultibodyDynamics
from ..errors import ConfigurationError
from ..gap import gap_preset
from ..motor import DcMotorParameters
from ..nominal import NOMINAL_MODELS as PAPER_NOMINAL_MODELS, nominal_model
from ..robots import make_plant, partition_of
from ..scenario import robot_name
from ..simulation import simulate
from ..trajectory import SumOfSinusoids
from .cache import settings_hash
from .estimator import acceleration_extra
from .excitation import DitheredController, ExcitationController  # noqa: F401  (re-exported)
from .filtering import filter_like_acceleration  # noqa: F401  (re-exported)

#: Nominal models the GP experiments accept (the one table: :data:`eic_drake.nominal.NOMINAL_MODELS`).
NOMINAL_MODELS = PAPER_NOMINAL_MODELS


#: GP formulations: name -> description (docs/gp.md#formulations).
FORMULATIONS = {
    "structured": "H^e = A(q) q̈ + b(q, q̇); D̂ = D̄ + A, Ĥ = H̄ + b at the commanded acceleration",
    "structured-iv": "as structured, with A a constant from 2SLS on the known excitation (instrumental variables) "
                     "and a physical basis (URDF gravity shape, viscous, Coulomb) under a GP b(q, q̇)",
    "inertial-iv": "as structured-iv, with the URDF's per-body mass, inertia and centre-of-mass factors "
                   "identified by ridge 2SLS as the basis (nominal physical only; docs/gp.md#inertial-basis)",
    "literal": "H^gp = H̄ + μ([q; q̇; q̈]) at the measured acceleration (time-delay control: needs ρ(I − D⁻¹D̄) < 1)",
}

#: GP input sets: name -> description.
INPUT_SETS = {
    "q,v,a_a": "[q; q̇; q̈_a] (unactuated accelerations left out: non-degenerate BEM)",
    "q,v,a": "[q; q̇; q̈] (the paper's literal input: degenerate BEM, see module docstring)",
    "q,v": "[q; q̇] (no accelerations: no feedback of the measured acceleration through μ)",
}


@dataclasses.dataclass
class DataSettings:
    """How the training data are collected (everything a trained model depends on).

    Attributes
    ----------
    robot : str
        Shipped robot (``furuta``, ``leg3``).
    nominal : str
        Nominal model (:data:`NOMINAL_MODELS`: the papers' and ``leg3_riser``).
    gap : str
        Reality-gap preset of the simulated robot.
    gap_options : dict
        Overrides of single reality-gap options (as the scenarios' ``gap_options``).
    seed : int
        Seed of the gap, the sensor noise and the sample draw.
    duration : float
        Simulated seconds of the data run.
    skip : float
        Seconds discarded at the start (transient).
    rate, estimator_bandwidth, input_limit : float
        As in the experiments (the data must see what the controller sees).
    motor : bool
        DC motor between amplifier and arm (input in volts).
    coordinates : str
        ``joint`` or ``absolute`` (controller coordinates of the data controller).
    controller : str
        ``lqr`` or ``peic`` (see the module docstring).
    reference : list
        Sum-of-sinusoid terms ``[A, ω, φ]`` per actuated coordinate (partition order).
    unactuated_target : list
        Terms per unactuated coordinate (``q_u^t``).
    dither : list
        Input dither terms per input (controller units).
    runs : list
        One data run per entry ``[amplitude factor, frequency factor, phase offset]`` of
        the reference (each ``duration`` seconds; the logs are concatenated).
    lqr_q, lqr_r : list
        Diagonal LQR weights (``[q; q̇]`` controller coordinates; inputs).
    inputs : str
        GP input set (:data:`INPUT_SETS`).
    filter_inputs : bool
        Pass the training inputs ``q̂, q̂̇`` through the same filter as ``ũ`` (see the
        module docstring).
    formulation : str
        ``literal`` (the paper's ``μ([q; q̇; q̈])`` at the measured acceleration,
        :class:`~eic_drake.gp.regression.GpResidual`) or ``structured``
        (``A(q) q̈ + b(q, q̇)``, :class:`~eic_drake.gp.structured.StructuredGp`); see
        docs/gp.md#formulations. Part of the cache key.
    select_channels : bool
        Keep a channel's correction only if it lowers the held-out RMSE by at least
        :data:`eic_drake.gp.training.SELECTION_MARGIN` (else that channel predicts 0 and
        the nominal row is kept; validation-based model selection, not in the paper). On
        the Furuta with ``S^n1`` the unactuated channel's GP is no better than zero on
        held-out data and, with the paper's unfiltered inputs, its mean loses balance in
        the first second.
    """

    robot: str = "furuta"
    nominal: str = "n1"
    gap: str = "hardware"
    gap_options: dict = dataclasses.field(default_factory=dict)
    seed: int = 0
    duration: float = 60.0
    skip: float = 2.0
    rate: float = 400.0
    estimator_bandwidth: float = 150.0
    input_limit: float = 10.0
    motor: bool = True
    coordinates: str = "joint"
    controller: str = "lqr"
    reference: list = dataclasses.field(default_factory=list)
    unactuated_target: list = dataclasses.field(default_factory=list)
    dither: list = dataclasses.field(default_factory=list)
    runs: list = dataclasses.field(default_factory=lambda: [[1.0, 1.0, 0.0]])
    lqr_q: list = dataclasses.field(default_factory=list)
    lqr_r: list = dataclasses.field(default_factory=list)
    inputs: str = "q,v,a_a"
    filter_inputs: bool = True
    select_channels: bool = True
    formulation: str = "literal"

    def validate(self):
        if robot_name(self.robot) not in DEFAULTS:
            raise ConfigurationError(f"GP data collection is set up for {', '.join(DEFAULTS)}, "
                                     f"not '{self.robot}'")
        if self.nominal not in NOMINAL_MODELS and self.nominal != "physical":
            raise ConfigurationError(f"unknown nominal model '{self.nominal}': use one of "
                                     f"{', '.join(NOMINAL_MODELS)} or physical")
        platform = NOMINAL_MODELS[self.nominal][0] if self.nominal != "physical" else robot_name(self.robot)
        if platform != robot_name(self.robot):
            raise ConfigurationError(f"nominal model '{self.nominal}' is for platform '{platform}', "
                                     f"not '{self.robot}'")
        if self.controller not in ("lqr", "peic"):
            raise ConfigurationError(f"data controller must be 'lqr' or 'peic', got '{self.controller}'")
        if self.formulation not in FORMULATIONS:
            raise ConfigurationError(f"unknown GP formulation '{self.formulation}': use one of {', '.join(FORMULATIONS)}")
        if self.formulation == "inertial-iv" and self.nominal != "physical":
            raise ConfigurationError(f"gp_formulation inertial-iv identifies the URDF's inertial parameters: it needs "
                                     f"nominal physical, not '{self.nominal}'")
        if self.inputs not in INPUT_SETS:
            raise ConfigurationError(f"unknown GP input set '{self.inputs}': use one of {', '.join(INPUT_SETS)}")
        for key in ("duration", "rate", "estimator_bandwidth", "input_limit"):
            if not (np.isfinite(getattr(self, key)) and getattr(self, key) > 0):
                raise ConfigurationError(f"data setting '{key}' must be positive, got {getattr(self, key)}")
        if not (0 <= self.skip < self.duration):
            raise ConfigurationError(f"skip must be in [0, duration), got {self.skip}")
        self.reality_gap()
        return self

    def reality_gap(self):
        """The simulated robot's gap: the preset with ``gap_options`` applied."""
        gap = gap_preset(self.gap, self.robot)  # the robot file's own description, not its stem
        fields = {f.name for f in dataclasses.fields(type(gap))}
        for key, value in self.gap_options.items():
            if key not in fields:
                raise ConfigurationError(f"unknown reality-gap option '{key}': use one of {', '.join(sorted(fields))}")
            setattr(gap, key, type(getattr(gap, key))(value))
        return gap.validate()

    def key(self) -> str:
        """A short hash of every setting (the cache key of a trained model)."""
        return settings_hash(dataclasses.asdict(self))


#: Seconds of a fallen data run dropped before its fall (docs/gp.md#data): the samples of the
#: fall itself are not the robot's balancing behaviour.
FALL_MARGIN = 0.5

#: Gains of the ``peic`` data controller (docs/findings.md's leg recipe).
DATA_PEIC_GAINS = (15.0, 3.0, 1000.0, 100.0)

#: Per-platform defaults of the data run (the experiments' rates, estimators and limits).
DEFAULTS = {
    "furuta": dict(
        nominal="n1", rate=400.0, estimator_bandwidth=150.0, input_limit=10.0, motor=True, coordinates="joint",
        reference=[[[0.5, 0.8, 0.0], [0.3, 1.6, 0.5], [0.2, 2.7, 1.0]]],
        unactuated_target=[[[0.03, 3.7, 0.0], [0.02, 6.1, 1.3]]],
        dither=[[[0.3, 11.0, 0.0], [0.2, 17.0, 2.0]]],
        lqr_q=[100.0, 50.0, 2.0, 1.0], lqr_r=[1.0]),
    "leg3": dict(
        nominal="leg3", rate=200.0, estimator_bandwidth=100.0, input_limit=20.0, motor=False, coordinates="absolute",
        controller="peic",
        reference=[[[0.5, 1.5, 0.0]], [[0.4, 3.0, 0.0]]],
        unactuated_target=[],
        dither=[[[0.02, 9.0, 0.0]], [[0.05, 7.0, 0.0], [0.03, 13.0, 1.0]]],
        duration=15.0, skip=0.5,
        runs=[[1.0, 1.0, 0.0], [0.85, 0.9, 0.7], [0.7, 1.1, 2.8], [0.9, 0.8, 4.0], [1.0, 0.9, 5.0], [0.6, 1.2, 1.2]],
        lqr_q=[], lqr_r=[]),
}


def default_settings(robot: str, **overrides) -> DataSettings:
    """The data settings of a platform, with ``overrides`` (``DataSettings`` fields).

    Parameters
    ----------
    robot : str
        ``furuta`` or ``leg3`` (the platforms with data defaults).
    **overrides
        :class:`DataSettings` fields; ``None`` values keep the default.
    """
    name = robot_name(robot)
    if name not in DEFAULTS:
        raise ConfigurationError(f"GP data collection is set up for {', '.join(DEFAULTS)}, not '{robot}'")
    fields = {f.name for f in dataclasses.fields(DataSettings)}
    for key in overrides:
        if key not in fields:
            raise ConfigurationError(f"unknown data setting '{key}' (known: {', '.join(sorted(fields))})")
    values = dict(DEFAULTS[name], robot=name)
    values.update({k: v for k, v in overrides.items() if v is not None})
    return DataSettings(**values).validate()


# ----------------------------------------------------------------------------- models

def coordinate_change_of(settings: DataSettings, partition):
    """``(J, names)`` of the settings' coordinates (as :func:`eic_drake.eic_setup.coordinate_change`).

    Parameters
    ----------
    settings : DataSettings
        Its ``coordinates`` and ``robot``.
    partition : Partition
        The robot's partition.
    """
    from ..dynamics import absolute_angle_change

    if settings.coordinates == "joint":
        return None, None
    from ..robot_description import absolute_chains

    chains = absolute_chains(settings.robot)
    J = absolute_angle_change(partition, chains)
    return J, [f"{nm}_abs" if nm in chains else nm for nm in partition.joint_names]


def nominal_for(settings_or_robot, nominal: Optional[str] = None, coordinates: str = "joint",
                motor: bool = False, input_limit: float = 10.0):
    """The nominal model (in the controller coordinates of the experiments).

    ``physical`` is the URDF's own model (:class:`~eic_drake.dynamics.MultibodyDynamics`,
    behind the DC motor's map when ``motor``): the GP then learns the reality gap alone.

    Parameters
    ----------
    settings_or_robot : DataSettings or str
        Data settings (their robot, nominal model, coordinates, motor and limit are used)
        or a robot name.
    nominal : str, optional
        Nominal model name (with a robot name).
    coordinates : str
        ``joint`` or ``absolute`` (with a robot name).
    motor : bool
        ``physical`` behind the DC motor's voltage map (with a robot name).
    input_limit : float
        The motor's voltage limit (with a robot name).
    """
    if isinstance(settings_or_robot, DataSettings):
        st = settings_or_robot
        robot, nominal, coordinates, motor, input_limit = st.robot, st.nominal, st.coordinates, st.motor, st.input_limit
    else:
        robot = settings_or_robot
    plant = make_plant(robot)
    partition = partition_of(plant)
    J, names = (None, None)
    if coordinates == "absolute":
        J, names = coordinate_change_of(DataSettings(robot=robot, nominal="physical", coordinates="absolute"),
                                        partition)
    if nominal == "physical":
        actuator = DcMotorParameters(voltage_limit=input_limit).actuator_map() if motor else None
        return MultibodyDynamics(plant, J, names, actuator=actuator, name="physical (nominal)")
    return nominal_model(nominal, partition, coordinate_change=J, coordinate_names=names)


def input_names(partition) -> list:
    """Names of the query ``x = [q; q̇; q̈]`` (plant order).

    Parameters
    ----------
    partition : Partition
        The robot's partition.
    """
    j = list(partition.joint_names)
    return [f"q[{nm}]" for nm in j] + [f"v[{nm}]" for nm in j] + [f"a[{nm}]" for nm in j]


def input_dims(partition, inputs: str) -> list:
    """Indices of ``x`` used by the GP for an input set.

    Parameters
    ----------
    partition : Partition
        The robot's partition.
    inputs : str
        An input set of :data:`INPUT_SETS`.
    """
    N = len(partition.joint_names)
    if inputs == "q,v,a":
        return list(range(3 * N))
    if inputs == "q,v":
        return list(range(2 * N))
    if inputs == "q,v,a_a":
        return list(range(2 * N)) + [2 * N + i for i, a in enumerate(partition.actuated) if a]
    raise ConfigurationError(f"unknown GP input set '{inputs}': use one of {', '.join(INPUT_SETS)}")


# ----------------------------------------------------------------------------- collection

@dataclasses.dataclass
class DataLog:
    """A data run: times, the GP's training inputs ``q, q̇`` (the estimates, passed through the
    acceleration filter when ``settings.filter_inputs``) and ``q̈`` (the estimate), the
    applied and the filtered ``u`` (plant order).

    Attributes
    ----------
    settings : DataSettings
        How the data were collected.
    t : (T,) ndarray
        Sample times (s, within each run).
    q, v, a : (T, N) ndarray
        The GP's inputs: positions, velocities, accelerations (plant order).
    u : (T, n) ndarray
        Applied input (controller units).
    u_filtered : (T, n) ndarray
        ``u`` through the acceleration filter (:func:`filter_like_acceleration`).
    q_true : (T, N) ndarray
        True plant positions.
    status : str
        ``ok``, or ``partial: ...`` naming the data runs that fell (their samples up to
        :data:`FALL_MARGIN` s before the fall are kept; :func:`collect`).
    wall_s : float
        Wall-clock seconds of the runs.
    partition : Partition
        The robot's partition.
    """

    settings: DataSettings
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    u: np.ndarray
    u_filtered: np.ndarray
    q_true: np.ndarray
    status: str
    wall_s: float
    partition: object

    @property
    def x(self) -> np.ndarray:
        """Queries ``[q; q̇; q̈]`` (T × 3N)."""
        return np.hstack([self.q, self.v, self.a])


def varied_reference(reference: list, variation) -> list:
    """Reference terms with amplitudes × ``a``, frequencies × ``w`` and the phases of actuated
    coordinate ``j`` shifted by ``j φ`` (``variation = [a, w, φ]``: the shape of a
    multi-joint reference changes, not only its size and speed).

    Parameters
    ----------
    reference : list
        Sum-of-sinusoid terms per actuated coordinate.
    variation : sequence of float
        ``[a, w, φ]``.
    """
    a, w, phi = (list(variation) + [1.0, 1.0, 0.0][len(variation):])[:3]
    out = []
    for j, terms in enumerate(reference):
        out.append([[float(t[0]) * a, float(t[1]) * w, (float(t[2]) if len(t) > 2 else 0.0) + j * phi]
                    for t in terms])
    return out


def collect(settings: DataSettings, progress: bool = False) -> DataLog:
    """Run the robot with the reality gap under the data controller and log it.

    One run of ``duration`` seconds per entry of ``settings.runs`` (the reference with
    amplitudes, frequencies and phases varied, the paper's "we changed the frequency of
    sinusoidal waves"); the logs are concatenated (``t`` is the time within each run).

    Parameters
    ----------
    settings : DataSettings
        The data runs.
    progress : bool
        Progress lines on stderr.

    Returns
    -------
    DataLog

    A data run that loses balance keeps its samples up to :data:`FALL_MARGIN` s before the
    fall (at least its first sample, so that the runs keep their indices) and the log's
    ``status`` names it; the other runs are complete.

    Raises
    ------
    ConfigurationError
        If every data run loses balance (the settings do not stabilise the robot).
    """
    settings.validate()
    motor = DcMotorParameters(voltage_limit=settings.input_limit) if settings.motor else None
    plant = make_plant(settings.robot)
    partition = partition_of(plant)
    J, names = coordinate_change_of(settings, partition)
    model = MultibodyDynamics(plant, J, names, actuator=motor.actuator_map() if motor else None)

    def factory(_partition):
        if settings.controller == "lqr":
            return ExcitationController(model, settings.rate, settings.lqr_q, settings.lqr_r,
                                        settings.unactuated_target, settings.dither)
        base = make_eic_family_controller("peic", model, EicGains(*DATA_PEIC_GAINS), settings.rate,
                                          q_au=["theta2"], bem_velocity="reference")
        return DitheredController(base, settings.dither, 1.0 / settings.rate)

    N = len(partition.joint_names)
    parts, fell = [], []
    wall = 0.0
    for r, variation in enumerate(settings.runs or [[1.0, 1.0, 0.0]]):
        terms = varied_reference(settings.reference, variation)
        loop = build_closed_loop(settings.robot, factory, rate=settings.rate, gap=settings.reality_gap(),
                                 seed=settings.seed, reference_terms=terms, input_limit=settings.input_limit,
                                 estimator_bandwidth=settings.estimator_bandwidth, motor=motor,
                                 extra=acceleration_extra)
        # Start on the reference with the unactuated links upright (controller coordinates).
        qd, qd_dot, _ = SumOfSinusoids(terms).evaluate(0.0)
        q0 = model.coordinates.to_plant(np.concatenate([qd, np.zeros(partition.m)]))
        v0 = model.coordinates.to_plant(np.concatenate([qd_dot, np.zeros(partition.m)]))
        if progress:
            print(f"  data run {r + 1}/{len(settings.runs or [0])}: reference × {variation}", file=sys.stderr, flush=True)
        log = simulate(loop, settings.duration, q0, v0, label="data")
        if log.status == "interrupted":
            raise KeyboardInterrupt("data run interrupted")
        keep = len(log.t)
        if log.status != "ok":
            fell.append(f"run {r + 1} (reference × {variation}) fell at {log.diverged_at:.2f} s ({log.reason})")
            if len(fell) == len(settings.runs or [0]):
                raise ConfigurationError(f"every data run on {settings.robot} lost balance; the last: "
                                         f"{fell[-1]}: change the excitation")
            if progress:
                print(f"  data {fell[-1]}: its samples up to {FALL_MARGIN:g} s before the fall are kept",
                      file=sys.stderr, flush=True)
            keep = max(1, int(np.searchsorted(log.t, log.diverged_at - FALL_MARGIN)))
        T, bw = 1.0 / settings.rate, settings.estimator_bandwidth
        u_f = filter_like_acceleration(log.u, T, bw)
        q, v = log.estimate[:, :N], log.estimate[:, N:]
        if settings.filter_inputs:
            q, v = filter_like_acceleration(q, T, bw), filter_like_acceleration(v, T, bw)
        # The filters are causal: cutting after filtering keeps the samples before the cut as they are.
        parts.append(tuple(x[:keep] for x in (log.t, q, v, log.extra["a_est"], log.u, u_f, log.state[:, :N])))
        wall += log.wall_s
    cat = [np.concatenate([p[k] for p in parts]) for k in range(7)]
    status = "ok" if not fell else "partial: " + "; ".join(fell)
    return DataLog(settings, *cat[:6], cat[6], status, wall, partition)


def residual_targets(data: DataLog, nominal: DynamicsModel) -> np.ndarray:
    """``H^e = B τ(ũ) − D̄(q̂) q̂̈ − H̄(q̂, q̂̇)`` (T × N, plant coordinates).

    ``τ(ũ)`` is the nominal model's input map (the identity for the papers' nominal
    models, in their units; the motor's ``a ũ − c q̂̇_a`` for ``physical`` on the Furuta).

    Parameters
    ----------
    data : DataLog
        The data runs.
    nominal : DynamicsModel
        The nominal model (:func:`nominal_for`).
    """
    B = data.partition.actuation_matrix()
    order = nominal.coordinates.input_order
    if not np.allclose(order, np.eye(order.shape[0])):
        raise ConfigurationError("residual targets need the actuation input in partition order")
    act = [data.partition.joint_names.index(nm) for nm in data.partition.actuator_joint_order]
    out = np.empty_like(data.q)
    for k in range(len(data.t)):
        D, H = nominal.plant_dynamics(data.q[k], data.v[k])
        tau = nominal.actuator.force(data.u_filtered[k], data.v[k, act])
        out[k] = B @ tau - D @ data.a[k] - H
    return out


def draw(data: DataLog, points: int, seed: int, held_out: int = 2000):
    """Seeded random draw of ``points`` training and up to ``held_out`` disjoint test indices.

    Parameters
    ----------
    data : DataLog
        The data (samples after ``settings.skip`` are usable).
    points : int
        Training points.
    seed : int
        Seed of the draw.
    held_out : int
        Test points at most.
    """
    usable = np.flatnonzero(data.t >= data.settings.skip)
    if points < 5:
        raise ConfigurationError(f"points must be at least 5, got {points}")
    if usable.size < points + 10:
        raise ConfigurationError(f"the data run has {usable.size} usable samples after {data.settings.skip} s, "
                                 f"fewer than points + 10 = {points + 10}: lengthen the data run")
    order = np.random.default_rng([int(seed), 31337]).permutation(usable)
    return np.sort(order[:points]), np.sort(order[points:points + held_out])
