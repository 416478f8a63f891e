"""EIC, NEIC and PEIC controllers as Drake ``LeafSystem`` s (docs/controllers.md#the-eic-family).

Every controller of the family computes, at each control sample,

1. ``v_ext = q̈_a^d − k̂_p1 e_a − k̂_d1 ė_a``                       (tracking),
2. the BEM ``q_u^e`` from ``Γ0(q_u) = D_ua v_ext + H_u(q̇_u = 0) = 0`` (:mod:`eic_drake.bem`),
3. ``v_u^int = q̈_u^e − k̂_p2 e_u − k̂_d2 ė_u``                         (balance),
4. a choice of ``q̈_a*`` satisfying the unactuated rows (U) ``D_ua q̈_a* + D_uu v_u^int + H_u = 0``,
5. ``τ_a = D_aa q̈_a* + D_au v_u^int + H_a`` and ``u`` from the model's input map.

Only step 4 differs (:class:`EicChoice`, :class:`NeicChoice`, :class:`PeicChoice`):

- EIC: ``q̈_a* = −D_ua⁺ (H_u + D_uu v_u^int)``, ``D_ua⁺ = D_uaᵀ (D_ua D_uaᵀ)⁻¹`` (right inverse);
- NEIC: EIC ``+ α V_n V_nᵀ v_ext`` with ``V_n`` an orthonormal basis of ``ker D_ua``;
- PEIC: ``q̈_aa* = v_ext,aa``, ``q̈_au* = −(D_ua^u)⁻¹ (H_u + D_ua^a v_ext,aa + D_uu v_u^int)``.

Near a rank loss of ``D_ua`` (or ``D_ua^u``) the inverse is damped (damped least squares)
and a flag is raised in the diagnostics; the torque is never NaN (docs/controllers.md#the-damped-inverse).

Gains may adapt to a GP's predictive variance (docs/controllers.md#variance-adaptive-gains): ``k̂_p1 = k_p1 + k_n1 Σ_a``,
``k̂_d1 = k_d1 + k_n2 Σ_a``, ``k̂_p2 = k_p2 + k_n3 Σ_u``, ``k̂_d2 = k_d2 + k_n4 Σ_u``, with
``Σ`` read from the optional ``variance`` input port.

Ports
-----
inputs
    ``estimated_state`` — ``[q; q̇]`` plant order (rad, rad/s; m, m/s), 2N.
    ``reference`` — ``[q_a^d; q̇_a^d; q̈_a^d]``, 3n, actuated coordinates in partition order.
    ``estimated_acceleration`` — ``q̈`` plant order, N (used by learned models).
    ``variance`` — GP variance per plant coordinate, N (only with ``variance_gains``).
outputs
    ``u`` — input in the model's units (N m, N or V), n, held between samples.
    ``diagnostics`` — see :attr:`EicFamilyController.diagnostics_names`.

All memory (BEM warm start and Jacobian, null-space basis orientation, BEM-derivative
filter) lives in the context's discrete state; the plant context the law evaluates is a
cache entry of the controller's context (:class:`~eic_drake.controllers.base.ControllerBase`).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from pydrake.multibody.tree import MultibodyForces

from ..bem import Gamma
from ..dynamics import DynamicsModel, MultibodyDynamics
from ..errors import ConfigurationError, PartitionError
from ..numerics import broyden_solve, damped_right_inverse
from .base import ControllerBase, DiagnosticsLayout
from .eic_scalar import ScalarPlan
from .eic_scalar_gp import GpScalarPlan, gp_float_path_reason, gp_scalar_step
from .choices import (AccelerationChoice, EicChoice, EicGains, NeicChoice, PeicChoice, VarianceGains,
                      null_space_basis)

__all__ = ["EicGains", "VarianceGains", "damped_right_inverse", "null_space_basis", "AccelerationChoice",
           "EicChoice", "NeicChoice", "PeicChoice", "EicFamilyController", "make_eic_family_controller"]


class EicFamilyController(ControllerBase):
    """Balance-embedded controller of the EIC family, periodic at ``rate`` Hz (docs/controllers.md#the-eic-family).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model (never the simulated plant; a ``MultibodyPlant`` model is
        evaluated in the controller's own plant context, a cache entry).
    choice : EicChoice, NeicChoice or PeicChoice
        How ``q̈_a*`` is chosen.
    gains : EicGains
        Constant gains.
    rate : float
        Control rate (Hz).
    variance_gains : VarianceGains, optional
        Declares the ``variance`` input and adapts the gains to it.
    bem_velocity : {"measured", "reference"}
        Actuated velocities in the BEM's centrifugal terms (the 3-link robot needs
        "reference", docs/controllers.md#the-bem).
    bem_feedforward : bool
        Feed filtered BEM derivatives ``q̇_u^e, q̈_u^e`` forward (default off).
    bem_filter_time : float
        Time constant (s) of the BEM-derivative filter.
    singular_tolerance : float
        Relative threshold (× ‖D_uu‖) on ``σ_min(D_ua)`` below which the inverse is damped.
    bem_step_tolerance : float
        The BEM iteration stops when its step is below this (rad).
    """

    def __init__(self, model: DynamicsModel, choice, gains: EicGains, rate: float,
                 variance_gains: Optional[VarianceGains] = None, bem_velocity: str = "measured",
                 bem_feedforward: bool = False, bem_filter_time: float = 0.02,
                 singular_tolerance: float = 0.02, bem_step_tolerance: float = 1e-4):
        if bem_velocity not in ("measured", "reference"):
            raise ConfigurationError(f"bem_velocity must be 'measured' or 'reference', got '{bem_velocity}'")
        n, m = model.n, model.m
        k = max(n - m, 0)
        act, una = model.coordinate_names[:n], model.coordinate_names[n:]
        layout = DiagnosticsLayout(
            [("q_bem", una), ("e_a", act), ("e_u", una), ("null", [str(i) for i in range(k)]),
             ("bem_residual", None), ("bem_converged", None), ("bem_iterations", None), ("sigma_min_Dua", None),
             ("Dua_damped", None), ("kp1_hat", act), ("kd1_hat", act), ("kp2_hat", una), ("kd2_hat", una)])
        self._mem = {}
        offset = 0
        for key, size in (("init", 1), ("prev", m), ("prev2", m), ("jac", m * m), ("d1", m), ("d2", m),
                          ("Vn", n * k)):
            self._mem[key] = slice(offset, offset + size)
            offset += size
        super().__init__(model, rate, layout, memory_size=offset, acceleration_input=True,
                         variance_input=variance_gains is not None)
        self.choice = choice
        self.kp1, self.kd1, self.kp2, self.kd2 = gains.arrays(n, m)
        self.variance_gains = None if variance_gains is None else variance_gains.validate()
        self._constant_gain_vector = np.concatenate((self.kp1, self.kd1, self.kp2, self.kd2))
        self.bem_use_reference = bem_velocity == "reference"
        self.bem_feedforward = bool(bem_feedforward)
        self.bem_filter_time = float(bem_filter_time)
        self.singular_tolerance = float(singular_tolerance)
        self.bem_step_tolerance = float(bem_step_tolerance)
        self._coords = model.coordinates
        self._empty_basis = np.zeros((n, 0))
        self._input_order = self._coords.input_order
        self._identity_input = bool(np.array_equal(self._input_order, np.eye(n)))
        self._fast = isinstance(model, MultibodyDynamics) and model.plain
        self._sl = {key: layout.slice(key) for key in layout.fields}
        g = layout.slice("bem_residual").start
        self._scalars = slice(g, g + 5)
        self._gain_slice = slice(layout.slice("kp1_hat").start, layout.slice("kd2_hat").stop)
        # Float path for one actuated and one unactuated coordinate (the Furuta pendulum).
        # Float path for one unactuated coordinate (Furuta, 3-link robot; n ≤ 2 for NEIC's basis).
        self._scalar_path = self._fast and m == 1 and not self.choice_is_underactuated() and n <= 2
        if self._scalar_path:
            N = self.N
            self._forces = MultibodyForces(model.plant)
            T = self._coords.T
            self._identity = bool(np.array_equal(T, np.eye(N)))
            self._T2 = np.kron(np.eye(2), T)
            Ti = self._coords.T_inv
            self._Ti_a = Ti[:, :n].copy()        # q_p0 = T⁻¹[:, :n] q_a
            self._Tu0 = Ti[:, n].copy()
            self._Tu0_list = self._Tu0.tolist()
            self._damping_np = np.asarray(model.damping, float)
            self._damping = self._damping_np.tolist()
            self._act = (model.actuator.gain.tolist(), model.actuator.velocity_coefficient.tolist())
            self._gain_lists = tuple(g.tolist() for g in (self.kp1, self.kd1, self.kp2, self.kd2))
            self._input_perm = [int(i) for i in np.argmax(self._input_order, axis=1)]
            self._plan = ScalarPlan(self)
        # Float path of the GP law (n = m = 1 on a structured-GP model, variance-adaptive gains;
        # docs/gp-speed.md#float-gp-law). ``gp_float_path`` is ``None`` when taken, else why not.
        self.gp_float_path = gp_float_path_reason(self)
        self._gp_plan = GpScalarPlan(self) if self.gp_float_path is None else None

    def choice_is_underactuated(self) -> bool:
        """Whether the choice is EIC's least-squares demonstration mode for n < m."""
        return bool(self.choice.underactuated)

    def dynamic_memory(self) -> list:
        """With the BEM feed-forward on, the BEM history and its filter are dynamics."""
        if not self.bem_feedforward:
            return []
        return [i for key in ("prev", "d1", "d2") for i in range(self._mem[key].start, self._mem[key].stop)]

    def use_exact_bem(self):
        """Solve the BEM to 1e-11 rad (analysis)."""
        self.bem_step_tolerance = 1e-11

    def initial_bem_guess(self, context, q_u_guess):
        """Set the BEM warm start (controller coordinates) in a context.

        Parameters
        ----------
        context : Context
            This system's context.
        q_u_guess : (m,) array_like
            Warm start of the first BEM solve.
        """
        value = self.memory(context)
        value[self._mem["prev"]] = q_u_guess
        value[self._mem["prev2"]] = q_u_guess
        value[self._mem["init"]] = -1.0  # a guess is set, but no sample taken yet
        self.set_memory(context, value)

    def _gains(self, var):
        if var is None:
            return self.kp1, self.kd1, self.kp2, self.kd2
        var = self._coords.to_model(var)
        var = np.where(np.isfinite(var), np.maximum(var, 0.0), 0.0)
        n, g = self.n, self.variance_gains
        return (self.kp1 + g.kn1 * var[:n], self.kd1 + g.kn2 * var[:n],
                self.kp2 + g.kn3 * var[n:], self.kd2 + g.kn4 * var[n:])

    def _dynamics(self, context, x, q, v, acc):
        """``(D, H)`` at the measured state (controller coordinates)."""
        if not self._fast:
            return self.model.dynamics(q, v, None if acc is None else self._coords.to_model(acc))
        plant, pc, N = self.model.plant, self.plant_context(context), self.N
        plant.SetPositionsAndVelocities(pc, x)
        D = plant.CalcMassMatrix(pc)
        H = plant.CalcBiasTerm(pc) - plant.CalcGravityGeneralizedForces(pc) + self.model.damping * x[N:]
        return self._coords.transform(D, H)

    def _gamma(self, context):
        return Gamma(self.model, self.plant_context(context) if self._fast else None)

    def step(self, context, x, ref, acc, var, u, diagnostics, memory):
        """``u = input(D_aa q̈_a* + D_au v_u^int + H_a)`` (docs/controllers.md#the-eic-family).

        Parameters
        ----------
        context : Context
            This system's context.
        x, ref, acc, var : ndarray or None
            The inputs (:meth:`ControllerBase.step`).
        u, diagnostics, memory : ndarray
            Written in place.
        """
        if self._scalar_path and var is None:
            return self._step_scalar(context, x, ref, u, diagnostics, memory)
        if self._gp_plan is not None and var is not None:
            return gp_scalar_step(self, self._gp_plan, context, x, ref, var, u, diagnostics, memory)
        return self.array_step(context, x, ref, acc, var, u, diagnostics, memory)

    def array_step(self, context, x, ref, acc, var, u, diagnostics, memory):
        """The array form of :meth:`step` (any model and size; the reference of the float paths).

        Parameters
        ----------
        context : Context
            This system's context.
        x, ref, acc, var : ndarray or None
            The inputs (:meth:`ControllerBase.step`).
        u, diagnostics, memory : ndarray
            Written in place.
        """
        n, m, N = self.n, self.m, self.N
        c = self._coords
        M = self._mem
        q = c.to_model(x[:N])
        v = c.to_model(x[N:])
        kp1, kd1, kp2, kd2 = self._gains(var)
        q_a, q_u, v_a, v_u = q[:n], q[n:], v[:n], v[n:]
        ref_q, ref_v = ref[:n], ref[n:2 * n]
        e_a = q_a - ref_q
        v_ext = ref[2 * n:] - kp1 * e_a - kd1 * (v_a - ref_v)

        # BEM, warm-started by linear extrapolation of the last two solutions (the current
        # q_u, or the user's guess, on the first sample; then the last solution).
        samples = memory[0]
        v_bem = ref_v if self.bem_use_reference else v_a
        gamma = self._gamma(context).bind(q_a, v_bem, v_ext)
        tol = self.bem_step_tolerance
        if m == 1:
            prev = float(memory[1])
            if samples <= 0:
                guess, jac0 = (float(q_u[0]) if samples == 0 else prev), None
            elif samples == 1:
                guess, jac0 = prev, float(memory[3])
            else:
                guess, jac0 = 2.0 * prev - float(memory[2]), float(memory[3])
            r = broyden_solve(gamma.scalar, guess, jac0, step_tolerance=tol)
            converged, q_e0 = r.converged, (r.x if r.converged else (prev if samples > 0 else guess))
            if math.isfinite(r.jacobian):
                memory[3] = r.jacobian
            memory[2] = prev if samples > 0 else q_e0
            memory[1] = q_e0
            q_e = np.array([q_e0])
            prev_arr = np.array([prev])
        else:
            prev_arr = memory[M["prev"]].copy()
            if samples <= 0:
                guess, jac0 = (q_u if samples == 0 else prev_arr), None
            elif samples == 1:
                guess, jac0 = prev_arr, memory[M["jac"]]
            else:
                guess, jac0 = 2.0 * prev_arr - memory[M["prev2"]], memory[M["jac"]]
            r = broyden_solve(gamma, np.array(guess, float), jac0, step_tolerance=tol)
            converged = r.converged
            q_e = r.x if (r.converged or samples <= 0) else prev_arr
            jac = r.jacobian.ravel()
            if math.isfinite(float(jac.sum())):
                memory[M["jac"]] = jac
            memory[M["prev2"]] = prev_arr if samples > 0 else q_e
            memory[M["prev"]] = q_e

        # Optional BEM-derivative feed-forward (filtered differences), off by default.
        e_u = q_u - q_e
        if self.bem_feedforward and samples > 0:
            T = self.period
            beta = T / (self.bem_filter_time + T)
            d1_old = memory[M["d1"]].copy()
            d1 = d1_old + beta * ((q_e - prev_arr) / T - d1_old)
            d2 = memory[M["d2"]] + beta * ((d1 - d1_old) / T - memory[M["d2"]])
            memory[M["d1"]], memory[M["d2"]] = d1, d2
            v_u_int = d2 - kp2 * e_u - kd2 * (v_u - d1)
        else:
            v_u_int = -kp2 * e_u - kd2 * v_u

        D, H = self._dynamics(context, x, q, v, acc)
        Dua, Duu = D[n:, :n], D[n:, n:]
        stol = self.singular_tolerance * (abs(float(Duu[0, 0])) if m == 1 else float(np.linalg.norm(Duu)))

        # Null-space basis with a continuous orientation (for diagnostics and NEIC).
        k = n - m
        if k > 0:
            Vn = null_space_basis(Dua)
            signs = np.sign(np.sum(memory[M["Vn"]].reshape(n, k) * Vn, axis=0))
            signs[signs == 0] = 1.0
            Vn = Vn * signs
            memory[M["Vn"]] = Vn.ravel()
        else:
            Vn = self._empty_basis

        qdd_a, sigma, damped = self.choice.choose(Dua, Duu, H[n:], v_u_int, v_ext, Vn, stol)
        tau = D[:n, :n] @ qdd_a + D[:n, n:] @ v_u_int + H[:n]
        u_new = self.model.input_from_force(tau, v_a)
        if math.isfinite(float(u_new @ u_new)):
            u[:] = u_new if self._identity_input else self._input_order @ u_new
        else:
            converged = False  # never emit NaN: hold the last input and say so
        memory[0] = 2.0 if samples >= 1 else 1.0

        sl = self._sl
        diagnostics[sl["q_bem"]] = q_e
        diagnostics[sl["e_a"]] = e_a
        diagnostics[sl["e_u"]] = e_u
        if k > 0:
            diagnostics[sl["null"]] = Vn.T @ e_a
        diagnostics[self._scalars] = (r.residual, converged, r.iterations, sigma, damped)
        diagnostics[self._gain_slice] = self._constant_gain_vector if var is None else \
            np.concatenate((kp1, kd1, kp2, kd2))

    def _step_scalar(self, context, x, ref, u, diagnostics, memory):
        """:meth:`step` for m = 1 in floats: ``plan.step`` (docs/controllers.md#lean-control-laws).

        :func:`~.eic_scalar.scalar_step`, or the unrolled :func:`~.eic_scalar.scalar_step_one` (the Furuta
        shape) or :func:`~.eic_scalar.scalar_step_two` (the 3-link shape).

        Parameters
        ----------
        context : Context
            This system's context.
        x, ref : ndarray
            ``estimated_state`` and ``reference``.
        u, diagnostics, memory : ndarray
            Written in place.
        """
        self._plan.step(self, self._plan, context, x, ref, u, diagnostics, memory)

    def autodiff_law(self, admodel, t, x, ref, acc, memory):
        """The law of :meth:`step` on ``AutoDiffXd`` (docs/bounds.md#drake-linearize); ``u`` in plant actuation order.

        The BEM is differentiated at its root by the implicit function theorem
        (:func:`~eic_drake.controllers.autodiff.bem_autodiff`); the inverse of the choice is the
        undamped one (a damped point raises: the linearisation needs ``σ_min(D_ua)`` above the
        tolerance). The BEM feed-forward and variance gains are not covered.

        Parameters
        ----------
        admodel : AutoDiffModel
            The model on ``AutoDiffXd``.
        t : float
            Time of the update.
        x, ref : ndarray of AutoDiffXd
            ``estimated_state`` and ``reference``.
        acc : ndarray of AutoDiffXd or None
            ``estimated_acceleration`` (unused by a plain model).
        memory : list of ndarray
            Float values of the discrete groups before the update.
        """
        from pydrake.math import inv

        from .autodiff import bem_autodiff, values
        if self.bem_feedforward:
            raise ConfigurationError("the Drake linearisation does not cover the BEM feed-forward")
        n, m, N = self.n, self.m, self.N
        T = admodel.T
        q, v = T @ x[:N], T @ x[N:]
        q_a, q_u, v_a, v_u = q[:n], q[n:], v[:n], v[n:]
        e_a = q_a - ref[:n]
        v_ext = ref[2 * n:] - self.kp1 * e_a - self.kd1 * (v_a - ref[n:2 * n])
        v_bem = ref[n:2 * n] if self.bem_use_reference else v_a
        mem = memory[int(self._mem_index)]
        guess = mem[self._mem["prev"]] if mem[0] > 0 else values(q_u)
        q_e = bem_autodiff(admodel, q_a, v_bem, v_ext, guess)
        v_u_int = -self.kp2 * (q_u - q_e) - self.kd2 * v_u
        D, H = admodel.dynamics(x)
        Dua, Duu, Hu = D[n:, :n], D[n:, n:], H[n:]
        stol = self.singular_tolerance * (abs(values(Duu)[0, 0]) if m == 1 else float(np.linalg.norm(values(Duu))))
        choice = self.choice
        if isinstance(choice, PeicChoice):
            Du = Dua[:, choice.au]
            inverted = Du
            qdd = v_ext.copy()
            rhs = Hu + Dua[:, choice.aa] @ v_ext[choice.aa] + Duu @ v_u_int
            qdd[choice.au] = -(inv(Du) @ rhs)
        elif choice.underactuated:
            raise ConfigurationError("the Drake linearisation does not cover EIC's underactuated demonstration mode")
        else:
            inverted = Dua
            qdd = -(Dua.T @ inv(Dua @ Dua.T) @ (Hu + Duu @ v_u_int))
            if isinstance(choice, NeicChoice) and n > m:
                if not (n == 2 and m == 1):
                    raise ConfigurationError("the Drake linearisation covers NEIC's null space for n = 2, m = 1")
                d = Dua[0]
                norm = (d[0] * d[0] + d[1] * d[1]) ** 0.5
                vn = np.array([d[1] / norm, -d[0] / norm], dtype=object)
                old = mem[self._mem["Vn"]]
                if float(old[0]) * values(vn)[0] + float(old[1]) * values(vn)[1] < 0:
                    vn = -vn
                qdd = qdd + choice.alpha * vn * (vn @ v_ext)
        sigma = float(np.linalg.svd(values(inverted), compute_uv=False)[-1])
        if not sigma > stol:
            raise ConfigurationError(f"the linearisation point is in the damped region (sigma_min = {sigma:.3g})")
        tau = D[:n, :n] @ qdd + D[:n, n:] @ v_u_int + H[:n]
        u = (tau + self.model.actuator.velocity_coefficient * v_a) / self.model.actuator.gain
        return self._input_order @ u


def make_eic_family_controller(variant: str, model: DynamicsModel, gains: EicGains, rate: float,
                               alpha: float = 1.0, q_au: Optional[Sequence[str]] = None, **kwargs):
    """Factory: ``variant`` in ``{"eic", "neic", "peic"}``.

    Parameters
    ----------
    variant : {"eic", "neic", "peic"}
        The choice of ``q̈_a*`` (docs/controllers.md#the-eic-family).
    model : DynamicsModel
        The controller's model.
    gains : EicGains
        Constant gains.
    rate : float
        Control rate (Hz).
    alpha : float
        NEIC's null-space weight.
    q_au : sequence of str or str, optional
        PEIC's balancing joints (required for ``peic``).
    **kwargs
        Passed to :class:`EicFamilyController` (``variance_gains``, ``bem_velocity``, ...).

    Returns
    -------
    EicFamilyController
    """
    n, m = model.n, model.m
    if variant == "eic":
        choice = EicChoice(n, m)
    elif variant == "neic":
        choice = NeicChoice(n, m, alpha)
    elif variant == "peic":
        if q_au is None:
            raise ConfigurationError("PEIC needs q_au (the actuated joints that balance)")
        q_au = [q_au] if isinstance(q_au, str) else list(q_au)
        known = list(model.coordinate_names) + [j for j in model.partition.joint_names
                                                if j not in model.coordinate_names]
        for nm in q_au:
            if nm not in known:
                raise PartitionError(f"q_au: unknown joint '{nm}' (joints: {', '.join(known)})")
        choice = PeicChoice(n, m, model.coordinate_names[:n], q_au)
    else:
        raise ConfigurationError(f"unknown EIC-family variant '{variant}': use eic, neic or peic")
    return EicFamilyController(model, choice, gains, rate, **kwargs)
