"""The analysed loop: its specification, the polynomial closed loop and the exact loop (docs/bounds.md#region-of-attraction)."""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Optional

import numpy as np
import pydrake.symbolic as sym

from ...errors import ConfigurationError, ModelError, PartitionError
from .series import _Series, _clean, _compile, _evaluate, _linear


# ----------------------------------------------------------------------------- loop spec

@dataclasses.dataclass
class LoopSpecification:
    """What the analysis is about: the experiment's scenario and the controller model.

    Parameters
    ----------
    name : str
        Experiment name (``furuta-eic``).
    scenario : EicScenario
        The scenario with the analysis settings applied (gap ``none``, zero reference,
        no disturbance).
    model : MultibodyDynamics
        The controller's model (URDF plant, the DC motor's input map).
    """

    name: str
    scenario: object
    model: object

    @property
    def gains(self):
        g = self.scenario.gains
        return float(g.kp1), float(g.kd1), float(g.kp2), float(g.kd2)

    @property
    def input_limit(self) -> float:
        return float(self.scenario.input_limit)

    @property
    def state_names(self) -> tuple:
        names = list(self.model.coordinate_names)
        return tuple(names + [f"{nm}_dot" for nm in names])


def loop_specification(name: str = "furuta-eic", overrides: Optional[dict] = None) -> LoopSpecification:
    """The experiment's loop prepared for the analysis.

    The analysis is of the exact-model loop: the gap is ``none``, the reference zero, no
    disturbance; the controller must be EIC without BEM feed-forward on a robot with one
    actuated and one unactuated joint (the Furuta pendulum).

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict, optional
        Scenario overrides (``--set``); ``gap`` other than ``none``, a reference, a
        disturbance or ``bem_feedforward: true`` are rejected with a message.

    Returns
    -------
    LoopSpecification
    """
    from ...eic_setup import EicScenario, physical_model
    from ...experiment import make_scenario
    from ...motor import DcMotorParameters

    over = copy.deepcopy(overrides) if overrides else {}
    for key, allowed in (("gap", "none"),):
        if key in over and over[key] != allowed:
            raise ConfigurationError(f"roa analyses the exact-model loop: '{key}' must be '{allowed}', "
                                     f"got '{over[key]}'")
    if over.get("reference"):
        raise ConfigurationError("roa analyses the upright with zero reference: do not set 'reference'")
    if over.get("disturbance") is not None and "disturbance" in over:
        raise ConfigurationError("roa analyses the undisturbed loop: do not set 'disturbance'")
    if over.get("gap_options"):
        raise ConfigurationError("roa analyses the exact-model loop: do not set 'gap_options'")
    over.update({"gap": "none", "reference": {}, "disturbance": None})
    scenario = make_scenario(name, over)
    if not isinstance(scenario, EicScenario):
        raise ConfigurationError(f"experiment '{name}' is not an EIC-family experiment")
    if scenario.controller != "eic":
        raise ConfigurationError(f"roa supports the EIC controller, got '{scenario.controller}'")
    if scenario.bem_feedforward:
        raise ConfigurationError("roa models the loop without BEM feed-forward: set bem_feedforward=false")
    motor = DcMotorParameters(voltage_limit=scenario.input_limit) if scenario.motor else None
    model = physical_model(scenario, motor)
    if model.n != 1 or model.m != 1:
        raise PartitionError(
            f"roa handles one actuated and one unactuated joint (the Furuta pendulum); "
            f"'{scenario.robot}' has n = {model.n}, m = {model.m}")
    return LoopSpecification(name, scenario, model)


# ----------------------------------------------------------------------------- polynomial

@dataclasses.dataclass
class PolynomialLoop:
    """Taylor polynomial of the continuous-time closed loop at the upright.

    Attributes
    ----------
    variables : (4,) array of symbolic.Variable
        ``(q_a, q_u, q̇_a, q̇_u)``, named after the coordinates.
    f : list of symbolic.Polynomial
        ``ẋ = f(x)``, total degree ≤ ``degree``, ``f(0) = 0`` exactly.
    u : symbolic.Polynomial
        The controller's input (V) as a polynomial of the state (before saturation).
    bem : symbolic.Polynomial
        ``q_u^e(q_a, q̇_a)``.
    A : (4, 4) ndarray
        ``∂f/∂x(0)``.
    degree : int
    state_names : tuple of str
    seconds : float
        Time to build it.
    """

    variables: np.ndarray
    f: list
    u: sym.Polynomial
    bem: sym.Polynomial
    A: np.ndarray
    degree: int
    state_names: tuple
    seconds: float

    def __post_init__(self):
        v = list(self.variables)
        self._f = [_compile(p, v) for p in self.f]
        self._u = _compile(self.u, v)
        self._bem = _compile(self.bem, v)

    def evaluate(self, X) -> np.ndarray:
        """``f`` at states ``X`` (k × 4).

        Parameters
        ----------
        X : (k, 4) array_like
            States ``(θ1, θ2, θ̇1, θ̇2)`` (controller coordinates).
        """
        X = np.atleast_2d(np.asarray(X, float))
        return np.stack([_evaluate(c, X) for c in self._f], axis=1)

    def evaluate_input(self, X) -> np.ndarray:
        """``u`` (V) at states ``X``.

        Parameters
        ----------
        X : (k, 4) array_like
            States ``(θ1, θ2, θ̇1, θ̇2)`` (controller coordinates).
        """
        return _evaluate(self._u, np.atleast_2d(np.asarray(X, float)))

    def evaluate_bem(self, X) -> np.ndarray:
        """``q_u^e`` at states ``X``.

        Parameters
        ----------
        X : (k, 4) array_like
            States ``(θ1, θ2, θ̇1, θ̇2)`` (controller coordinates).
        """
        return _evaluate(self._bem, np.atleast_2d(np.asarray(X, float)))

    def expressions(self) -> list:
        """``f`` as symbolic expressions."""
        return [p.ToExpression() for p in self.f]


