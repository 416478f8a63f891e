"""Generic EIC-family experiments for any fixed-base robot: ``eic``, ``peic``, ``neic``, ``ceic``.

``eic-drake run eic --set robot=PATH_OR_PACKAGE_URL`` balances a robot nobody tuned
(docs/robots.md#generic-experiments). What the file does not say comes from its
description file (docs/robots.md#schema) or, without one, from generic defaults:

- the upright is found from the model (docs/robots.md#upright), or ``--set upright={J: V}``;
- the input is direct joint effort (N m on revolute, N on prismatic joints), limited by
  the URDF's effort limit or :data:`~eic_drake.robot_description.GENERIC_INPUT_LIMIT`;
- the reference is :data:`DEFAULT_REFERENCE` on each actuated joint;
- ``gains: auto`` designs the gains from the linearised sampled loop
  (:mod:`eic_drake.auto_gains`, docs/robots.md#auto-gains).

The family's conditions are checked first: ``n >= m`` for EIC/PEIC/NEIC, ``n < m`` for
CEIC, and ``rank D_ua`` at the upright, with a one-line error naming the right family.
The default robot is Drake's own cart-pole (``peic``/``neic``: ``leg3``; ``ceic``: ``triple_cart``).
"""

import copy
import dataclasses
from typing import Optional

import numpy as np

from eic_drake.eic_setup import EicScenario, build_eic_setup
from eic_drake.errors import ConfigurationError, PartitionError
from eic_drake.experiment import Experiment
from eic_drake.operating_point import upright_of
from eic_drake.robot_description import GENERIC_INPUT_LIMIT, PushPoint, robot_description, robot_weld
from eic_drake.robots import make_plant, partition_of
from eic_drake.trajectory import SumOfSinusoids

#: Drake's cart-pole (the default robot of the generic experiments).
CART_POLE = "package://drake/examples/multibody/cart_pole/cart_pole.sdf"
#: Drake's acrobot.
ACROBOT = "package://drake/examples/acrobot/Acrobot.urdf"
#: Reference on each actuated joint of a robot when ``reference`` is empty: 0.1 rad (or m) at 0.5 rad/s.
DEFAULT_REFERENCE = [[0.1, 0.5]]


@dataclasses.dataclass
class GenericScenario(EicScenario):
    """An EIC-family experiment on any robot (docs/robots.md#generic-experiments).

    Attributes
    ----------
    robot : str
        Shipped name, robot file or ``package://`` URL (default: Drake's cart-pole).
    input_limit : float or None
        ``None``: the description's, else the URDF's effort limit, else a generic limit.
    motor : bool or None
        ``None``: the description's ``input.kind`` (no motor without a description).
    upright : dict
        Joint -> value of the balanced configuration; others are found from the model.
    weld : str or None
        Link of a floating-base model welded to the world (``None``: the description's).
    gains_auto : bool or None
        Design the gains at build time; ``None``: when the description gives no gains.
        ``--set gains=auto`` sets it, ``--set gains={...}`` clears it.
    push : PushPoint or None
        Where ``disturbance`` pushes (``None``: the description's, else the far end of the
        last unactuated link).
    q_au : list of str
        PEIC's balancing actuated joints (empty: the last m actuated joints).
    alpha : float
        NEIC's null-space weight.
    """

    robot: str = CART_POLE
    #: Actuated joint -> sinusoid terms; ``null`` (default): :data:`DEFAULT_REFERENCE` on each
    #: actuated joint; ``{}``: no reference.
    reference: Optional[dict[str, list[list[float]]]] = None
    duration: float = 20.0
    rate: float = 200.0
    estimator_bandwidth: float = 50.0
    input_limit: Optional[float] = None
    motor: Optional[bool] = None
    upright: dict[str, float] = dataclasses.field(default_factory=dict)
    weld: Optional[str] = None
    gains_auto: Optional[bool] = None
    push: Optional[PushPoint] = None
    q_au: list[str] = dataclasses.field(default_factory=list)
    alpha: float = 1.0
    #: ``auto``: the description's ``coordinates`` (else ``joint``), or ``joint``/``absolute``.
    coordinates: str = "auto"
    #: ``auto``: the description's ``bem_velocity`` (else ``measured``), or ``measured``/``reference``.
    bem_velocity: str = "auto"

    def validate(self):
        probe = copy.copy(self)
        if probe.input_limit is None:
            probe.input_limit = 1.0
        if self.controller not in ("eic", "peic", "neic", "ceic"):
            raise ConfigurationError(f"controller must be eic, peic, neic or ceic, got '{self.controller}'")
        probe.controller = "eic"
        probe.reference = self.reference or {}
        probe.coordinates = "joint" if self.coordinates == "auto" else self.coordinates
        probe.bem_velocity = "measured" if self.bem_velocity == "auto" else self.bem_velocity
        EicScenario.validate(probe)
        if self.input_limit is not None and not (np.isfinite(self.input_limit) and self.input_limit > 0):
            raise ConfigurationError(f"'input_limit' must be positive, got {self.input_limit}")
        if not (np.isfinite(self.alpha) and self.alpha > 0):
            raise ConfigurationError(f"alpha must be > 0, got {self.alpha}")
        return self


