"""The float path of the EIC family for one unactuated coordinate (docs/simulation.md#lean-laws).

For ``m = 1`` (the Furuta pendulum, the 3-link robot) and a ``MultibodyPlant`` model the
step of :class:`~eic_drake.controllers.eic.EicFamilyController` runs on Python floats:

- the constant coordinate change ``x = (I ⊗ T) x_p`` and ``q_p0 = T⁻¹[:, :n] q_a`` as sparse
  float sums (:class:`SparseMap`), used when every row of the map has at most two nonzero
  entries of ±1. A product by ±1 is exact and a sum of two terms is commutative, so these
  sums equal numpy's matrix products bit for bit; any other map keeps numpy. The
  congruence ``D = T⁻ᵀ D_p T⁻¹`` is two such stages (:meth:`SparseMap.congruence`);
- the BEM ``Γ0(p) = T⁻¹[:, n]ᵀ (ID(q_p(p), v_p, v̇_p) − τ_g(q_p) + b v_p)`` with the
  velocities set once per step, a candidate setting only the positions, and only the
  entries that ``p`` moves and that the row reads touched (docs/controllers.md#the-bem);
- one read of the memory, one write of the memory and one of the diagnostics;
- the two shipped shapes unrolled: :func:`scalar_step_one` (n = 1, identity coordinates)
  and :func:`scalar_step_two` (n = 2, N = 3); every other model takes :func:`scalar_step`
  (docs/simulation.md#third-pass-the-two-shapes-unrolled).

Every floating-point operation is the one of the array form, in the same order, so ``u``,
the diagnostics and the memory equal the previous float path bit for bit (tested against
the copy of commit f7be8a3 in ``tests/reference/``).
"""

from __future__ import annotations

import math

import numpy as np

from ..numerics import _secant


class SparseMap:
    """``y = A x`` on float lists, bit-identical to numpy's ``A @ x`` for a ±1 map with ≤ 2 terms per row.

    Parameters
    ----------
    A : (r, c) array_like
        The map.
    """

    def __init__(self, A):
        A = np.asarray(A, float)
        self.rows = [[(j, float(a)) for j, a in enumerate(row) if a != 0.0] for row in A]
        #: Whether the float sums equal numpy's products bit for bit (≤ 2 terms of ±1 a row).
        self.exact = all(len(r) <= 2 and all(abs(a) == 1.0 for _, a in r) for r in self.rows)

    def apply(self, x):
        """``A x`` (list of float).

        Parameters
        ----------
        x : sequence of float
            The vector.
        """
        out = []
        for r in self.rows:
            s = 0.0
            for j, a in r:
                s += a * x[j]
            out.append(s)
        return out

    def congruence(self, M):
        """``(A M) Aᵀ`` of a square ``M`` given as rows (list of lists of float), in the sums of :meth:`apply`.

        Each stage has at most two nonzero terms per entry, so each entry is rounded once, as
        numpy's ``A @ M @ A.T`` is: the values are numpy's (zeros up to their sign).

        Parameters
        ----------
        M : list of list of float
            The matrix, ``c × c``.
        """
        AM = []
        for r in self.rows:  # A M, row by row
            if len(r) == 1:
                (j, a), = r
                AM.append([0.0 + a * m for m in M[j]])
            elif len(r) == 2:
                (j, a), (k, b) = r
                AM.append([(0.0 + a * mj) + b * mk for mj, mk in zip(M[j], M[k])])
            else:
                acc = [0.0] * len(M)
                for j, a in r:
                    acc = [s + a * m for s, m in zip(acc, M[j])]
                AM.append(acc)
        return [self.apply(row) for row in AM]  # row i of (A M) Aᵀ is A (row i of A M)


