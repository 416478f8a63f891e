"""The float path of the EIC family on a structured-GP model, ``n = m = 1`` (docs/gp-speed.md#float-gp-law).

The GP law (``furuta-eic-gp``) runs :class:`~eic_drake.controllers.eic.EicFamilyController`
on :class:`~eic_drake.gp.structured.StructuredDynamics` (``D̂ = D̄ + A``, ``Ĥ = H̄ + b``)
with the variance-adaptive gains ``k̂ = k + k_n Σ̃``. Its array step evaluates the whole
corrected model (both channels, numpy on length-2 arrays, the GP's memo keys) at each BEM
candidate. For one actuated and one unactuated coordinate, with controller coordinates
that are the plant's (or a permutation of them), the BEM residual reads one row:

    Γ0(p) = D̂_ua(q_p) v_ext + Ĥ_u(q_p, v_p),    q_p = q_p0 + e_u p,  v_p = [q̇_a; 0],

    D̂_ua = D̄_ua + (A^GP_ua + A^iv_ua) m_u,    Ĥ_u = H̄_u + ((ȳ_u + r_u) + h_u) m_u,

``m`` the active mask, ``r`` the GP remainder (``0`` for a pruned model, else the fast
path's stacked kernel product), and ``h_u = w_u0 (b_u − g_u) + w_u3`` the parametric part
(docs/gp.md#instrumental-variables): at ``q̇_u = 0`` its velocity and Coulomb features are
exact zeros, so the four-term sum is that one sum, whatever order the array code adds in.
The parametric part's plant has its velocities set once per step; a candidate sets its
positions and evaluates the gravity and bias terms (three plant calls instead of four).
The nominal ``D̄, H̄`` are the base model's own functions (numpy, unchanged). Any other GP
with ``terms(q, q̇)`` (the model's own code, the sparse GP) is called as it is at each
candidate, and the row read from its answer. The rest mirrors the float step of
:mod:`eic_drake.controllers.eic_scalar` for n = 1, with the gains adapted to the variance
in floats.

Every floating-point operation is the one of the array step, in the same order, so ``u``,
the diagnostics and the memory equal the array step's bit for bit
(``tests/test_gp_law_speed.py``). :func:`gp_float_path_reason` says why a controller
keeps the array step (the controller records it as ``gp_float_path``).
"""

from __future__ import annotations

import math

import numpy as np

from ..dynamics import DynamicsModel
from .eic_scalar import _bem_and_intended, allocate_one


def gp_float_path_reason(ctrl):
    """Why ``ctrl`` cannot take the GP float path (``None`` when it can).

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller.
    """
    from ..gp.structured import StructuredDynamics

    model = ctrl.model
    if ctrl.variance_gains is None:
        return "no variance input"
    if ctrl.n != 1 or ctrl.m != 1 or ctrl.choice_is_underactuated():
        return f"n = {ctrl.n}, m = {ctrl.m} (the GP float path covers n = m = 1)"
    if type(model) is not StructuredDynamics:
        return f"model is {type(model).__name__}, not StructuredDynamics"
    gp = model.residual
    if not callable(getattr(gp, "terms", None)):
        return f"GP {type(gp).__name__} has no terms(q, q̇)"
    c = model.coordinates
    if not (c._is_identity or c._is_permutation):
        return "controller coordinates are not a permutation of the plant's"
    if type(model.base).plant_dynamics is DynamicsModel.plant_dynamics:
        return "base model has no plant_dynamics"
    return None


def _lean_gp(gp) -> bool:
    """Whether the BEM reads ``gp``'s terms from its parts (the fast exact GP, a 2SLS parametric part or none)."""
    from ..gp.fast_predict import FastStructuredGp
    from ..gp.instrumental import ParametricPart
    from ..gp.structured import StructuredGp

    if type(gp) is not FastStructuredGp or type(gp.gp) is not StructuredGp:
        return False
    part = gp.gp.parametric
    return part is None or type(part) is ParametricPart


