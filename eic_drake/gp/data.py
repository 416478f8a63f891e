"""Training data for the GP residual: an exciting, stabilising run of the simulated robot.

SPEC.md 4, paper 000 section 6.1. The robot *with the reality gap* (parameter errors,
friction, encoders, noise, delay, the DC motor) runs under an exciting, stabilising
controller (``DataSettings.controller``):

- ``lqr`` (the Furuta's default, the paper's choice): state feedback
  ``u = u* − K (x − x^t) + d(t)``, ``x^t = [q_a^t; q_u^t; q̇_a^t; q̇_u^t]``, ``K`` a discrete LQR
  on the physical model linearised at the upright
  (:func:`eic_drake.controllers.lqr.design_lqr`), ``q_a^t`` a sum of sinusoids (the paper's
  ``θ1^t``), ``q_u^t`` a small sum of sinusoids at other frequencies (the paper's ``θ2^t``:
  it moves the pendulum off its balance manifold, so that the data separate the effect of
  ``q_u`` from that of ``q̈_a``) and an input dither ``d(t)`` (sum of sinusoids);
- ``peic`` (the leg's default): the physical-model PEIC (``q_au = θ2``, SPEC.md 11's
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
through the *same* filter that turns true accelerations into ``q̂̈`` (the estimator's
α-β-γ filter run on the input's double integral, :func:`filter_like_acceleration`).
Without it the targets compare a 400 Hz input with a 150 rad/s-filtered acceleration; on
the Furuta log (``hardware`` gap) the spread of ``u − (D q̂̈ + H)`` under the exact physical
model drops from 1.79 V to 0.48 V with it (measured; no shift of the filtered input fits
better).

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
import hashlib
import json
import math
import time
from typing import Optional

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, MatrixGain, ZeroOrderHold

from ..closed_loop import build_closed_loop
from ..controllers.eic import EicGains, make_eic_family_controller
from ..controllers.lqr import design_lqr
from ..dynamics import DynamicsModel, MultibodyDynamics
from ..eic_setup import ABSOLUTE_CHAINS
from ..errors import ConfigurationError
from ..estimator import observer_matrices
from ..gap import gap_preset
from ..motor import DcMotorParameters
from ..nominal import NOMINAL_MODELS, nominal_model
from ..robots import make_plant, partition_of
from ..scenario import robot_name
from ..simulation import simulate
from ..trajectory import SumOfSinusoids
from .estimator import acceleration_extra

#: GP input sets: name -> description.
INPUT_SETS = {
    "q,v,a_a": "[q; q̇; q̈_a] (unactuated accelerations left out: non-degenerate BEM)",
    "q,v,a": "[q; q̇; q̈] (the paper's literal input: degenerate BEM, see module docstring)",
}


@dataclasses.dataclass
class DataSettings:
    """How the training data are collected (everything a trained model depends on).

    Attributes
    ----------
    robot : str
        Shipped robot (``furuta``, ``leg3``).
    nominal : str
        Nominal model (:data:`eic_drake.nominal.NOMINAL_MODELS`).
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
    lqr_q, lqr_r : list
        Diagonal LQR weights (``[q; q̇]`` controller coordinates; inputs).
    inputs : str
        GP input set (:data:`INPUT_SETS`).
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
    lqr_q: list = dataclasses.field(default_factory=list)
    lqr_r: list = dataclasses.field(default_factory=list)
    inputs: str = "q,v,a_a"

    def validate(self):
        if robot_name(self.robot) not in DEFAULTS:
            raise ConfigurationError(f"GP data collection is set up for {', '.join(DEFAULTS)}, "
                                     f"not '{self.robot}'")
        if self.nominal not in NOMINAL_MODELS:
            raise ConfigurationError(f"unknown nominal model '{self.nominal}': use one of {', '.join(NOMINAL_MODELS)}")
        platform = NOMINAL_MODELS[self.nominal][0]
        if platform != robot_name(self.robot):
            raise ConfigurationError(f"nominal model '{self.nominal}' is for platform '{platform}', "
                                     f"not '{self.robot}'")
        if self.controller not in ("lqr", "peic"):
            raise ConfigurationError(f"data controller must be 'lqr' or 'peic', got '{self.controller}'")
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
        gap = gap_preset(self.gap, robot_name(self.robot))
        fields = {f.name for f in dataclasses.fields(type(gap))}
        for key, value in self.gap_options.items():
            if key not in fields:
                raise ConfigurationError(f"unknown reality-gap option '{key}': use one of {', '.join(sorted(fields))}")
            setattr(gap, key, type(getattr(gap, key))(value))
        return gap.validate()

    def key(self) -> str:
        """A short hash of every setting (the cache key of a trained model)."""
        text = json.dumps(dataclasses.asdict(self), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


#: Gains of the ``peic`` data controller (SPEC.md 11's leg recipe).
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
        lqr_q=[], lqr_r=[]),
}


