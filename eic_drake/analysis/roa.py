"""Region-of-attraction certificate of the continuous-time Furuta EIC loop (issue 6, part 4).

Beyond the papers. The loop analysed is the *continuous-time* EIC closed loop around the
upright: the URDF plant, the exact model in the controller (no reality gap), zero
reference, no BEM feed-forward, the DC motor's voltage map (SPEC.md 2, 10, 11).

Closed loop
-----------
With ``x = (q_a, q_u, q̇_a, q̇_u)`` (controller coordinates; for the Furuta
``(θ1, θ2, θ̇1, θ̇2)``, the arm angle a free coordinate with zero reference), the EIC law
of SPEC.md 2 for ``n = m = 1`` is

    v_ext  = −k_p1 q_a − k_d1 q̇_a,
    Γ0(q_u^e) = D_ua(q_a, q_u^e) v_ext + H_u(q_a, q_u^e, q̇_a, q̇_u = 0) = 0     (BEM),
    v_u    = −k_p2 (q_u − q_u^e) − k_d2 q̇_u,
    q̈_a*  = −(H_u + D_uu v_u) / D_ua,
    τ_a    = D_aa q̈_a* + D_au v_u + H_a,      u = (τ_a + c q̇_a) / g   (volts),

and the plant is ``D q̈ + H = [g u − c q̇_a; 0]`` (``H = C q̇ − τ_g + b q̇`` from Drake,
SPEC.md 9). ``D`` and ``H`` come from ``plant.ToSymbolic()`` of the URDF plant.

Polynomial approximation
------------------------
``TaylorExpand`` of the whole closed-loop expression is far too slow (minutes), so the
Taylor polynomial of degree ``d`` (default 3) is built by truncated power-series
arithmetic: every entry of ``D`` and ``H`` is Taylor-expanded at the upright (each a small
expression), products are truncated at degree ``d``, and divisions use the series
``1/(a0 + r) = Σ_k (−r)^k / a0^{k+1}``, ``k ≤ d``. The BEM is eliminated implicitly: with
``Γ0`` expanded in ``(q_a, q̇_a, q_u^e)`` the chord iteration

    φ ← φ − Γ0(φ) / ∂Γ0/∂q_u(0),   truncated at degree d, d times,

gives the degree-``d`` Taylor polynomial of ``q_u^e(q_a, q̇_a)`` exactly (each pass fixes
one more order). The products are exact Taylor coefficients, so the result is the
degree-``d`` Taylor polynomial of the true closed loop. Its validity is limited by the
BEM: ``∂Γ0/∂q_u ≈ −(c + b θ̇1²)`` (gravity and centrifugal terms, SPEC.md 11) vanishes at
``θ̇1 = ±6.7 i rad/s``, so the series in ``θ̇1`` converges only for ``|θ̇1| < 6.7 rad/s``
whatever the degree (the acceleration error along ``θ̇1`` is 1 % at 2 rad/s, 5 % at 3,
15 % at 4). The fixed point is an exact
zero: constant terms are checked to vanish and dropped (SPEC.md 9).

Certificate
-----------
``V(x) = xᵀ P x`` and a level ``ρ`` with, for the polynomial vector field ``f``, the
S-procedure certificate (sums of squares, Putinar form)

    −V̇(x) − λ(x) (ρ − V(x)) − ε V(x)   SOS,   λ SOS, λ(0) = 0,                 (L)
    u_max ∓ u(x) − σ±(x) (ρ − V(x))      SOS,   σ± SOS,                          (U)

so ``V̇ < 0`` on ``{0 < V ≤ ρ}`` (the sublevel set is invariant and every solution in it
converges to 0), and ``|u| ≤ u_max`` on it (the amplifier never saturates there, so the
certificate also holds for the saturated loop). Optionally the set is kept inside a
*validity box* ``|x_i| ≤ b_i`` where the polynomial matches the true loop
(:func:`validity_box`; for fixed ``P``: ``ρ ≤ b_i² / (P⁻¹)_ii``). ``ρ`` is maximised by
bisection for a fixed ``P`` (the *λ-step*; feasibility is monotone in ``ρ``); ``P`` is then
improved with the multipliers fixed (the *V-step*, linear in ``P``: minimise ``tr P`` in
the previous balanced coordinates, which grows the short axes first; the box enters as an
LMI), alternating as in Tedrake's *Underactuated Robotics* (Lyapunov chapter). The first
candidate is Drake's default: ``AᵀP + PA = −I`` on the linearisation.

Every program is written in *balanced* coordinates ``z = Lᵀ x`` (``P = L Lᵀ``, so
``V = zᵀz``). Without balancing the problem is badly scaled (angles against rates,
``k_p2 = 1000``): Drake's ``RegionOfAttraction`` on the raw coordinates, for the default
candidate, took 60–350 s and returned levels *above* what is possible (Clarabel 0.0204,
CSDP 0.0223, SCS "solved inaccurate" 0.104), while sampling finds states with
``V = 0.0152`` and ``V̇ ≥ 0``; balanced, the same candidate certifies 0.0100. Solver
success is not enough, so every certificate is checked a posteriori by sampling
(:func:`a_posteriori_check`, :func:`sampled_level_bound`), and
:func:`drake_region_of_attraction` runs Drake's own ``RegionOfAttraction`` on the
balanced system as a cross-check (it agrees with the λ-step's Lyapunov level to 0.2 %).

What the certificate does not cover: it is exact for the polynomial, not for the true
closed loop (the Taylor remainder is measured by :func:`approximation_report`, not
bounded), and the sampled-data loop (400 Hz, state estimator) is checked by simulation
(:func:`boundary_check`), not certified.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Optional, Sequence

import numpy as np
import pydrake.symbolic as sym
from pydrake.math import RealContinuousLyapunovEquation
from pydrake.solvers import ClarabelSolver, CsdpSolver, MathematicalProgram, ScsSolver

from ..errors import ConfigurationError, ModelError, PartitionError

#: Open-source SDP solvers bundled with Drake (Mosek is present but unlicensed).
SOLVERS = {"clarabel": ClarabelSolver, "csdp": CsdpSolver, "scs": ScsSolver}


# ----------------------------------------------------------------------------- series

class _Series:
    """Truncated multivariate power series (``symbolic.Polynomial``) of total degree ≤ ``degree``."""

    def __init__(self, degree: int):
        self.degree = int(degree)

    def trunc(self, p: sym.Polynomial) -> sym.Polynomial:
        out = sym.Polynomial()
        for mono, coef in p.monomial_to_coefficient_map().items():
            if mono.total_degree() <= self.degree:
                out.AddProduct(coef, mono)
        return out

    def mul(self, *factors) -> sym.Polynomial:
        out = factors[0]
        for p in factors[1:]:
            out = self.trunc(out * p)
        return out

    @staticmethod
    def constant(p: sym.Polynomial) -> float:
        for mono, coef in p.monomial_to_coefficient_map().items():
            if mono.total_degree() == 0:
                return float(coef.Evaluate())
        return 0.0

    def reciprocal(self, p: sym.Polynomial, what: str) -> sym.Polynomial:
        """``1/p`` as a series; ``p(0)`` must not vanish."""
        a0 = self.constant(p)
        if not (math.isfinite(a0) and abs(a0) > 1e-12):
            raise ModelError(f"{what} vanishes at the upright: the EIC law is singular there")
        r = p - sym.Polynomial(a0)
        term = sym.Polynomial(1.0 / a0)
        out = term
        for _ in range(self.degree):
            term = self.mul(term, r * (-1.0 / a0))
            out = out + term
        return out

    def taylor(self, expr, variables) -> sym.Polynomial:
        """Taylor polynomial at 0 of a (trigonometric) expression in ``variables``."""
        variables = list(variables)
        e = expr if isinstance(expr, sym.Expression) else sym.Expression(expr)
        if not e.GetVariables().IsSubsetOf(sym.Variables(variables)):
            raise ModelError("internal: expression has variables outside the expansion point")
        env = {v: 0.0 for v in variables}
        p = sym.Polynomial(sym.TaylorExpand(e, env, self.degree), sym.Variables(variables))
        return _clean(p)


def _clean(p: sym.Polynomial, relative: float = 1e-12) -> sym.Polynomial:
    """Drop coefficients below ``relative`` × the largest (round-off of cancelled terms)."""
    coefs = [abs(float(c.Evaluate())) for c in p.monomial_to_coefficient_map().values()]
    if not coefs:
        return p
    return p.RemoveTermsWithSmallCoefficients(relative * max(coefs))


def _quadratic(z, M=None) -> sym.Expression:
    """``zᵀ M z`` (``M`` float or decision variables; identity when omitted) as one Expression."""
    out = sym.Expression(0.0)
    for i in range(len(z)):
        if M is None:
            out = out + z[i] * z[i]
            continue
        for j in range(len(z)):
            out = out + z[i] * M[i, j] * z[j]
    return out


def _linear(T: np.ndarray, z) -> list:
    """``T z`` for a float matrix and a vector of Variables/Expressions."""
    return [sum((float(T[i, j]) * z[j] for j in range(len(z))), sym.Expression(0.0)) for i in range(T.shape[0])]


def _compile(p: sym.Polynomial, variables) -> tuple:
    """``(coefficients, exponents)`` for vectorised evaluation of a polynomial."""
    items = list(p.monomial_to_coefficient_map().items())
    if not items:
        return np.zeros(1), np.zeros((1, len(variables)), dtype=int)
    coef = np.array([float(c.Evaluate()) for _, c in items])
    expo = np.array([[mono.degree(v) for v in variables] for mono, _ in items], dtype=int)
    return coef, expo


def _evaluate(compiled, X: np.ndarray) -> np.ndarray:
    coef, expo = compiled
    X = np.atleast_2d(X)
    top = int(expo.max()) if expo.size else 0
    powers = np.empty((top + 1,) + X.shape)
    powers[0] = 1.0
    for k in range(1, top + 1):
        powers[k] = powers[k - 1] * X
    cols = np.arange(X.shape[1])
    mono = np.prod(powers[expo, :, cols[None, :]], axis=1)  # (terms, k)
    return coef @ mono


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
    from ..eic_setup import EicScenario, physical_model
    from ..experiment import make_scenario
    from ..motor import DcMotorParameters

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

    # The upright must be an exact zero of f (SPEC.md 9): check, then drop constants.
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
        from ..controllers.eic import EicGains, make_eic_family_controller
        from ..robots import make_plant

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


# ----------------------------------------------------------------------------- certificate

@dataclasses.dataclass
class Certificate:
    """Sublevel set ``{x : xᵀ P x ≤ ρ}`` certified for the polynomial loop.

    Attributes
    ----------
    P : (4, 4) ndarray
        Lyapunov matrix, ``V(x) = xᵀ P x`` (controller coordinates, rad and rad/s).
    rho : float
        Certified level.
    solver : str
    seconds : float
        Wall time of the whole search.
    history : list of dict
        Per alternation step: ``rho``, ``volume``, ``volume_gain`` of the V-step that followed.
    multiplier_degree : int
        Degree of ``λ``.
    input_limit : float or None
        ``u_max`` of constraint (U) (None: not imposed).
    limited_by : str
        ``"lyapunov"`` or ``"input"``: the constraint active at the final level.
    rho_lyapunov, rho_input, rho_box : float
        The levels each constraint alone allows (final ``P``; ``rho`` is their minimum up to
        the bisection tolerance).
    state_names : tuple of str
    bounds : (4,) ndarray
        Validity box ``|x_i| ≤ b_i`` the set was kept inside (``inf``: none).
    """

    P: np.ndarray
    rho: float
    solver: str
    seconds: float
    history: list
    multiplier_degree: int
    input_limit: Optional[float]
    limited_by: str
    rho_lyapunov: float
    rho_input: float
    state_names: tuple
    rho_box: float = math.inf
    bounds: np.ndarray = dataclasses.field(default_factory=lambda: np.full(4, np.inf))

    def V(self, X) -> np.ndarray:
        """``xᵀ P x`` at states ``X`` (k × 4).

        Parameters
        ----------
        X : (k, 4) array_like
            States ``(θ1, θ2, θ̇1, θ̇2)`` (controller coordinates).
        """
        X = np.atleast_2d(np.asarray(X, float))
        return np.einsum("ki,ij,kj->k", X, self.P, X)

    @property
    def extents(self) -> np.ndarray:
        """Half-width of the set along each coordinate, ``√(ρ (P⁻¹)_ii)``."""
        return np.sqrt(self.rho * np.diag(np.linalg.inv(self.P)))

    @property
    def semi_axes(self) -> np.ndarray:
        """Semi-axes of the ellipsoid (mixed units), ascending."""
        return np.sort(np.sqrt(self.rho / np.linalg.eigvalsh(self.P)))

    @property
    def volume_proxy(self) -> float:
        """``√(ρ⁴ / det P)`` (∝ the ellipsoid's volume)."""
        return float(np.sqrt(self.rho ** 4 / np.linalg.det(self.P)))

    def boundary_samples(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` states with ``V = ρ``, uniform directions in balanced coordinates.

        Parameters
        ----------
        count : int
            Number of samples.
        seed : int
            Seed of the samples.
        """
        rng = np.random.default_rng([seed, 4242])
        d = rng.normal(size=(count, 4))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return self.from_balanced(d * math.sqrt(self.rho))

    def interior_samples(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` states uniform in the ellipsoid ``V ≤ ρ``.

        Parameters
        ----------
        count : int
            Number of samples.
        seed : int
            Seed of the samples.
        """
        rng = np.random.default_rng([seed, 4343])
        d = rng.normal(size=(count, 4))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = rng.uniform(size=(count, 1)) ** 0.25
        return self.from_balanced(d * r * math.sqrt(self.rho))

    def from_balanced(self, Z) -> np.ndarray:
        """``x = L⁻ᵀ z`` (``P = L Lᵀ``).

        Parameters
        ----------
        Z : (k, 4) array_like
            States in balanced coordinates.
        """
        L = np.linalg.cholesky(self.P)
        return np.linalg.solve(L.T, np.atleast_2d(Z).T).T

    def ray_point(self, direction) -> np.ndarray:
        """The boundary point along a direction ``d`` of state space, ``d √(ρ / V(d))``.

        Parameters
        ----------
        direction : (4,) array_like
            A non-zero state direction.
        """
        d = np.asarray(direction, float)
        return d * math.sqrt(self.rho / float(self.V(d)[0]))

    def to_dict(self) -> dict:
        """Plain data (infinite levels and bounds as None)."""
        fin = lambda v: None if not math.isfinite(v) else float(v)  # noqa: E731
        history = [{k: (fin(v) if isinstance(v, float) else v) for k, v in h.items()} for h in self.history]
        return {"P": self.P.tolist(), "rho": self.rho, "P_over_rho": (self.P / self.rho).tolist(),
                "state_names": list(self.state_names), "solver": self.solver, "seconds": self.seconds,
                "multiplier_degree": self.multiplier_degree, "input_limit": self.input_limit,
                "limited_by": self.limited_by, "rho_lyapunov": fin(self.rho_lyapunov),
                "rho_input": fin(self.rho_input), "rho_box": fin(self.rho_box),
                "bounds": [None if not np.isfinite(b) else float(b) for b in self.bounds],
                "extents": self.extents.tolist(),
                "semi_axes": self.semi_axes.tolist(), "history": history}


class _Balanced:
    """The polynomial loop in coordinates ``z = Lᵀ x`` with ``P = L Lᵀ`` (``V = zᵀz``)."""

    def __init__(self, loop: PolynomialLoop, P: np.ndarray, z):
        try:
            L = np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            raise ModelError("Lyapunov matrix P is not positive definite") from None
        self.L = L
        self.z = z
        self.Z = sym.Variables(z)
        Tx = np.linalg.inv(L.T)  # x = Tx z
        xz = _linear(Tx, z)
        subs = {loop.variables[i]: xz[i] for i in range(4)}
        fx = [p.ToExpression().Substitute(subs) for p in loop.f]
        self.f = [_clean(sym.Polynomial(sum((float(L[j, i]) * fx[j] for j in range(4)), sym.Expression(0.0)),
                                        self.Z)) for i in range(4)]
        self.u = _clean(sym.Polynomial(loop.u.ToExpression().Substitute(subs), self.Z))

    def vdot(self, V: sym.Polynomial) -> sym.Polynomial:
        return sum((V.Differentiate(self.z[i]) * self.f[i] for i in range(4)), sym.Polynomial())


def _multiplier(prog, z, degree: int, homogeneous: bool):
    """SOS multiplier of ``degree`` (even); ``homogeneous``: no constant term (``λ(0) = 0``)."""
    half = degree // 2
    basis = [m for m in sym.MonomialBasis(sym.Variables(z), half)
             if not (homogeneous and m.total_degree() == 0)]
    poly, _ = prog.NewSosPolynomial(np.array(basis))
    return poly


class _Search:
    """The SOS programs (λ-step, V-step) in balanced coordinates."""

    def __init__(self, loop: PolynomialLoop, solver: str, multiplier_degree: int,
                 input_limit: Optional[float], margin: float):
        if solver not in SOLVERS:
            raise ConfigurationError(f"unknown SDP solver '{solver}': use one of {', '.join(SOLVERS)}")
        s = SOLVERS[solver]()
        if not s.available() or not s.enabled():
            raise ConfigurationError(f"SDP solver '{solver}' is not available in this Drake build")
        if multiplier_degree not in (2, 4):
            raise ConfigurationError(f"multiplier degree must be 2 or 4, got {multiplier_degree}")
        if input_limit is not None and not (np.isfinite(input_limit) and input_limit > 0):
            raise ConfigurationError(f"input limit must be positive, got {input_limit}")
        self.loop = loop
        self.solver = s
        self.solver_name = solver
        self.k = multiplier_degree
        self.limit = input_limit
        self.margin = margin
        self.z = np.array([sym.Variable(f"z{i}") for i in range(4)])
        self.solves = 0

    def _solve(self, prog):
        self.solves += 1
        return self.solver.Solve(prog)

    # λ-step: feasibility of (L) and (U) at a fixed level for V = zᵀz.
    def lyapunov_feasible(self, b: _Balanced, rho: float):
        z = self.z
        prog = MathematicalProgram()
        prog.AddIndeterminates(z)
        V = sym.Polynomial(_quadratic(z), b.Z)
        lam = _multiplier(prog, z, self.k, homogeneous=True)
        prog.AddSosConstraint(-b.vdot(V) - lam * (sym.Polynomial(rho) - V) - self.margin * V)
        r = self._solve(prog)
        return _clean(r.GetSolution(lam), 1e-9) if r.is_success() else None

    def input_feasible(self, b: _Balanced, rho: float):
        z = self.z
        prog = MathematicalProgram()
        prog.AddIndeterminates(z)
        V = sym.Polynomial(_quadratic(z), b.Z)
        sigmas = []
        for sign in (1.0, -1.0):
            sigma = _multiplier(prog, z, 2, homogeneous=False)
            prog.AddSosConstraint(sym.Polynomial(self.limit) - b.u * sign - sigma * (sym.Polynomial(rho) - V))
            sigmas.append(sigma)
        r = self._solve(prog)
        return [_clean(r.GetSolution(s), 1e-9) for s in sigmas] if r.is_success() else None

    def max_level(self, b: _Balanced, feasible, guess: float, rel_tol: float, cap: float = math.inf):
        """Largest ``ρ ≤ cap`` with ``feasible(b, ρ)`` (doubling, then bisection); ``(ρ, solution)``.

        Feasibility is monotone in ``ρ`` (a multiplier valid at ``ρ`` is valid below it,
        since ``λ (ρ − ρ')`` is SOS), so bisection is exact up to ``rel_tol``. When ``cap``
        is feasible it is returned (the level is then at least ``cap``).
        """
        if math.isfinite(cap):
            sol = feasible(b, cap)
            if sol is not None:
                return cap, sol
            guess = min(guess, 0.5 * cap)
        lo, sol_lo, hi = 0.0, None, guess
        for _ in range(40):
            sol = feasible(b, hi)
            if sol is None:
                break
            lo, sol_lo = hi, sol
            if hi >= cap:
                return lo, sol_lo
            hi = min(2.0 * hi, cap)
        else:
            raise ModelError("the level set is unbounded: the certificate search did not terminate")
        if sol_lo is None:
            for _ in range(40):  # shrink until feasible
                hi_fail = hi
                hi = hi / 4.0
                sol = feasible(b, hi)
                if sol is not None:
                    lo, sol_lo, hi = hi, sol, hi_fail
                    break
            else:
                return 0.0, None
        while hi - lo > rel_tol * lo:
            mid = 0.5 * (lo + hi)
            sol = feasible(b, mid)
            if sol is None:
                hi = mid
            else:
                lo, sol_lo = mid, sol
        return lo, sol_lo

    def v_step(self, b: _Balanced, lam, sigmas, bounds=None):
        """Best ``P_z`` with the multipliers fixed, region ``{zᵀ P_z z ≤ 1}``; ``(P_z, gain)``.

        In the previous balanced coordinates (previous region ``zᵀz ≤ 1``, so ``P_z = I``
        is feasible) minimise ``tr P_z`` (the sum of inverse squared semi-axes: it grows the
        short axes first). ``gain = det(P_z)^(−1/2)`` is the volume ratio. The validity box
        enters as ``[[b_i², c_iᵀ], [c_i, P_z]] ⪰ 0`` with ``x_i = c_iᵀ z`` (Schur complement of
        ``c_iᵀ P_z⁻¹ c_i ≤ b_i²``, the half-width of the set along ``x_i``).
        """
        z = self.z
        prog = MathematicalProgram()
        prog.AddIndeterminates(z)
        Pz = prog.NewSymmetricContinuousVariables(4, "P")
        V = sym.Polynomial(_quadratic(z, Pz), b.Z)
        zz = sym.Polynomial(_quadratic(z), b.Z)
        prog.AddSosConstraint(-b.vdot(V) - lam * (sym.Polynomial(1.0) - V) - self.margin * zz)
        if sigmas is not None:
            for sign, sigma in zip((1.0, -1.0), sigmas):
                prog.AddSosConstraint(sym.Polynomial(self.limit) - b.u * sign - sigma * (sym.Polynomial(1.0) - V))
        lower = np.empty((4, 4), dtype=object)
        for i in range(4):
            for j in range(4):
                lower[i, j] = sym.Expression(Pz[i, j]) - (1e-6 if i == j else 0.0)
        prog.AddPositiveSemidefiniteConstraint(lower)
        if bounds is not None:
            Tx = np.linalg.inv(b.L.T)  # x = Tx z
            for i, bi in enumerate(bounds):
                if np.isfinite(bi):
                    c = Tx[i]
                    M = np.empty((5, 5), dtype=object)
                    M[0, 0] = sym.Expression(bi * bi)
                    for j in range(4):
                        M[0, j + 1] = M[j + 1, 0] = sym.Expression(c[j])
                        for k in range(4):
                            M[j + 1, k + 1] = sym.Expression(Pz[j, k])
                    prog.AddPositiveSemidefiniteConstraint(M)
        prog.AddLinearCost(sum(Pz[i, i] for i in range(4)))
        r = self._solve(prog)
        if not r.is_success():
            return None, 1.0
        Pz_val = r.GetSolution(Pz)
        Pz_val = 0.5 * (Pz_val + Pz_val.T)
        w = np.linalg.eigvalsh(Pz_val)
        if w[0] <= 0:
            return None, 1.0
        return Pz_val, float(1.0 / np.sqrt(np.prod(w)))


def _scaled_multiplier(p: sym.Polynomial, z, scale: float) -> sym.Polynomial:
    """``p(√scale · z)``: a multiplier in coordinates rescaled by ``1/√scale``."""
    s = math.sqrt(scale)
    return sym.Polynomial(p.ToExpression().Substitute({zi: s * zi for zi in z}), sym.Variables(z))


def certify(loop: PolynomialLoop, *, solver: str = "clarabel", multiplier_degree: int = 2,
            iterations: int = 8, input_limit: Optional[float] = None, bounds=None,
            candidate: Optional[np.ndarray] = None,
            rel_tol: float = 5e-3, min_gain: float = 1.01, margin: float = 1e-6,
            backoff: float = 0.98) -> Certificate:
    """Largest certified sublevel set ``xᵀPx ≤ ρ`` of the polynomial loop (module docstring).

    Parameters
    ----------
    loop : PolynomialLoop
    solver : {"clarabel", "csdp", "scs"}
        SDP solver (bundled with Drake).
    multiplier_degree : {2, 4}
        Degree of the multiplier ``λ`` in (L).
    iterations : int
        V-steps of the alternation (0: only the first candidate's level).
    input_limit : float, optional
        ``u_max`` of constraint (U) (V); None leaves the input unconstrained.
    bounds : (4,) array_like, optional
        Validity box: the set is kept inside ``|x_i| ≤ b_i`` (``inf`` entries: no bound),
        e.g. from :func:`validity_box`; for fixed ``P`` the box allows
        ``ρ ≤ min_i b_i² / (P⁻¹)_ii``.
    candidate : (4, 4) array_like, optional
        First ``P`` (default: ``AᵀP + PA = −I``, Drake's choice).
    rel_tol : float
        Relative tolerance of the bisection on ``ρ``.
    min_gain : float
        Stop the alternation when a V-step grows the volume by less than this factor.
    margin : float
        ``ε`` of (L) in balanced coordinates.
    backoff : float
        The V-step starts from the multipliers at ``backoff · ρ`` (strictly feasible).

    Returns
    -------
    Certificate
    """
    if not (isinstance(iterations, (int, np.integer)) and iterations >= 0):
        raise ConfigurationError(f"iterations must be an integer >= 0, got {iterations}")
    start = time.perf_counter()
    eig = np.linalg.eigvals(loop.A)
    if not np.all(eig.real < 0):
        raise ModelError(f"the linearised closed loop is not Hurwitz (max Re λ = {eig.real.max():+.4g}): "
                         "no region of attraction to certify")
    search = _Search(loop, solver, multiplier_degree, input_limit, margin)
    bounds = np.full(4, np.inf) if bounds is None else np.asarray(bounds, float).reshape(4)
    if np.any(np.isnan(bounds)) or np.any(bounds <= 0):
        raise ConfigurationError(f"validity bounds must be positive, got {bounds.tolist()}")

    def box_level(P):
        diag = np.diag(np.linalg.inv(P))
        return float(np.min(bounds ** 2 / diag))

    P = RealContinuousLyapunovEquation(loop.A, np.eye(4)) if candidate is None else np.asarray(candidate, float)
    P = 0.5 * (P + P.T)
    history = []
    guess = 0.5 * sampled_level_bound(loop, P, input_limit, count=1000)["rho_bound"]
    if not (math.isfinite(guess) and guess > 0):
        guess = 1.0
    best = None
    for it in range(iterations + 1):
        b = _Balanced(loop, P, search.z)
        # Each search stops at the level another constraint already allows (cheaper).
        rho_b = box_level(P)
        rho_l, lam = search.max_level(b, search.lyapunov_feasible, guess, rel_tol, cap=rho_b)
        if input_limit is not None:
            rho_u, sig = search.max_level(b, search.input_feasible, guess, rel_tol, cap=min(rho_b, rho_l))
        else:
            rho_u, sig = math.inf, None
        rho = min(rho_l, rho_u, rho_b)
        if rho <= 0:
            raise ModelError(f"no certifiable level set for this candidate (solver {solver})")
        entry = {"iteration": it, "rho": rho, "volume": float(np.sqrt(rho ** 4 / np.linalg.det(P)))}
        history.append(entry)
        if best is None or entry["volume"] > best[2]["volume"]:
            best = (P.copy(), rho, entry)
        if it == iterations:
            break
        # V-step from strictly feasible multipliers at backoff·ρ.
        rho_k = backoff * rho
        lam = search.lyapunov_feasible(b, rho_k)
        sig = search.input_feasible(b, rho_k) if input_limit is not None else None
        if lam is None or (input_limit is not None and sig is None):
            break
        Pn = P / rho_k
        bn = _Balanced(loop, Pn, search.z)
        lam_n = _scaled_multiplier(lam, search.z, rho_k)
        # (U) scales by ρ_k: u_max ∓ u − σ(ρ_k − V) = u_max ∓ u − ρ_k σ(√ρ_k z)(1 − V_n).
        sig_n = None if sig is None else [_scaled_multiplier(s, search.z, rho_k) * rho_k for s in sig]
        Pz, beta = search.v_step(bn, lam_n, sig_n, bounds)
        entry["volume_gain"] = beta
        if Pz is None or beta < min_gain:
            break
        P_new = bn.L @ Pz @ bn.L.T
        P = 0.5 * (P_new + P_new.T)
        guess = 1.0
    P, rho, _ = best
    # The levels each constraint allows alone, for the report (uncapped searches).
    b = _Balanced(loop, P, search.z)
    rho_l, _ = search.max_level(b, search.lyapunov_feasible, rho, rel_tol)
    rho_u = search.max_level(b, search.input_feasible, rho, rel_tol)[0] if input_limit is not None else math.inf
    rho_b = box_level(P)
    limits = {"lyapunov": rho_l, "input": rho_u}
    diag = np.diag(np.linalg.inv(P))
    i_box = int(np.argmin(bounds ** 2 / diag))
    limits[f"box {loop.state_names[i_box]}"] = rho_b
    limited = min(limits, key=limits.get)
    return Certificate(P=P, rho=float(rho), solver=solver, seconds=time.perf_counter() - start,
                       history=history, multiplier_degree=multiplier_degree, input_limit=input_limit,
                       limited_by=limited, rho_lyapunov=float(rho_l), rho_input=float(rho_u),
                       state_names=loop.state_names, rho_box=float(rho_b), bounds=bounds)


# ----------------------------------------------------------------------------- checks

def acceleration_error(loop: PolynomialLoop, exact: "ExactLoop", x) -> float:
    """Relative error of the polynomial's accelerations, ``‖q̈_poly − q̈‖ / ‖q̈‖`` at ``x``.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    exact : ExactLoop
        The true closed loop.
    x : (4,) array_like
        State (controller coordinates).
    """
    xdot, _, _ = exact.vector_field(x)
    f = loop.evaluate(x)[0]
    return float(np.linalg.norm(f[2:] - xdot[2:]) / max(np.linalg.norm(xdot[2:]), 1e-12))


#: Largest magnitudes tried by :func:`validity_box` (angles, rates).
VALIDITY_CAPS = (math.pi / 2, math.pi / 2, 50.0, 50.0)


def validity_box(loop: PolynomialLoop, spec: LoopSpecification, tolerance: float = 0.02,
                 points: int = 40) -> np.ndarray:
    """Per-coordinate bounds where the polynomial matches the true loop to ``tolerance``.

    Along each coordinate axis (both signs, the other coordinates zero) the relative
    acceleration error (:func:`acceleration_error`, unsaturated true loop) is evaluated on
    a geometric grid up to :data:`VALIDITY_CAPS`; ``b_i`` is the last magnitude before it
    first exceeds ``tolerance`` (``inf`` if it never does). For the Furuta this is
    ``|θ̇1| ≲ 2.5 rad/s``: the BEM's centrifugal denominator ``c + b θ̇1²`` puts a complex
    pole at ``|θ̇1| ≈ 6.7 rad/s``, the radius of convergence of its Taylor series, so no
    degree helps beyond it.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    spec : LoopSpecification
        The loop's specification (for the true loop).
    tolerance : float
        Largest relative acceleration error accepted.
    points : int
        Grid points per axis and sign.

    Returns
    -------
    (4,) ndarray
    """
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise ConfigurationError(f"approximation tolerance must be positive, got {tolerance}")
    exact = ExactLoop(spec, saturate=False)
    out = np.full(4, np.inf)
    for i, cap in enumerate(VALIDITY_CAPS):
        grid = np.geomspace(cap / 200.0, cap, points)
        for sign in (1.0, -1.0):
            last = 0.0
            for g in grid:
                x = np.zeros(4)
                x[i] = sign * g
                if acceleration_error(loop, exact, x) > tolerance:
                    out[i] = min(out[i], last if last > 0 else g)
                    break
                last = g
    return out


def sampled_level_bound(loop: PolynomialLoop, P: np.ndarray, input_limit: Optional[float] = None,
                        count: int = 4000, seed: int = 0, scales: int = 400,
                        level_range: tuple = (1e-8, 1e6)) -> dict:
    """Sampled upper bound on any certifiable level of ``V = xᵀPx`` for the polynomial.

    Along ``count`` random directions (balanced coordinates) the first level where
    ``V̇ ≥ 0`` (or ``|u| ≥ u_max``) is found on a geometric grid of levels in
    ``level_range``; the smallest over the directions bounds every valid ``ρ`` from above
    (a certificate above it is wrong). Levels beyond the range count as ``inf``.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    P : (4, 4) ndarray
        The candidate ``V = xᵀPx``.
    input_limit : float, optional
        ``u_max`` (V); also bound the level where ``|u|`` reaches it.
    count : int
        Number of samples.
    seed : int
        Seed of the samples.
    scales : int
        Levels of the geometric grid.
    level_range : tuple of float
        ``(lowest, highest)`` level searched.

    Returns
    -------
    dict
        ``rho_bound`` (min of both), ``rho_vdot``, ``rho_input``, ``directions``.
    """
    rng = np.random.default_rng([seed, 5151])
    L = np.linalg.cholesky(P)
    d = rng.normal(size=(count, 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Xd = np.linalg.solve(L.T, d.T).T  # V(Xd) = 1
    s = np.sqrt(np.geomspace(level_range[0], level_range[1], scales))
    first_v = np.full(count, np.inf)
    first_u = np.full(count, np.inf)
    for si in s:
        X = si * Xd
        vd = 2.0 * np.sum((X @ P) * loop.evaluate(X), axis=1)
        hit = (vd >= 0) & ~np.isfinite(first_v)
        first_v[hit] = si * si
        if input_limit is not None:
            hit_u = (np.abs(loop.evaluate_input(X)) >= input_limit) & ~np.isfinite(first_u)
            first_u[hit_u] = si * si
        if np.isfinite(first_v).all() and (input_limit is None or np.isfinite(first_u).all()):
            break
    rv, ru = float(first_v.min()), float(first_u.min())
    return {"rho_bound": min(rv, ru), "rho_vdot": rv, "rho_input": ru, "directions": count}


def a_posteriori_check(loop: PolynomialLoop, cert: Certificate, count: int = 20000, seed: int = 0) -> dict:
    """Sample the certified set: ``V̇ < 0`` and ``|u| ≤ u_max`` for the polynomial.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    count : int
        Number of samples.
    seed : int
        Seed of the samples.

    Returns
    -------
    dict
        ``samples``, ``max_vdot_ratio`` (max of ``V̇ / V``, must be < 0), ``max_abs_u``,
        ``inside_box``, ``ok`` (all of these hold and ``ρ`` is below the sampled bound),
        the sampled bounds of :func:`sampled_level_bound` (Lyapunov, input, both), and
        ``fraction_of_sampled_limit`` (``ρ`` over the smallest of the sampled bound and
        the box level: how much the SOS relaxation gives away).
    """
    X = np.vstack([cert.interior_samples(count // 2, seed), cert.boundary_samples(count - count // 2, seed)])
    V = cert.V(X)
    vd = 2.0 * np.sum((X @ cert.P) * loop.evaluate(X), axis=1)
    ratio = float(np.max(vd / V))
    umax = float(np.max(np.abs(loop.evaluate_input(X))))
    bound = sampled_level_bound(loop, cert.P, cert.input_limit, count=4000, seed=seed, scales=300,
                                level_range=(0.1 * cert.rho, 100.0 * cert.rho))
    ext = cert.extents
    inside = bool(np.all(ext <= cert.bounds * (1 + 1e-6)))
    ok = ratio < 0 and (cert.input_limit is None or umax <= cert.input_limit * (1 + 1e-6)) \
        and cert.rho <= bound["rho_bound"] * (1 + 1e-6) and inside
    limit = min(bound["rho_bound"], cert.rho_box)
    return {"samples": int(len(X)), "max_vdot_ratio": ratio, "max_abs_u": umax, "inside_box": inside,
            "ok": bool(ok), "sampled_level_bound": bound["rho_bound"], "sampled_lyapunov_bound": bound["rho_vdot"],
            "sampled_input_bound": bound["rho_input"],
            "fraction_of_sampled_limit": cert.rho / limit}


def approximation_report(loop: PolynomialLoop, exact: ExactLoop, cert: Certificate, count: int = 200,
                         seed: int = 0) -> dict:
    """Polynomial against the true closed loop at states in the certified set.

    At ``count`` states (half on the boundary ``V = ρ``, half inside) compares ``f`` with
    the true ``ẋ`` (library controller + Drake forward dynamics), ``u`` with the
    controller's voltage, the BEM with the library's solver, and ``V̇`` of both.

    Parameters
    ----------
    loop : PolynomialLoop
        The polynomial closed loop (:func:`polynomial_closed_loop`).
    exact : ExactLoop
        The true closed loop.
    cert : Certificate
        The certified set ``{xᵀPx ≤ ρ}``.
    count : int
        Number of samples.
    seed : int
        Seed of the samples.

    Returns
    -------
    dict
        ``relative_error`` (accelerations, ``‖q̈_poly − q̈‖ / ‖q̈‖``: max, median), ``input_error_V`` (max),
        ``bem_error_rad`` (max), ``margin_ratio`` (max of ``|∇V·(f − ẋ)| / (−V̇_poly)``: < 1
        means the true loop also decreases V there), ``true_vdot_negative`` (all samples),
        ``max_true_u``, ``bem_failures``, ``damped``.
    """
    X = np.vstack([cert.boundary_samples(count // 2, seed + 1), cert.interior_samples(count - count // 2, seed + 1)])
    F = loop.evaluate(X)
    U = loop.evaluate_input(X)
    B = loop.evaluate_bem(X)
    rel, du, db, ratio, vd_true = [], [], [], [], []
    fails = damped = 0
    umax = 0.0
    for x, f, u, b in zip(X, F, U, B):
        xdot, u_true, diag = exact.vector_field(x)
        rel.append(np.linalg.norm(f[2:] - xdot[2:]) / max(np.linalg.norm(xdot[2:]), 1e-12))
        du.append(abs(u - u_true))
        name = [k for k in diag if k.startswith("q_bem[")][0]
        db.append(abs(b - diag[name]))
        g = 2.0 * cert.P @ x
        vp, vt = float(g @ f), float(g @ xdot)
        ratio.append(abs(vt - vp) / max(-vp, 1e-300))
        vd_true.append(vt)
        fails += int(diag["bem_converged"] < 0.5)
        damped += int(diag["Dua_damped"] > 0.5)
        umax = max(umax, abs(u_true))
    rel = np.array(rel)
    return {"samples": int(len(X)), "relative_error": {"max": float(rel.max()), "median": float(np.median(rel))},
            "input_error_V": float(max(du)), "bem_error_rad": float(max(db)),
            "margin_ratio": float(max(ratio)), "true_vdot_negative": bool(np.all(np.array(vd_true) < 0)),
            "max_true_u": float(umax), "bem_failures": int(fails), "damped": int(damped)}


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
        from ..experiment import get_experiment
        from ..scenario import apply_overrides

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
        from ..simulation import simulate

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
    ``SystemExit``, SPEC.md 9) is reported as :class:`ModelError`.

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