class GpScalarPlan:
    """Constants of the GP float step (built once; the GP's parameters are read at every step).

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller (:func:`gp_float_path_reason` is ``None`` for it).
    """

    def __init__(self, ctrl):
        model = ctrl.model
        c = model.coordinates
        N = ctrl.N
        # to_model: q = q_p[perm]; to_plant: q_p[perm[i]] = q[i] (index maps: exact)
        perm = list(range(N)) if c._is_identity else [int(k) for k in c._perm]
        self.perm = perm
        self.ka, self.ku = perm[0], perm[1]           # plant indices of q_a and q_u
        self.N = N
        self.coords = c
        self.model = model
        self.base = model.base
        #: Whether a candidate reads the fast exact GP's parts (else it calls the GP's own ``terms``).
        self.lean = _lean_gp(model.residual)
        self.fast = model.residual                    # FastStructuredGp when lean
        self.gp = self.fast.gp if self.lean else self.fast
        self.gain, self.cv = (model.actuator.gain.tolist(), model.actuator.velocity_coefficient.tolist())
        Ti = c.T_inv
        #: ``T⁻¹[:, n]`` at the actuated and unactuated plant entries (0 and 1 for a permutation).
        self.t_a, self.t_u = float(Ti[self.ka, 1]), float(Ti[self.ku, 1])
        (kp1,), (kd1,), (kp2,), (kd2,) = (k.tolist() for k in (ctrl.kp1, ctrl.kd1, ctrl.kp2, ctrl.kd2))
        self.k = (kp1, kd1, kp2, kd2)
        g = ctrl.variance_gains
        self.kn = (float(g.kn1), float(g.kn2), float(g.kn3), float(g.kn4))
        from ..gp.instrumental import ParametricPart

        #: The parametric part a lean candidate reads (read again at every step: the analysis replaces it).
        self.part_type = ParametricPart


def _gains(plan, var):
    """``k̂ = k + k_n max(Σ̃, 0)`` (0 where ``Σ̃`` is not finite), floats (``EicFamilyController._gains``)."""
    vl = var.tolist()
    sa, su = vl[plan.ka], vl[plan.ku]
    sa = max(sa, 0.0) if math.isfinite(sa) else 0.0
    su = max(su, 0.0) if math.isfinite(su) else 0.0
    kp1, kd1, kp2, kd2 = plan.k
    kn1, kn2, kn3, kn4 = plan.kn
    return kp1 + kn1 * sa, kd1 + kn2 * sa, kp2 + kn3 * su, kd2 + kn4 * su


def gp_scalar_step(ctrl, plan: GpScalarPlan, context, x, ref, var, u, diagnostics, memory):
    """One step of the EIC family on a structured-GP model in floats (n = m = 1).

    The math of :meth:`EicFamilyController.step` with the ``variance`` input
    (docs/gp-speed.md#float-gp-law).

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller (gains, choice, options).
    plan : GpScalarPlan
        Its constants.
    context : Context
        The controller's context.
    x, ref, var : ndarray
        ``estimated_state``, ``reference`` and ``variance``.
    u, diagnostics, memory : ndarray
        Written in place.
    """
    N, ka, ku = plan.N, plan.ka, plan.ku
    xl = x.tolist()
    q_a, q_u = xl[ka], xl[ku]
    v_a, v_u = xl[N + ka], xl[N + ku]
    kp1, kd1, kp2, kd2 = _gains(plan, var)
    rl = ref.tolist()
    e_a = q_a - rl[0]
    v_ext = rl[2] - kp1 * e_a - kd1 * (v_a - rl[1])

    # BEM: Γ0(p) = D̂_ua(q_p) v_ext + Ĥ_u(q_p, [v_bem; 0]) (module docstring)
    v_bem = rl[1] if ctrl.bem_use_reference else v_a
    q_buf, v_buf = np.zeros(N), np.zeros(N)  # the candidates' plant state (n = m = 1: N = 2), made per step
    v_buf[ka] = v_bem  # v_p = T⁻¹[v_bem; 0]
    base_dyn = plan.base.plant_dynamics
    t_a, t_u = plan.t_a, plan.t_u
    part = plan.gp.parametric if plan.lean else None
    if plan.lean and (part is None or type(part) is plan.part_type):
        gamma = _lean_gamma(plan, part, q_a, v_ext, t_a, t_u, q_buf, v_buf)
    else:
        terms = plan.fast.terms

        def gamma(p):
            q_buf[ka] = q_a + t_a * p  # q_p = q_p0 + T⁻¹[:, n] p (Gamma.scalar)
            q_buf[ku] = 0.0 + t_u * p
            q_p = q_buf.copy()         # the GP may keep its query
            D_p, H_p = base_dyn(q_p, v_buf)
            A, b = terms(q_p, v_buf.copy())
            return (D_p[ku, ka].item() + A[ku, ka].item()) * v_ext + (H_p[ku].item() + b[ku].item())

    mem = memory.tolist()
    samples = mem[0]
    r, converged, q_e, e_u, v_u_int = _bem_and_intended(ctrl, gamma, mem, q_u, v_u, kp2, kd2)

    # the model at the measured state (the estimator's GP terms are remembered: FastStructuredGp.terms)
    c = plan.coords
    if c._is_identity:  # DynamicsModel.dynamics with identity maps: the same arrays, no copies
        D, H = plan.model.plant_dynamics(x[:N], x[N:])
    else:
        D, H = plan.model.dynamics(c.to_model(x[:N]), c.to_model(x[N:]))
    (d00, d01), (d10, d11) = D.tolist()
    h0, h1 = H.tolist()
    sigma, damped, finite = allocate_one(ctrl, plan, d00, d01, d10, d11, h0, h1, v_a, v_u_int, v_ext, u)
    converged = converged and finite
    mem[0] = 2.0 if samples >= 1 else 1.0
    memory[:] = mem
    diagnostics[:] = [q_e, e_a, e_u, r.residual, converged, r.iterations, sigma, damped, kp1, kd1, kp2, kd2]