def default_settings(robot: str, **overrides) -> DataSettings:
    """The data settings of a platform, with ``overrides`` (``DataSettings`` fields)."""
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
    """``(J, names)`` of the settings' coordinates (as :func:`eic_drake.eic_setup.coordinate_change`)."""
    from ..dynamics import absolute_angle_change

    if settings.coordinates == "joint":
        return None, None
    chains = ABSOLUTE_CHAINS[robot_name(settings.robot)]
    J = absolute_angle_change(partition, chains)
    return J, [f"{nm}_abs" if nm in chains else nm for nm in partition.joint_names]


def nominal_for(settings_or_robot, nominal: Optional[str] = None, coordinates: str = "joint"):
    """The nominal model (in the controller coordinates of the experiments)."""
    if isinstance(settings_or_robot, DataSettings):
        robot, nominal, coordinates = settings_or_robot.robot, settings_or_robot.nominal, settings_or_robot.coordinates
    else:
        robot = settings_or_robot
    plant = make_plant(robot)
    partition = partition_of(plant)
    J, names = (None, None)
    if coordinates == "absolute":
        J, names = coordinate_change_of(DataSettings(robot=robot, nominal=nominal, coordinates="absolute"), partition)
    return nominal_model(nominal, partition, coordinate_change=J, coordinate_names=names)


def input_names(partition) -> list:
    """Names of the query ``x = [q; q̇; q̈]`` (plant order)."""
    j = list(partition.joint_names)
    return [f"q[{nm}]" for nm in j] + [f"v[{nm}]" for nm in j] + [f"a[{nm}]" for nm in j]


def input_dims(partition, inputs: str) -> list:
    """Indices of ``x`` used by the GP for an input set."""
    N = len(partition.joint_names)
    if inputs == "q,v,a":
        return list(range(3 * N))
    if inputs == "q,v,a_a":
        return list(range(2 * N)) + [2 * N + i for i, a in enumerate(partition.actuated) if a]
    raise ConfigurationError(f"unknown GP input set '{inputs}': use one of {', '.join(INPUT_SETS)}")


# ----------------------------------------------------------------------------- controller