class ScalarPlan:
    """Constants of the float step of one controller (built once, read-only during simulation).

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller (``m = 1``, a plain ``MultibodyPlant`` model).
    """

    def __init__(self, ctrl):
        n, N = ctrl.n, ctrl.N
        model = ctrl.model
        c = ctrl._coords
        T, Ti = c.T, c.T_inv
        self.n, self.N = n, N
        self.identity = bool(np.array_equal(T, np.eye(N)))
        to_model = SparseMap(np.kron(np.eye(2), T))       # x_model = (I ⊗ T) x
        to_plant_a = SparseMap(Ti[:, :n])                  # q_p0 = T⁻¹[:, :n] q_a
        force = SparseMap(Ti.T)                           # T⁻ᵀ (·)
        #: Whether the coordinate maps run as float sums (else numpy, the array form).
        self.sparse = to_model.exact and to_plant_a.exact and force.exact
        self.to_model, self.to_plant_a, self.force = to_model, to_plant_a, force
        self.Ti_a = Ti[:, :n].copy()
        # Γ0 reads the unactuated row of T⁻ᵀ (·): its nonzero entries, in order. They are those of
        # T⁻¹'s column n, the plant entries p moves (q_p = q_p0 + T⁻¹[:, n] p): one list, two names.
        self.row = [(k, r) for k, r in enumerate(Ti[:, n].tolist()) if r != 0.0]
        self.moved = self.row
        self.damping = np.asarray(model.damping, float).tolist()
        self.damping_np = np.asarray(model.damping, float)
        self.gain, self.cv = (model.actuator.gain.tolist(), model.actuator.velocity_coefficient.tolist())
        self.input_perm = [int(i) for i in np.argmax(c.input_order, axis=1)]
        self.coords = c
        self.plant = model.plant
        #: The Furuta shape (n = 1, identity coordinates, Γ0 reads and p moves one entry): its
        #: step is :func:`scalar_step_one`, the same operations without lists and loops.
        self.one = self.identity and n == 1 and len(self.row) == 1
        #: The 3-link shape (n = 2, N = 3, a sparse ±1 coordinate map, Γ0 reads and p moves one
        #: entry): :func:`scalar_step_two`.
        self.two = not self.identity and self.sparse and n == 2 and N == 3 and len(self.row) == 1
        self.step = scalar_step_one if self.one else (scalar_step_two if self.two else scalar_step)


def _bem_and_intended(ctrl, gamma, mem, q_u, v_u, kp2, kd2):
    """The warm-started BEM root ``q_e`` of ``gamma`` and ``v_u^int`` (with the optional feed-forward).

    ``mem`` is the memory as a list (``[samples, prev, prev2, jac, d1, d2, ...]``); its
    entries 1–5 are updated in place. Returns ``(root, converged, q_e, e_u, v_u_int)``.

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller (BEM options, period).
    gamma : callable
        ``Γ0(p)`` (float → float).
    mem : list of float
        The memory, updated in place.
    q_u, v_u : float
        The unactuated position and velocity (controller coordinates).
    kp2, kd2 : float
        The unactuated gains.
    """
    samples, prev, prev2, jac = mem[0], mem[1], mem[2], mem[3]
    if samples <= 0:
        guess, jac0 = (q_u if samples == 0 else prev), None
    elif samples == 1:
        guess, jac0 = prev, jac
    else:
        guess, jac0 = 2.0 * prev - prev2, jac
    r = _secant(gamma, guess, jac0, 10, ctrl.bem_step_tolerance, 0.5, 1e-6)  # broyden_solve's scalar path
    converged = r.converged
    q_e = r.x if converged else (prev if samples > 0 else guess)
    if math.isfinite(r.jacobian):
        jac = r.jacobian

    e_u = q_u - q_e
    if ctrl.bem_feedforward and samples > 0:
        T = ctrl.period
        beta = T / (ctrl.bem_filter_time + T)
        d1_old, d2_old = mem[4], mem[5]
        d1 = d1_old + beta * ((q_e - prev) / T - d1_old)
        d2 = d2_old + beta * ((d1 - d1_old) / T - d2_old)
        mem[4], mem[5] = d1, d2
        v_u_int = d2 - kp2 * e_u - kd2 * (v_u - d1)
    else:
        v_u_int = -kp2 * e_u - kd2 * v_u
    mem[1], mem[2], mem[3] = q_e, (prev if samples > 0 else q_e), jac
    return r, converged, q_e, e_u, v_u_int