def _lean_gamma(plan, part, q_a, v_ext, t_a, t_u, q_buf, v_buf):
    """``Γ0(p)`` from the fast exact GP's parts (module docstring); the velocities already in ``v_buf``."""
    ka, ku, N = plan.ka, plan.ku, plan.N
    gp, fast = plan.gp, plan.fast
    m_u = gp._mask.tolist()[ku]
    C = gp.C
    y_u = gp._y_mean.tolist()[ku]
    base_dyn = plan.base.plant_dynamics
    remainder = fast._remainder
    weights = fast._weights
    exp_terms = fast.basis.exp_terms
    i_ua = C + ku * N + ka
    if part is not None:
        w0, w3 = part.w[ku, 0].item(), part.w[ku, 3].item()
        a_iv = part.A[ku, ka].item()
        unact = not bool(part.basis.actuated[ku])
        # the part's own scratch context (every ParametricPart.terms sets q and v first): one
        # context of that plant in the loop, so less of the cache is evicted between periods
        pplant, pctx = part.basis._plant, part.basis._context
        pplant.SetVelocities(pctx, v_buf)
        set_q, grav, bias = pplant.SetPositions, pplant.CalcGravityGeneralizedForces, pplant.CalcBiasTerm

    def gamma(p):
        q_buf[ka] = q_a + t_a * p  # q_p = q_p0 + T⁻¹[:, n] p: q_a + 0·p, 0 + 1·p (Gamma.scalar)
        q_buf[ku] = 0.0 + t_u * p
        D_p, H_p = base_dyn(q_buf, v_buf)
        if remainder:
            out = (weights @ exp_terms(q_buf, v_buf)).tolist()
            r_b, r_a = out[ku], out[i_ua]
        else:
            r_b = r_a = 0.0
        if part is not None:
            set_q(pctx, q_buf)
            g = grav(pctx).tolist()[ku]
            f0 = bias(pctx).tolist()[ku] - g if unact else -g
            h = f0 * w0 + w3                # features [f0, 0, tanh(0), 1] at q̇_u = 0
            A_ua = (r_a + a_iv) * m_u
            b_u = ((y_u + r_b) + h) * m_u
        else:
            A_ua = r_a * m_u
            b_u = (y_u + r_b) * m_u
        return (D_p[ku, ka].item() + A_ua) * v_ext + (H_p[ku].item() + b_u)

    return gamma