def polynomial_closed_loop(spec: LoopSpecification, degree: int = 3) -> PolynomialLoop:
    """Degree-``degree`` Taylor polynomial of the continuous-time EIC loop (module docstring).

    Parameters
    ----------
    spec : LoopSpecification
    degree : int
        Total degree (1–5; 3 is typical).

    Returns
    -------
    PolynomialLoop
    """
    if not (isinstance(degree, (int, np.integer)) and 1 <= degree <= 5):
        raise ConfigurationError(f"polynomial degree must be an integer in 1..5, got {degree}")
    start = time.perf_counter()
    model = spec.model
    coords = model.coordinates
    S = _Series(degree)
    names = spec.state_names
    x = np.array([sym.Variable(nm) for nm in names])
    q, v = x[:2], x[2:]
    X = sym.Variables(x)

    # D(q), H(q, q̇) of the URDF plant (symbolic scalar type), in controller coordinates.
    plant = model.plant.ToSymbolic()
    ctx = plant.CreateDefaultContext()
    q_p = np.array(_linear(coords.T_inv, q))
    v_p = np.array(_linear(coords.T_inv, v))
    plant.SetPositions(ctx, q_p)
    plant.SetVelocities(ctx, v_p)
    D_p = plant.CalcMassMatrix(ctx)
    bias, gravity = plant.CalcBiasTerm(ctx), plant.CalcGravityGeneralizedForces(ctx)
    H_p = np.array([bias[i] - gravity[i] + float(model.damping[i]) * v_p[i] for i in range(len(v_p))])
    with np.errstate(invalid="ignore"):  # numpy's object loops flag pydrake Expressions spuriously
        D_e, H_e = coords.transform(D_p, H_p)
    D = [[S.taylor(D_e[i, j], x) for j in range(2)] for i in range(2)]
    H = [S.taylor(H_e[i], x) for i in range(2)]

    kp1, kd1, kp2, kd2 = spec.gains
    P = lambda e: sym.Polynomial(e, X)  # noqa: E731
    v_ext = P(-kp1 * x[0] - kd1 * x[2])

    # BEM: Γ0(y) = D_ua(q_a, y) v_ext + H_u(q_a, y, q̇_a^bem, q̇_u = 0), y = q_u^e.
    y = sym.Variable(f"{names[1]}_bem")
    v_bem = x[2] if spec.scenario.bem_velocity == "measured" else 0.0
    at_bem = {x[1]: y, x[2]: v_bem, x[3]: 0.0}
    Y = sym.Variables([x[0], x[2], y])

    def on_bem(p):
        return sym.Polynomial(p.ToExpression().Substitute(at_bem), Y)

    gamma = S.trunc(S.mul(on_bem(D[1][0]), sym.Polynomial(v_ext.ToExpression(), Y)) + on_bem(H[1]))
    g_y = S.constant(gamma.Differentiate(y))
    if not abs(g_y) > 1e-12:
        raise ModelError("the BEM equation Γ0 has a singular Jacobian at the upright")
    phi = sym.Polynomial()
    if abs(S.constant(gamma)) > 1e-9:
        raise ModelError(f"the upright is not on the BEM (Γ0(0) = {S.constant(gamma):.3g})")
    for _ in range(degree):
        sub = sym.Polynomial(gamma.ToExpression().Substitute(y, phi.ToExpression()),
                             sym.Variables([x[0], x[2]]))
        phi = _clean(S.trunc(phi - sub * (1.0 / g_y)))
    bem = sym.Polynomial(phi.ToExpression(), X)

    # EIC (n = m = 1): v_u, q̈_a* from the unactuated row, τ_a, u; then the plant.
    v_u = P(-kp2 * x[1] - kd2 * x[3]) + bem * kp2
    qdd_a = S.mul(H[1] + S.mul(D[1][1], v_u), S.reciprocal(D[1][0], "D_ua")) * (-1.0)
    tau_a = S.mul(D[0][0], qdd_a) + S.mul(D[0][1], v_u) + H[0]
    act = model.actuator
    gain, back_emf = float(act.gain[0]), float(act.velocity_coefficient[0])
    u = (tau_a + P(back_emf * x[2])) * (1.0 / gain)
    tau_applied = u * gain - P(back_emf * x[2])
    rhs = [tau_applied - H[0], H[1] * (-1.0)]
    det = S.mul(D[0][0], D[1][1]) - S.mul(D[0][1], D[1][0])
    inv_det = S.reciprocal(det, "det D")
    qdd = [S.mul(S.mul(D[1][1], rhs[0]) - S.mul(D[0][1], rhs[1]), inv_det),
           S.mul(S.mul(D[0][0], rhs[1]) - S.mul(D[1][0], rhs[0]), inv_det)]
    f = [P(x[2]), P(x[3])] + [_clean(p) for p in qdd]
    u = _clean(u)

    # The upright must be an exact zero of f (docs/drake-notes.md): check, then drop constants.
    for i, p in enumerate(f + [u]):
        c = S.constant(p)
        if abs(c) > 1e-9:
            raise ModelError(f"the upright is not an equilibrium of the closed loop (f[{i}](0) = {c:.3g})")
    f = [p - sym.Polynomial(S.constant(p)) for p in f]
    u = u - sym.Polynomial(S.constant(u))
    A = np.array([[S.constant(fi.Differentiate(xj)) for xj in x] for fi in f])
    return PolynomialLoop(x, f, u, bem, A, degree, names, time.perf_counter() - start)