def scalar_step(ctrl, plan: ScalarPlan, context, x, ref, u, diagnostics, memory):
    """One step of the EIC family in floats (m = 1); the math of :meth:`EicFamilyController.step`.

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller (gains, choice, options, plant context).
    plan : ScalarPlan
        Its constants.
    context : Context
        The controller's context.
    x, ref : ndarray
        ``estimated_state`` and ``reference``.
    u, diagnostics, memory : ndarray
        Written in place.
    """
    n, N = plan.n, plan.N
    plant = plan.plant
    pc = ctrl._plant_entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()  # plant_context()
    if plan.identity:
        ql = x.tolist()
    elif plan.sparse:
        ql = plan.to_model.apply(x.tolist())
    else:
        ql = (ctrl._T2 @ x).tolist()
    q_a, q_u, v_a, v_u = ql[:n], ql[n], ql[N:N + n], ql[N + n]
    kp1, kd1, (kp2,), (kd2,) = ctrl._gain_lists
    rl = ref.tolist()
    r_q, r_v, r_a = rl[:n], rl[n:2 * n], rl[2 * n:]
    e_a = [q_a[i] - r_q[i] for i in range(n)]
    v_ext = [r_a[i] - kp1[i] * e_a[i] - kd1[i] * (v_a[i] - r_v[i]) for i in range(n)]

    # BEM Γ0(p) = rows · (ID(q_p(p), v_p, vdot_p) − τ_g + b v_p): velocities set once.
    v_bem = r_v if ctrl.bem_use_reference else v_a
    if plan.identity:
        v_pl = v_bem + [0.0]
        vdot_pl = v_ext + [0.0]
        q_pl = q_a + [0.0]
    elif plan.sparse:
        f = plan.to_plant_a.apply
        v_pl, vdot_pl, q_pl = f(v_bem), f(v_ext), f(q_a)
    else:
        Ti_a = plan.Ti_a
        v_pl, vdot_pl, q_pl = (Ti_a @ v_bem).tolist(), (Ti_a @ v_ext).tolist(), (Ti_a @ q_a).tolist()
    vdot_p = np.array(vdot_pl)
    damping = plan.damping
    dv = [b * w for b, w in zip(damping, v_pl)]
    plant.SetVelocities(pc, np.array(v_pl))
    forces = ctrl._forces
    ID, G, set_q = plant.CalcInverseDynamics, plant.CalcGravityGeneralizedForces, plant.SetPositions
    terms = [(k, r, dv[k]) for k, r in plan.row]
    q_buf = np.array(q_pl)
    moved = [(k, q_pl[k], cf) for k, cf in plan.moved]

    if len(terms) == 1 and len(moved) == 1:  # one row entry, one moved entry (Furuta, 3-link robot)
        (k_t, r_t, d_t), = terms
        (k_m, q0_m, c_m), = moved

        def gamma(p):
            q_buf[k_m] = q0_m + c_m * p  # q_p = q_p0 + T⁻¹[:, n] p
            set_q(pc, q_buf)
            return 0 + r_t * ((ID(pc, vdot_p, forces).tolist()[k_t] - G(pc).tolist()[k_t]) + d_t)
    else:
        def gamma(p):
            for k, q0, cf in moved:  # q_p = q_p0 + T⁻¹[:, n] p, only the entries p moves
                q_buf[k] = q0 + cf * p
            set_q(pc, q_buf)
            a = ID(pc, vdot_p, forces).tolist()
            g = G(pc).tolist()
            s = 0
            for k, r, d in terms:
                s += r * ((a[k] - g[k]) + d)
            return s

    mem = memory.tolist()
    samples = mem[0]
    r, converged, q_e, e_u, v_u_int = _bem_and_intended(ctrl, gamma, mem, q_u, v_u, kp2, kd2)

    plant.SetPositionsAndVelocities(pc, x)
    D = plant.CalcMassMatrix(pc)
    H = plant.CalcBiasTerm(pc) - G(pc)
    if plan.identity:
        Dl = D.tolist()
        Hl = [h + b * w for h, b, w in zip(H.tolist(), damping, ql[N:])]
    elif plan.sparse:  # T⁻ᵀ D T⁻¹ in float sums (±1, ≤ 2 terms: numpy's values)
        force = plan.force
        Dl = force.congruence(D.tolist())
        Hl = force.apply([h + b * w for h, b, w in zip(H.tolist(), damping, x[N:].tolist())])
    else:
        Dm, Hm = plan.coords.transform(D, H + plan.damping_np * x[N:])
        Dl, Hl = Dm.tolist(), Hm.tolist()
    dua, duu, hu = Dl[n][:n], Dl[n][n], Hl[n]
    stol = ctrl.singular_tolerance * abs(duu)

    null = []
    vn = None
    if n == 2:  # ker D_ua spanned by [d1, −d0]/‖·‖, orientation kept continuous
        norm = math.hypot(dua[0], dua[1])
        vn = [dua[1] / norm, -dua[0] / norm] if norm > 0 else [1.0, 0.0]
        if mem[6] * vn[0] + mem[7] * vn[1] < 0:
            vn = [-vn[0], -vn[1]]
        mem[6], mem[7] = vn
        null = [vn[0] * e_a[0] + vn[1] * e_a[1]]
    qdd, sigma, damped = ctrl.choice.choose_row(dua, duu, hu, v_u_int, v_ext, vn, stol)
    gain, cv = plan.gain, plan.cv
    u_new = []
    for i in range(n):
        Di = Dl[i]
        s = 0
        for j in range(n):
            s += Di[j] * qdd[j]
        tau = s + Di[n] * v_u_int + Hl[i]
        u_new.append((tau + cv[i] * v_a[i]) / gain[i])
    if all(math.isfinite(val) for val in u_new):
        for i, k in enumerate(plan.input_perm):
            u[i] = u_new[k]
    else:
        converged = False
    mem[0] = 2.0 if samples >= 1 else 1.0
    memory[:] = mem
    diagnostics[:] = ([q_e] + e_a + [e_u] + null + [r.residual, converged, r.iterations, sigma, damped]
                      + kp1 + kd1 + [kp2, kd2])