def check_family(controller: str, partition, plant, q_up) -> None:
    """Raise a one-line :class:`PartitionError` naming the right family if ``controller`` does not apply.

    Parameters
    ----------
    controller : str
        ``eic``, ``peic``, ``neic`` or ``ceic``.
    partition : Partition
        The robot's joints.
    plant : MultibodyPlant
        The robot (for ``D_ua`` at the upright).
    q_up : (N,) array_like
        The upright.
    """
    n, m = partition.n, partition.m
    if controller in ("eic", "peic", "neic") and n < m:
        raise PartitionError(f"{controller} needs n >= m, this robot has n = {n} actuated and m = {m} "
                             "unactuated joints: use the ceic experiment")
    if controller == "ceic" and n >= m:
        raise PartitionError(f"ceic is for n < m, this robot has n = {n} actuated and m = {m} unactuated "
                             f"joints: use {'eic' if n == m else 'peic or neic'}")
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.asarray(q_up, float))
    P = partition.permutation()
    D = P @ plant.CalcMassMatrix(context) @ P.T
    rank = np.linalg.matrix_rank(D[n:, :n], tol=1e-9)
    if rank < min(n, m):
        raise PartitionError(f"D_ua has rank {rank} < {min(n, m)} at the upright: the actuated joints do not "
                             "move the unactuated ones, no EIC-family controller applies")


def resolved_scenario(scenario: GenericScenario) -> tuple:
    """``(scenario, facts)``: a copy with every ``None``/empty default filled from the robot.

    Parameters
    ----------
    scenario : GenericScenario
        As given.

    Returns
    -------
    scenario : GenericScenario
        Concrete ``input_limit``, ``motor``, ``reference``, ``q_au``, ``gains_auto``.
    facts : dict
        ``plant``, ``partition``, ``upright`` (plant order), ``description``.
    """
    s = copy.deepcopy(scenario)
    desc = robot_description(s.robot, s.description)
    plant = make_plant(s.robot, weld=robot_weld(s))
    part = partition_of(plant, source=s.robot)
    if s.reference is None:
        s.reference = {joint: [list(t) for t in DEFAULT_REFERENCE] for joint in part.actuated_names}
    if s.motor is None:
        s.motor = desc.input.kind == "motor"
    if s.coordinates == "auto":
        s.coordinates = desc.coordinates or "joint"
    if s.bem_velocity == "auto":
        s.bem_velocity = desc.bem_velocity or "measured"
    if s.input_limit is None:
        limits = [plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()]
        finite = [x for x in limits if np.isfinite(x) and x > 0]
        s.input_limit = float(desc.input.limit if desc.input.limit is not None
                              else (min(finite) if finite else GENERIC_INPUT_LIMIT))
    if s.gains_auto is None:
        s.gains_auto = desc.gains is None
        if desc.gains is not None:
            g = desc.gains
            s.gains.kp1, s.gains.kd1, s.gains.kp2, s.gains.kd2 = g.kp1, g.kd1, g.kp2, g.kd2
    if s.controller == "peic" and not s.q_au:
        s.q_au = list(part.actuated_names[-part.m:])
    terms = [s.reference.get(j, []) for j in part.actuated_names]
    q_up = upright_of(s, plant, part, SumOfSinusoids(terms))
    return s, dict(plant=plant, partition=part, upright=q_up, description=desc)


def build_generic(scenario: GenericScenario):
    """Closed loop of a generic experiment (family checked, defaults resolved, auto gains designed).

    Parameters
    ----------
    scenario : GenericScenario
        The scenario (``controller``: ``eic``, ``peic``, ``neic`` or ``ceic``).

    Returns
    -------
    Setup
        With ``gains_report`` (the designed gains and spectral radius) when ``gains_auto``.
    """
    s, facts = resolved_scenario(scenario)
    check_family(s.controller, facts["partition"], facts["plant"], facts["upright"])
    if s.controller == "ceic":
        return build_generic_ceic(s, facts)
    report = None
    if s.gains_auto:
        from eic_drake.auto_gains import design_gains

        report = design_gains(s, facts, build_eic_setup)
        s.gains.kp1, s.gains.kd1, s.gains.kp2, s.gains.kd2 = report["gains"]
    setup = build_eic_setup(s)
    setup.gains_report = report
    setup.resolved_scenario = s
    return setup


#: Flat-cascade level bandwidths of generic CEIC in units of the falling rate λ: tracking
#: level first, then the balance levels spread from the second to the last value, damping
#: ratio 0.7 (the cart3-ceic-tuned gains are this rule for the triple cart, λ = 15.5 1/s).
CEIC_BANDWIDTHS = (0.077, 0.32, 0.71)
CEIC_DAMPING = 0.7