# ----------------------------------------------------------------------------- exact loop

class ExactLoop:
    """The true continuous-time closed loop, evaluated pointwise with the library's blocks.

    ``u(x)``: the library's :class:`~eic_drake.controllers.eic.EicFamilyController` (its
    discrete update evaluated at the state, fresh memory, BEM solved to 1e-11 rad, zero
    reference), saturated at the input limit; ``ẋ``: Drake's forward dynamics of the
    continuous URDF plant with the motor torque ``τ = g u − c θ̇1``.

    Parameters
    ----------
    spec : LoopSpecification
    saturate : bool
        Clip ``u`` to the input limit (the real amplifier).
    """

    def __init__(self, spec: LoopSpecification, saturate: bool = True):
        from ...controllers.eic import EicGains, make_eic_family_controller
        from ...robots import make_plant

        sc = spec.scenario
        self.spec = spec
        self.model = spec.model
        g = sc.gains
        self.controller = make_eic_family_controller(
            "eic", self.model, EicGains(g.kp1, g.kd1, g.kp2, g.kd2), sc.rate,
            bem_velocity=sc.bem_velocity, bem_feedforward=False)
        self.controller.bem_step_tolerance = 1e-11
        self.ctrl_context = self.controller.CreateDefaultContext()
        self._fresh = self.ctrl_context.get_discrete_state().Clone()
        n = self.model.n
        self.controller.GetInputPort("reference").FixValue(self.ctrl_context, np.zeros(3 * n))
        self.controller.GetInputPort("estimated_acceleration").FixValue(self.ctrl_context, np.zeros(2))
        self._state_port = self.controller.GetInputPort("estimated_state")
        self._names = self.controller.diagnostics_names
        self.plant = make_plant(sc.robot)
        self.plant_context = self.plant.CreateDefaultContext()
        self.limit = spec.input_limit if saturate else np.inf
        self.coords = self.model.coordinates

    def input(self, x) -> tuple:
        """``(u, diagnostics)`` of the controller at controller-coordinate state ``x``.

        Parameters
        ----------
        x : (4,) array_like
            State (controller coordinates).
        """
        c = self.coords
        x = np.asarray(x, float)
        xp = np.concatenate([c.to_plant(x[:2]), c.to_plant(x[2:])])
        ctx = self.ctrl_context
        ctx.get_mutable_discrete_state().SetFrom(self._fresh)
        self._state_port.FixValue(ctx, xp)
        values = self.controller.EvalUniquePeriodicDiscreteUpdate(ctx)
        ctx.get_mutable_discrete_state().SetFrom(values)
        u = self.controller.GetOutputPort("u").Eval(ctx).copy()
        diag = self.controller.GetOutputPort("diagnostics").Eval(ctx).copy()
        return u, dict(zip(self._names, diag))

    def vector_field(self, x) -> tuple:
        """``(ẋ, u, diagnostics)`` at ``x`` (controller coordinates).

        Parameters
        ----------
        x : (4,) array_like
            State (controller coordinates).
        """
        c = self.coords
        x = np.asarray(x, float)
        u, diag = self.input(x)
        u_sat = np.clip(u, -self.limit, self.limit)
        q_p, v_p = c.to_plant(x[:2]), c.to_plant(x[2:])
        pc = self.plant_context
        self.plant.SetPositions(pc, q_p)
        self.plant.SetVelocities(pc, v_p)
        v_a = c.to_model(v_p)[: self.model.n]
        tau = self.model.force_from_input(u_sat, v_a)
        self.plant.get_actuation_input_port().FixValue(pc, tau)
        xdot_p = self.plant.EvalTimeDerivatives(pc).CopyToVector()
        xdot = np.concatenate([c.to_model(xdot_p[:2]), c.to_model(xdot_p[2:])])
        return xdot, float(u[0]), diag