def scalar_step_one(ctrl, plan: ScalarPlan, context, x, ref, u, diagnostics, memory):
    """:func:`scalar_step` for the Furuta shape (``plan.one``): n = 1, N = 2, identity coordinates.

    The same floating-point operations in the same order, unrolled: no lists of one entry, no
    loops over one term, one unpacking of each input and of the mass matrix, the memory and the
    diagnostics written once. Bit-identical to :func:`scalar_step` (tested).

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller.
    plan : ScalarPlan
        Its constants (``plan.one`` true).
    context : Context
        The controller's context.
    x, ref : ndarray
        ``estimated_state`` and ``reference``.
    u, diagnostics, memory : ndarray
        Written in place.
    """
    plant = plan.plant
    pc = ctrl._plant_entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()  # plant_context()
    q_a, q_u, v_a, v_u = x.tolist()
    (kp1,), (kd1,), (kp2,), (kd2,) = ctrl._gain_lists
    r_q, r_v, r_a = ref.tolist()
    e_a = q_a - r_q
    v_ext = r_a - kp1 * e_a - kd1 * (v_a - r_v)

    # BEM Γ0(p) = row (ID(q(p), v_bem, v̇) − τ_g + b v_bem), p in the one entry it moves
    b0, b1 = plan.damping
    (k_t, r_t), = plan.row
    (k_m, c_m), = plan.moved
    d_t = b1 * 0.0 if k_t == 1 else b0 * (r_v if ctrl.bem_use_reference else v_a)
    plant.SetVelocities(pc, np.array((r_v if ctrl.bem_use_reference else v_a, 0.0)))
    vdot_p = np.array((v_ext, 0.0))
    q_buf = np.array((q_a, 0.0))
    q0_m = q_a if k_m == 0 else 0.0
    forces = ctrl._forces
    ID, G, set_q = plant.CalcInverseDynamics, plant.CalcGravityGeneralizedForces, plant.SetPositions

    def gamma(p):
        q_buf[k_m] = q0_m + c_m * p
        set_q(pc, q_buf)
        return 0 + r_t * ((ID(pc, vdot_p, forces).tolist()[k_t] - G(pc).tolist()[k_t]) + d_t)

    mem = memory.tolist()
    samples = mem[0]
    r, converged, q_e, e_u, v_u_int = _bem_and_intended(ctrl, gamma, mem, q_u, v_u, kp2, kd2)

    plant.SetPositionsAndVelocities(pc, x)
    (d00, d01), (d10, d11) = plant.CalcMassMatrix(pc).tolist()
    h0, h1 = (plant.CalcBiasTerm(pc) - G(pc)).tolist()
    h0, h1 = h0 + b0 * v_a, h1 + b1 * v_u
    sigma, damped, finite = allocate_one(ctrl, plan, d00, d01, d10, d11, h0, h1, v_a, v_u_int, v_ext, u)
    converged = converged and finite
    mem[0] = 2.0 if samples >= 1 else 1.0
    memory[:] = mem
    diagnostics[:] = (q_e, e_a, e_u, r.residual, converged, r.iterations, sigma, damped, kp1, kd1, kp2, kd2)