def ceic_gains(lam: float, levels: int, given=None) -> tuple:
    """``(a, b)`` of a flat cascade with ``levels`` levels (docs/robots.md#generic-experiments).

    Parameters
    ----------
    lam : float
        Falling rate λ (1/s).
    levels : int
        Cascade levels (``len(cascade_sizes(n, m))``).
    given : Gains, optional
        Given gains: ``kp1, kd1`` are level 0, ``kp2, kd2`` the last level, the levels between
        are interpolated geometrically.
    """
    if given is not None:
        a = np.geomspace(given.kp1, given.kp2, levels) if levels > 1 else np.array([given.kp1])
        a[1:-1] = np.geomspace(max(given.kp1, given.kp2 / 8), given.kp2, levels)[1:-1]
        b = np.geomspace(given.kd1, given.kd2, levels)
        return list(map(float, a)), list(map(float, b))
    w = np.concatenate([[CEIC_BANDWIDTHS[0]], np.linspace(CEIC_BANDWIDTHS[1], CEIC_BANDWIDTHS[2], levels - 1)]) * lam
    return list(map(float, w ** 2)), list(map(float, 2 * CEIC_DAMPING * w))


def build_generic_ceic(s: GenericScenario, facts: dict):
    """Closed loop of generic CEIC: the flat cascade on the physical model (docs/robots.md#generic-experiments).

    Parameters
    ----------
    s : GenericScenario
        Resolved scenario (``controller: ceic``).
    facts : dict
        ``plant``, ``partition``, ``upright`` from :func:`resolved_scenario`.
    """
    from eic_drake.controllers.ceic import CascadeGains, CeicController, cascade_sizes
    from eic_drake.eic_setup import physical_model
    from eic_drake.experiment import closed_loop_setup
    from eic_drake.operating_point import unstable_rate

    part = facts["partition"]
    levels = len(cascade_sizes(part.n, part.m))
    lam = unstable_rate(facts["plant"], part, facts["upright"]) or 1.0
    a, b = ceic_gains(lam, levels, None if s.gains_auto else s.gains)
    s.gains.kp1, s.gains.kd1, s.gains.kp2, s.gains.kd2 = a[0], b[0], a[-1], b[-1]
    model = physical_model(s)
    controller = CeicController(model, CascadeGains(a, b), s.rate, variant="flat", bem_velocity=s.bem_velocity)
    setup = closed_loop_setup(s, lambda partition: controller, model)
    setup.gains_report = {"gains": [a[0], b[0], a[-1], b[-1]], "cascade_a": a, "cascade_b": b,
                          "falling_rate": float(lam), "spectral_radius": float("nan"),
                          "design": "flat-cascade bandwidth rule (docs/robots.md#generic-experiments)"} \
        if s.gains_auto else None
    setup.resolved_scenario = s
    return setup


def _scenario(controller: str):
    def default() -> GenericScenario:
        if controller == "ceic":
            return GenericScenario(controller="ceic", robot="triple_cart", rate=500.0, estimator_bandwidth=100.0,
                                   disturbance=None, gains_auto=True,
                                   initial_state={"x": 0.1, "theta1": 0.02}).validate()
        robot = "leg3" if controller in ("peic", "neic") else CART_POLE
        return GenericScenario(controller=controller, robot=robot, disturbance=None).validate()
    default.__doc__ = f"Default scenario of the generic ``{controller}`` experiment."
    return default


def _extra_metrics(result) -> dict:
    setup = result.setup
    report = getattr(setup, "gains_report", None)
    upright = dict(zip(setup.loop.partition.joint_names, map(float, setup.upright)))
    g = setup.resolved_scenario.gains
    lines = [("upright", ", ".join(f"{k} = {v:.4g}" for k, v in upright.items())),
             ("gains" + (" (auto)" if report else ""), f"kp1 {g.kp1:.3g}, kd1 {g.kd1:.3g}, kp2 {g.kp2:.3g}, "
                                                       f"kd2 {g.kd2:.3g}")]
    out = {"upright": upright, "gains_used": dataclasses.asdict(g)}
    if report is not None:
        out["auto_gains"] = dict(report)
        if np.isfinite(report["spectral_radius"]):
            lines.append(("spectral radius (auto gains)", f"{report['spectral_radius']:.5f}"
                          + (" (cached)" if report.get("cached") else "")))
    out["summary_lines"] = lines
    return out


#: The four generic experiments (registry entries ``eic_drake.diagrams.generic:generic_eic`` etc.).
generic_eic = Experiment("eic", "any robot (n = m, or n > m): EIC, upright and gains from the model",
    _scenario("eic"), build_generic, extra_metrics=_extra_metrics)
generic_peic = Experiment("peic", "any robot with n > m: PEIC (q_au: the last m actuated joints by default)",
    _scenario("peic"), build_generic, extra_metrics=_extra_metrics)
generic_neic = Experiment("neic", "any robot with n > m: NEIC (alpha)",
    _scenario("neic"), build_generic, extra_metrics=_extra_metrics)
generic_ceic = Experiment("ceic", "any robot with n < m: CEIC, flat cascade",
    _scenario("ceic"), build_generic, extra_metrics=_extra_metrics)