class ExcitationController(LeafSystem):
    """Exciting, stabilising state feedback for data collection (periodic at ``rate`` Hz).

    ``u = u* − K (x − x^t) + d(t)``, ``x^t = [q_a^d; q_u^t(t); q̇_a^d; q̇_u^t(t)]`` with ``q_a^d``
    from the ``reference`` input, ``q_u^t`` and the dither ``d`` sums of sinusoids of time;
    ``K``, ``u*`` from :func:`~eic_drake.controllers.lqr.design_lqr` on ``model``. Ports as
    the EIC family (``estimated_state``, ``reference`` → ``u``, ``diagnostics``).

    Parameters
    ----------
    model : DynamicsModel
        Design model (controller coordinates).
    rate : float
        Control rate (Hz).
    lqr_q, lqr_r : sequence of float
        LQR weights.
    unactuated_target : list
        Sinusoid terms per unactuated coordinate.
    dither : list
        Sinusoid terms per input.
    """

    def __init__(self, model: DynamicsModel, rate: float, lqr_q, lqr_r, unactuated_target=(), dither=()):
        super().__init__()
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        self.model = model
        self.period = 1.0 / rate
        self.K, self.u_star, _, _ = design_lqr(model, self.period, lqr_q, lqr_r)
        n, m = model.n, model.m
        self.n, self.m, self.N = n, m, n + m
        ut = list(unactuated_target) + [[]] * (m - len(unactuated_target))
        di = list(dither) + [[]] * (n - len(dither))
        self._target = SumOfSinusoids(ut[:m])
        self._dither = SumOfSinusoids(di[:n])
        self._coords = model.coordinates
        self._input_order = self._coords.input_order
        names = model.coordinate_names
        self.diagnostics_names = [f"q_t[{nm}]" for nm in names[n:]] + [f"e_a[{nm}]" for nm in names[:n]] \
            + ["step_time_us"]
        self.DeclareVectorInputPort("estimated_state", 2 * self.N)
        self.DeclareVectorInputPort("reference", 3 * n)
        self._u = self.DeclareDiscreteState(self._input_order @ self.u_star)
        self._diag = self.DeclareDiscreteState(len(self.diagnostics_names))
        self.DeclareStateOutputPort("u", self._u)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def _update(self, context, discrete_state):
        start = time.perf_counter()
        n, m, N = self.n, self.m, self.N
        c = self._coords
        t = context.get_time()
        x = self.get_input_port(0).Eval(context)
        ref = self.get_input_port(1).Eval(context)
        q, v = c.to_model(x[:N]), c.to_model(x[N:])
        qt, vt, _ = self._target.evaluate(t)
        d, _, _ = self._dither.evaluate(t)
        x_ref = np.concatenate([ref[:n], qt, ref[n:2 * n], vt])
        u = self.u_star - self.K @ (np.concatenate([q, v]) - x_ref) + d
        if not math.isfinite(float(u @ u)):
            u = self._input_order.T @ context.get_discrete_state(self._u).CopyToVector()
        diag = np.concatenate([qt, q[:n] - ref[:n], [(time.perf_counter() - start) * 1e6]])
        discrete_state.get_mutable_vector(self._u).SetFromVector(self._input_order @ u)
        discrete_state.get_mutable_vector(self._diag).SetFromVector(diag)


class DitheredController(Diagram):
    """An EIC-family controller with an input dither: ``u = u_base + d(t)`` (data collection).

    ``d`` is a sum of sinusoids per input held over each control period (a
    ``ZeroOrderHold``, so the Python source runs once per sample). Exports the base
    controller's ports (``estimated_state``, ``reference``, ``estimated_acceleration`` →
    ``u``, ``diagnostics``) and its ``model`` and ``diagnostics_names``.

    Parameters
    ----------
    base : LeafSystem
        The controller (e.g. from :func:`~eic_drake.controllers.eic.make_eic_family_controller`).
    dither : list
        Sinusoid terms per input (controller units, plant actuation order).
    period : float
        Control period (s).
    """

    def __init__(self, base, dither, period: float):
        super().__init__()
        n = base.GetOutputPort("u").size()
        terms = list(dither) + [[]] * (n - len(dither))
        builder = DiagramBuilder()
        ctrl = builder.AddNamedSystem("base", base)
        source = builder.AddNamedSystem("dither", SumOfSinusoids(terms[:n]))
        select = builder.AddNamedSystem("dither_value", MatrixGain(np.hstack([np.eye(n), np.zeros((n, 2 * n))])))
        hold = builder.AddNamedSystem("dither_hold", ZeroOrderHold(period, n))
        add = builder.AddNamedSystem("add", Adder(2, n))
        builder.Connect(source.get_output_port(0), select.get_input_port())
        builder.Connect(select.get_output_port(), hold.get_input_port())
        builder.Connect(ctrl.GetOutputPort("u"), add.get_input_port(0))
        builder.Connect(hold.get_output_port(), add.get_input_port(1))
        for name in ("estimated_state", "reference", "estimated_acceleration"):
            if base.HasInputPort(name):
                builder.ExportInput(ctrl.GetInputPort(name), name)
        builder.ExportOutput(add.get_output_port(), "u")
        builder.ExportOutput(ctrl.GetOutputPort("diagnostics"), "diagnostics")
        builder.BuildInto(self)
        self.base = base
        self.model = base.model
        self.diagnostics_names = list(base.diagnostics_names)


# ----------------------------------------------------------------------------- filtering