def allocate_one(ctrl, plan, d00, d01, d10, d11, h0, h1, v_a, v_u_int, v_ext, u):
    """The input of n = m = 1: ``q̈_a*`` from the choice, ``u = (D_aa q̈_a* + D_au v_u^int + H_a + c q̇_a) / g``.

    Writes ``u[0]`` only when it is finite (else the last input is held).
    Returns ``(σ_min, damped, finite)``.

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller (choice, singular tolerance).
    plan : object
        ``cv`` and ``gain`` (the actuator's velocity coefficient and gain, lists).
    d00, d01, d10, d11 : float
        ``D`` in controller coordinates.
    h0, h1 : float
        ``H`` (damping included).
    v_a, v_u_int, v_ext : float
        Actuated velocity, intended unactuated acceleration, tracking acceleration.
    u : ndarray
        The input, written in place.
    """
    (qdd,), sigma, damped = ctrl.choice.choose_row([d10], d11, h1, v_u_int, [v_ext], None,
                                                  ctrl.singular_tolerance * abs(d11))
    u_new = ((0 + d00 * qdd + d01 * v_u_int + h0) + plan.cv[0] * v_a) / plan.gain[0]
    finite = math.isfinite(u_new)
    if finite:
        u[0] = u_new
    return sigma, damped, finite