def filter_like_acceleration(u: np.ndarray, period: float, bandwidth: float) -> np.ndarray:
    """The signal ``u`` (T × k) passed through the estimator's position→acceleration filter.

    Each column is taken as a piecewise-constant acceleration, integrated exactly twice
    to sampled "positions" ``s_k`` and fed to the same α-β-γ filter as the state estimator
    (:func:`eic_drake.estimator.observer_matrices`); the filter's acceleration output is
    returned. For ``u = D q̈ + H`` with slowly varying ``D, H``, ``ũ ≈ D q̂̈ + H``.
    """
    u = np.asarray(u, float)
    if u.ndim == 1:
        u = u[:, None]
    T = float(period)
    A, B, C, D = observer_matrices(1, T, bandwidth)
    k = u.shape[1]
    s = np.zeros(k)
    w = np.zeros(k)
    x = np.zeros((3, k))
    out = np.empty_like(u)
    ca, da = C[2], D[2, 0]
    b = B[:, 0]
    for i in range(u.shape[0]):
        out[i] = ca @ x + da * s
        x = A @ x + np.outer(b, s)
        s, w = s + T * w + 0.5 * T * T * u[i], w + T * u[i]
    return out


# ----------------------------------------------------------------------------- collection

@dataclasses.dataclass
class DataLog:
    """A data run: times, estimated ``q, q̇, q̈`` (plant order), applied and filtered ``u``."""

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


def collect(settings: DataSettings, progress: bool = False) -> DataLog:
    """Run the robot with the reality gap under :class:`ExcitationController` and log it.

    Raises
    ------
    ConfigurationError
        If the data run loses balance (the settings do not stabilise the robot: the log
        would end in a fall).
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

    loop = build_closed_loop(settings.robot, factory, rate=settings.rate, gap=settings.reality_gap(),
                             seed=settings.seed, reference_terms=settings.reference, input_limit=settings.input_limit,
                             estimator_bandwidth=settings.estimator_bandwidth, motor=motor, extra=acceleration_extra)
    ref = SumOfSinusoids(settings.reference)
    N = len(partition.joint_names)
    q0 = np.zeros(N)
    v0 = np.zeros(N)
    _, qd_dot, _ = ref.evaluate(0.0)
    for k, joint in enumerate(partition.actuated_names):
        v0[partition.joint_names.index(joint)] = qd_dot[k]
    log = simulate(loop, settings.duration, q0, v0, progress=progress, label="data")
    if log.status != "ok":
        raise ConfigurationError(f"the data run on {settings.robot} lost balance at {log.diverged_at:.2f} s "
                                 f"({log.reason}): change the excitation or LQR weights")
    u_f = filter_like_acceleration(log.u, 1.0 / settings.rate, settings.estimator_bandwidth)
    return DataLog(settings, log.t, log.estimate[:, :N], log.estimate[:, N:], log.extra["a_est"], log.u, u_f,
                   log.state[:, :N], log.status, log.wall_s, partition)


def residual_targets(data: DataLog, nominal: DynamicsModel) -> np.ndarray:
    """``H^e = B ũ − D̄(q̂) q̂̈ − H̄(q̂, q̂̇)`` (T × N, plant coordinates)."""
    B = data.partition.actuation_matrix()
    out = np.empty_like(data.q)
    for k in range(len(data.t)):
        D, H = nominal.plant_dynamics(data.q[k], data.v[k])
        out[k] = B @ data.u_filtered[k] - D @ data.a[k] - H
    return out


def draw(data: DataLog, points: int, seed: int, held_out: int = 2000):
    """Seeded random draw of ``points`` training and up to ``held_out`` disjoint test indices."""
    usable = np.flatnonzero(data.t >= data.settings.skip)
    if points < 5:
        raise ConfigurationError(f"points must be at least 5, got {points}")
    if usable.size < points + 10:
        raise ConfigurationError(f"the data run has {usable.size} usable samples after {data.settings.skip} s, "
                                 f"fewer than points + 10 = {points + 10}: lengthen the data run")
    order = np.random.default_rng([int(seed), 31337]).permutation(usable)
    return np.sort(order[:points]), np.sort(order[points:points + held_out])