def scalar_step_two(ctrl, plan: ScalarPlan, context, x, ref, u, diagnostics, memory):
    """:func:`scalar_step` for the 3-link shape (``plan.two``): n = 2, N = 3, a sparse ±1 map.

    The same floating-point operations in the same order, with the two-entry lists unrolled
    and the memory and diagnostics written once. Bit-identical to :func:`scalar_step` (tested).

    Parameters
    ----------
    ctrl : EicFamilyController
        The controller.
    plan : ScalarPlan
        Its constants (``plan.two`` true).
    context : Context
        The controller's context.
    x, ref : ndarray
        ``estimated_state`` and ``reference``.
    u, diagnostics, memory : ndarray
        Written in place.
    """
    plant = plan.plant
    pc = ctrl._plant_entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()  # plant_context()
    xl = x.tolist()
    qa0, qa1, q_u, va0, va1, v_u = plan.to_model.apply(xl)
    (kp10, kp11), (kd10, kd11), (kp2,), (kd2,) = ctrl._gain_lists
    rq0, rq1, rv0, rv1, ra0, ra1 = ref.tolist()
    ea0, ea1 = qa0 - rq0, qa1 - rq1
    vx0 = ra0 - kp10 * ea0 - kd10 * (va0 - rv0)
    vx1 = ra1 - kp11 * ea1 - kd11 * (va1 - rv1)

    # BEM Γ0(p) = row (ID(q_p(p), v_p, v̇_p) − τ_g + b v_p): velocities set once
    f = plan.to_plant_a.apply
    v_pl = f((rv0, rv1) if ctrl.bem_use_reference else (va0, va1))
    q_pl = f((qa0, qa1))
    vdot_p = np.array(f((vx0, vx1)))
    damping = plan.damping
    (k_t, r_t), = plan.row
    (k_m, c_m), = plan.moved
    d_t = damping[k_t] * v_pl[k_t]
    plant.SetVelocities(pc, np.array(v_pl))
    forces = ctrl._forces
    ID, G, set_q = plant.CalcInverseDynamics, plant.CalcGravityGeneralizedForces, plant.SetPositions
    q_buf = np.array(q_pl)
    q0_m = q_pl[k_m]

    def gamma(p):
        q_buf[k_m] = q0_m + c_m * p  # q_p = q_p0 + T⁻¹[:, n] p
        set_q(pc, q_buf)
        return 0 + r_t * ((ID(pc, vdot_p, forces).tolist()[k_t] - G(pc).tolist()[k_t]) + d_t)

    mem = memory.tolist()
    samples = mem[0]
    r, converged, q_e, e_u, v_u_int = _bem_and_intended(ctrl, gamma, mem, q_u, v_u, kp2, kd2)

    plant.SetPositionsAndVelocities(pc, x)
    D = plant.CalcMassMatrix(pc)
    H = plant.CalcBiasTerm(pc) - G(pc)
    force = plan.force
    D0, D1, (d20, d21, duu) = force.congruence(D.tolist())
    h0, h1, hu = force.apply([h + b * w for h, b, w in zip(H.tolist(), damping, xl[3:])])

    # ker D_ua spanned by [d1, −d0]/‖·‖, orientation kept continuous
    norm = math.hypot(d20, d21)
    vn = [d21 / norm, -d20 / norm] if norm > 0 else [1.0, 0.0]
    if mem[6] * vn[0] + mem[7] * vn[1] < 0:
        vn = [-vn[0], -vn[1]]
    (qdd0, qdd1), sigma, damped = ctrl.choice.choose_row([d20, d21], duu, hu, v_u_int, [vx0, vx1], vn,
                                                         ctrl.singular_tolerance * abs(duu))
    gain, cv = plan.gain, plan.cv
    u0 = (((0 + D0[0] * qdd0) + D0[1] * qdd1 + D0[2] * v_u_int + h0) + cv[0] * va0) / gain[0]
    u1 = (((0 + D1[0] * qdd0) + D1[1] * qdd1 + D1[2] * v_u_int + h1) + cv[1] * va1) / gain[1]
    if math.isfinite(u0) and math.isfinite(u1):
        u_new = (u0, u1)
        k0, k1 = plan.input_perm
        u[0], u[1] = u_new[k0], u_new[k1]
    else:
        converged = False
    mem[0], mem[6], mem[7] = (2.0 if samples >= 1 else 1.0), vn[0], vn[1]
    memory[:] = mem
    diagnostics[:] = (q_e, ea0, ea1, e_u, vn[0] * ea0 + vn[1] * ea1, r.residual, converged, r.iterations, sigma,
                      damped, kp10, kp11, kd10, kd11, kp2, kd2)
