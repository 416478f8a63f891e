"""EIC, NEIC and PEIC controllers as Drake ``LeafSystem`` s (docs/conventions.md, docs/controllers.md).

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
and a flag is raised in the diagnostics; the torque is never NaN (docs/controllers.md).

Gains may adapt to a GP's predictive variance (docs/gp.md): ``k̂_p1 = k_p1 + k_n1 Σ_a``,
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
filter) lives in the context's discrete state.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import LeafSystem

from bem_43c1173 import solve_bem
from eic_drake.dynamics import DynamicsModel
from eic_drake.errors import ConfigurationError, PartitionError


@dataclasses.dataclass
class EicGains:
    """Constant gains (diagonal; a scalar is repeated on the diagonal).

    Attributes
    ----------
    kp1, kd1 : float or sequence of float
        Tracking gains (n values or one), ``v_ext = q̈_a^d − k_p1 e_a − k_d1 ė_a``.
    kp2, kd2 : float or sequence of float
        Balance gains (m values or one), ``v_u^int = q̈_u^e − k_p2 e_u − k_d2 ė_u``.
    """

    kp1: float | Sequence[float] = 10.0
    kd1: float | Sequence[float] = 3.0
    kp2: float | Sequence[float] = 1000.0
    kd2: float | Sequence[float] = 100.0

    def arrays(self, n: int, m: int):
        """``(kp1, kd1, kp2, kd2)`` as arrays of length n, n, m, m; checks they are positive.

        Parameters
        ----------
        n, m : int
            Actuated and unactuated coordinates.
        """
        out = []
        for name, size in (("kp1", n), ("kd1", n), ("kp2", m), ("kd2", m)):
            value = np.atleast_1d(np.asarray(getattr(self, name), float))
            if value.size == 1:
                value = np.full(size, value[0])
            if value.size != size:
                raise ConfigurationError(f"gain {name} needs 1 or {size} values, got {value.size}")
            if not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise ConfigurationError(f"gain {name} must be positive and finite, got {value.tolist()}")
            out.append(value)
        return tuple(out)


@dataclasses.dataclass
class VarianceGains:
    """Variance-adaptive gain coefficients ``k_n1 .. k_n4`` (docs/gp.md).

    Attributes
    ----------
    kn1, kn2 : float
        ``k̂_p1 = k_p1 + k_n1 Σ_a``, ``k̂_d1 = k_d1 + k_n2 Σ_a``.
    kn3, kn4 : float
        ``k̂_p2 = k_p2 + k_n3 Σ_u``, ``k̂_d2 = k_d2 + k_n4 Σ_u``.
    """

    kn1: float = 0.0
    kn2: float = 0.0
    kn3: float = 0.0
    kn4: float = 0.0

    def validate(self):
        for name in ("kn1", "kn2", "kn3", "kn4"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigurationError(f"variance gain {name} must be finite and >= 0, got {value}")
        return self


def damped_right_inverse(A: np.ndarray, tolerance: float):
    """Right pseudo-inverse ``Aᵀ (A Aᵀ + λ² I)⁻¹`` of a wide matrix with damping near rank loss.

    ``λ² = tolerance² − σ_min²`` when the smallest singular value ``σ_min < tolerance``,
    else 0. Returns ``(A⁺, σ_min, damped)``.

    Parameters
    ----------
    A : (m, n) ndarray
        A wide matrix (m ≤ n), e.g. ``D_ua``.
    tolerance : float
        Damping starts when ``σ_min`` falls below this.
    """
    AAt = A @ A.T
    if A.shape[0] == 1:
        s2 = float(AAt[0, 0])
        sigma = np.sqrt(s2)
        lam2 = max(tolerance * tolerance - s2, 0.0)
        return A.T / (s2 + lam2), sigma, lam2 > 0
    w = np.linalg.eigvalsh(AAt)
    sigma = float(np.sqrt(max(w[0], 0.0)))
    lam2 = max(tolerance * tolerance - w[0], 0.0)
    return A.T @ np.linalg.inv(AAt + lam2 * np.eye(A.shape[0])), sigma, lam2 > 0


def null_space_basis(A: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``V_n`` (n × (n−m)) of ``ker A`` for a full-row-rank wide ``A``.

    Parameters
    ----------
    A : (m, n) ndarray
        A wide matrix of full row rank.
    """
    m, n = A.shape
    if n == m:
        return np.zeros((n, 0))
    if m == 1 and n == 2:
        a = A[0]
        norm = np.hypot(a[0], a[1])
        return (np.array([[a[1]], [-a[0]]]) / norm) if norm > 0 else np.array([[1.0], [0.0]])
    _, _, Vt = np.linalg.svd(A)
    return Vt[m:].T


class AccelerationChoice:
    """How an EIC-family controller chooses ``q̈_a*`` so that (U) holds (docs/conventions.md)."""

    name = "choice"

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        """``(q̈_a*, σ_min, damped)``: the actuated acceleration that satisfies (U).

        Parameters
        ----------
        Dua : (m, n) ndarray
            ``D_ua`` at the current state.
        Duu : (m, m) ndarray
            ``D_uu``.
        Hu : (m,) ndarray
            ``H_u``.
        v_u : (m,) ndarray
            Balance acceleration ``v_u^int``.
        v_ext : (n,) ndarray
            Tracking acceleration ``v_ext``.
        Vn : (n, n − m) ndarray
            Orthonormal basis of ``ker D_ua`` (used by NEIC).
        tol : float
            Absolute threshold on ``σ_min`` below which the inverse is damped.

        Returns
        -------
        qdd_a : (n,) ndarray
        sigma_min : float
            Smallest singular value of the inverted block.
        damped : bool
            Whether the damped inverse was used.
        """
        raise NotImplementedError


class EicChoice(AccelerationChoice):
    """EIC: minimum-norm solution of (U); no motion in ``ker D_ua`` is commanded (Lemma 1).

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates.
    allow_underactuated : bool
        Accept ``n < m`` (least-squares inverse of the tall ``D_ua``, paper 001 eq. 4), only
        to demonstrate that EIC fails there; otherwise ``n < m`` raises :class:`PartitionError`.
    """

    name = "eic"

    def __init__(self, n: int, m: int, allow_underactuated: bool = False):
        if n < m and not allow_underactuated:
            raise PartitionError(
                f"EIC-family controllers need n >= m (here n = {n}, m = {m}): use CEIC "
                "(eic_drake.controllers.ceic.CeicController)")
        #: n < m opt-in, only to demonstrate EIC's failure (paper 001 eq. 4): least-squares
        #: (left) inverse of the tall D_ua; (U) then holds only in the range of D_ua.
        self.underactuated = n < m

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        if self.underactuated:
            sol, _, rank, sv = np.linalg.lstsq(Dua, -(Hu + Duu @ v_u), rcond=None)
            return sol, float(sv[-1]), bool(rank < Dua.shape[1])
        Dinv, sigma, damped = damped_right_inverse(Dua, tol)
        return -Dinv @ (Hu + Duu @ v_u), sigma, damped


class NeicChoice(EicChoice):
    """NEIC: EIC plus tracking in the null space, ``+ α V_n V_nᵀ v_ext``.

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates (n ≥ m).
    alpha : float
        Weight ``α > 0`` of the null-space tracking term.
    """

    name = "neic"

    def __init__(self, n: int, m: int, alpha: float):
        super().__init__(n, m)
        if not np.isfinite(alpha) or alpha <= 0:
            raise ConfigurationError(f"NEIC needs alpha > 0, got {alpha}")
        self.alpha = float(alpha)

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        qdd, sigma, damped = super().choose(Dua, Duu, Hu, v_u, v_ext, Vn, tol)
        return qdd + self.alpha * (Vn @ (Vn.T @ v_ext)), sigma, damped


class PeicChoice(AccelerationChoice):
    """PEIC: ``q_aa`` tracks, the m joints ``q_au`` solve (U).

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates (n ≥ m).
    actuated_names : sequence of str
        Names of the actuated coordinates (partition order).
    q_au : sequence of str
        The m actuated coordinates that balance.
    """

    name = "peic"

    def __init__(self, n: int, m: int, actuated_names: Sequence[str], q_au: Sequence[str]):
        if n < m:
            raise PartitionError(f"PEIC needs n >= m (here n = {n}, m = {m}): use CEIC")
        q_au = list(q_au)
        for nm in q_au:
            if nm not in actuated_names:
                raise PartitionError(
                    f"q_au joint '{nm}' is not an actuated joint (actuated: {', '.join(actuated_names)})")
        if len(q_au) != m or len(set(q_au)) != m:
            raise PartitionError(f"q_au must name exactly m = {m} distinct actuated joints, got {q_au}")
        self.au = np.array([list(actuated_names).index(nm) for nm in q_au])
        self.aa = np.array([i for i in range(n) if i not in set(self.au.tolist())], dtype=int)

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        Du = Dua[:, self.au]
        qdd = v_ext.copy()
        rhs = Hu + Dua[:, self.aa] @ v_ext[self.aa] + Duu @ v_u
        if Du.shape == (1, 1):
            d = float(Du[0, 0])
            sigma = abs(d)
            lam2 = max(tol * tol - d * d, 0.0)
            qdd[self.au] = -d * rhs / (d * d + lam2)
            return qdd, sigma, lam2 > 0
        Dinv, sigma, damped = damped_right_inverse(Du, tol)
        qdd[self.au] = -Dinv @ rhs
        return qdd, sigma, damped


class EicFamilyController(LeafSystem):
    """Balance-embedded controller of the EIC family, periodic at ``rate`` Hz.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model (its own plant context; never the simulated plant's).
    choice : EicChoice, NeicChoice or PeicChoice
        How ``q̈_a*`` is chosen.
    gains : EicGains
        Constant gains.
    rate : float
        Control rate (Hz).
    variance_gains : VarianceGains, optional
        Declares the ``variance`` input and adapts the gains to it.
    bem_velocity : {"measured", "reference"}
        Actuated velocities in the BEM's centrifugal terms (docs/findings.md: the leg needs
        "reference").
    bem_feedforward : bool
        Feed filtered BEM derivatives ``q̇_u^e, q̈_u^e`` forward (default off, docs/findings.md).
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
        super().__init__()
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        if bem_velocity not in ("measured", "reference"):
            raise ConfigurationError(f"bem_velocity must be 'measured' or 'reference', got '{bem_velocity}'")
        n, m = model.n, model.m
        self.model = model
        self.choice = choice
        self.n, self.m, self.N = n, m, n + m
        self.period = 1.0 / rate
        self.kp1, self.kd1, self.kp2, self.kd2 = gains.arrays(n, m)
        self.variance_gains = None if variance_gains is None else variance_gains.validate()
        self._constant_gains = (self.kp1, self.kd1, self.kp2, self.kd2)
        self._constant_gain_vector = np.concatenate(self._constant_gains)
        self.bem_use_reference = bem_velocity == "reference"
        self.bem_feedforward = bool(bem_feedforward)
        self.bem_filter_time = float(bem_filter_time)
        self.singular_tolerance = float(singular_tolerance)
        self.bem_step_tolerance = float(bem_step_tolerance)
        self._coords = model.coordinates
        self._empty_basis = np.zeros((n, 0))
        self._input_order = self._coords.input_order
        k = max(n - m, 0)
        self.diagnostics_names = (
            [f"q_bem[{nm}]" for nm in model.coordinate_names[n:]]
            + [f"e_a[{nm}]" for nm in model.coordinate_names[:n]]
            + [f"e_u[{nm}]" for nm in model.coordinate_names[n:]]
            + [f"null[{i}]" for i in range(k)]
            + ["bem_residual", "bem_converged", "bem_iterations", "sigma_min_Dua", "Dua_damped"]
            + [f"{g}_hat[{nm}]" for g in ("kp1", "kd1") for nm in model.coordinate_names[:n]]
            + [f"{g}_hat[{nm}]" for g in ("kp2", "kd2") for nm in model.coordinate_names[n:]]
            + ["step_time_us"])
        self._sl = {}
        offset = 0
        for key, size in (("q_bem", m), ("e_a", n), ("e_u", m), ("null", k), ("scalars", 6 + 2 * (n + m))):
            self._sl[key] = slice(offset, offset + size)
            offset += size
        self._num_diag = offset

        N = self.N
        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * N)
        self._ref_port = self.DeclareVectorInputPort("reference", 3 * n)
        self._acc_port = self.DeclareVectorInputPort("estimated_acceleration", N)
        self._var_port = self.DeclareVectorInputPort("variance", N) if self.variance_gains else None

        # Discrete state: u | diagnostics | memory
        self._u_index = self.DeclareDiscreteState(n)
        self._diag_index = self.DeclareDiscreteState(self._num_diag)
        mem = self._memory_layout(n, m)
        self._mem_index = self.DeclareDiscreteState(np.zeros(mem))
        self.DeclareStateOutputPort("u", self._u_index)
        self.DeclareStateOutputPort("diagnostics", self._diag_index)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    # memory: [samples so far, BEM at k-1 (m), BEM at k-2 (m), BEM Jacobian (m*m),
    #          filtered BEM derivatives d1, d2 (m each), null-space basis (n*k)]
    def _memory_layout(self, n, m):
        k = max(n - m, 0)
        sizes = (("init", 1), ("prev", m), ("prev2", m), ("jac", m * m), ("d1", m), ("d2", m), ("Vn", n * k))
        self._mem = {}
        offset = 0
        for key, size in sizes:
            self._mem[key] = slice(offset, offset + size)
            offset += size
        return offset

    def initial_bem_guess(self, context, q_u_guess):
        """Set the BEM warm start (controller coordinates) in a context.

        Parameters
        ----------
        context : Context
            This system's context.
        q_u_guess : (m,) array_like
            Warm start of the first BEM solve.
        """
        mem = context.get_mutable_discrete_state(self._mem_index)
        value = mem.get_value().copy()
        value[self._mem["prev"]] = q_u_guess
        value[self._mem["prev2"]] = q_u_guess
        value[self._mem["init"]] = -1.0  # a guess is set, but no sample taken yet
        mem.SetFromVector(value)

    def _gains(self, context):
        if self._var_port is None:
            return self._constant_gains
        var = self._coords.to_model(self._var_port.Eval(context))
        var = np.where(np.isfinite(var), np.maximum(var, 0.0), 0.0)
        n, g = self.n, self.variance_gains
        return (self.kp1 + g.kn1 * var[:n], self.kd1 + g.kn2 * var[:n],
                self.kp2 + g.kn3 * var[n:], self.kd2 + g.kn4 * var[n:])

    def _update(self, context, discrete_state):
        n, m, N = self.n, self.m, self.N
        c = self._coords
        # Reading the inputs evaluates the upstream blocks (encoders, estimator, reference,
        # GP estimator); the logged step time starts after them: it is the law's own cost.
        x = self._state_port.Eval(context)
        ref = self._ref_port.Eval(context)
        acc = None
        if self.model.uses_acceleration and self._acc_port.HasValue(context):
            acc = c.to_model(self._acc_port.Eval(context))
        kp1, kd1, kp2, kd2 = self._gains(context)
        start = time.perf_counter()
        q = c.to_model(x[:N])
        v = c.to_model(x[N:])
        mem = context.get_discrete_state(self._mem_index).CopyToVector()
        M = self._mem

        q_a, q_u, v_a, v_u = q[:n], q[n:], v[:n], v[n:]
        e_a = q_a - ref[:n]
        v_ext = ref[2 * n:] - kp1 * e_a - kd1 * (v_a - ref[n:2 * n])

        # BEM, warm-started by linear extrapolation of the last two solutions (the current
        # q_u, or the user's guess, on the first sample; then the last solution).
        samples = mem[0]
        prev = mem[M["prev"]]
        if samples <= 0:
            guess, jac0 = (q_u if samples == 0 else prev), None
        elif samples == 1:
            guess, jac0 = prev, mem[M["jac"]]
        else:
            guess, jac0 = 2.0 * prev - mem[M["prev2"]], mem[M["jac"]]
        v_bem = ref[n:2 * n] if self.bem_use_reference else v_a
        bem = solve_bem(self.model, q_a, v_bem, v_ext, guess, jac0, step_tolerance=self.bem_step_tolerance)
        if not bem.converged and samples > 0:
            bem.q_u = prev.copy()  # keep the last good value (reported by the flag)
        q_e = bem.q_u
        jac = bem.jacobian.ravel()
        if math.isfinite(float(jac.sum())):
            mem[M["jac"]] = jac

        # Optional BEM-derivative feed-forward (filtered differences), off by default.
        if self.bem_feedforward and samples > 0:
            T = self.period
            beta = T / (self.bem_filter_time + T)
            d1_old = mem[M["d1"]]
            d1 = d1_old + beta * ((q_e - prev) / T - d1_old)
            d2 = mem[M["d2"]] + beta * ((d1 - d1_old) / T - mem[M["d2"]])
            mem[M["d1"]], mem[M["d2"]] = d1, d2
            e_u = q_u - q_e
            v_u_int = d2 - kp2 * e_u - kd2 * (v_u - d1)
        else:
            e_u = q_u - q_e
            v_u_int = -kp2 * e_u - kd2 * v_u
        mem[M["prev2"]] = prev if samples > 0 else q_e
        mem[M["prev"]] = q_e

        D, H = self.model.dynamics(q, v, acc)
        Dua, Duu = D[n:, :n], D[n:, n:]
        tol = self.singular_tolerance * (abs(float(Duu[0, 0])) if m == 1 else float(np.linalg.norm(Duu)))

        # Null-space basis with a continuous orientation (for diagnostics and NEIC).
        k = max(n - m, 0)
        if k:
            Vn = null_space_basis(Dua)
            signs = np.sign(np.sum(mem[M["Vn"]].reshape(n, k) * Vn, axis=0))
            signs[signs == 0] = 1.0
            Vn = Vn * signs
            mem[M["Vn"]] = Vn.ravel()
        else:
            Vn = self._empty_basis

        qdd_a, sigma, damped = self.choice.choose(Dua, Duu, H[n:], v_u_int, v_ext, Vn, tol)
        u = self.model.input_from_force(D[:n, :n] @ qdd_a + D[:n, n:] @ v_u_int + H[:n], v_a)
        converged = bem.converged
        if not math.isfinite(float(u @ u)):
            # Never emit NaN: hold the last input and say so through the diagnostics.
            u = context.get_discrete_state(self._u_index).CopyToVector()
            converged = False
        mem[0] = 2.0 if samples >= 1 else 1.0

        gains_now = self._constant_gain_vector if self._var_port is None else \
            np.concatenate([kp1, kd1, kp2, kd2])
        diag = np.concatenate([q_e, e_a, e_u, Vn.T @ e_a,
                               (bem.residual, converged, bem.iterations, sigma, damped), gains_now,
                               ((time.perf_counter() - start) * 1e6,)])
        discrete_state.get_mutable_vector(self._u_index).SetFromVector(self._input_order @ u)
        discrete_state.get_mutable_vector(self._diag_index).SetFromVector(diag)
        discrete_state.get_mutable_vector(self._mem_index).SetFromVector(mem)

    def analysis_excluded_states(self) -> dict:
        """Discrete states that are stored outputs or solver memory, not dynamics."""
        keys = ["init", "jac", "prev2", "Vn"] + ([] if self.bem_feedforward else ["prev", "d1", "d2"])
        mem = [i for key in keys for i in range(self._mem[key].start, self._mem[key].stop)]
        return {int(self._diag_index): list(range(self._num_diag)), int(self._mem_index): mem}

    def diagnostic(self, name: str) -> slice | int:
        """Index of a named diagnostic in the ``diagnostics`` output.

        Parameters
        ----------
        name : str
            One of :attr:`diagnostics_names`.
        """
        return self.diagnostics_names.index(name)


def make_eic_family_controller(variant: str, model: DynamicsModel, gains: EicGains, rate: float,
                               alpha: float = 1.0, q_au: Optional[Sequence[str]] = None, **kwargs):
    """Factory: ``variant`` in ``{"eic", "neic", "peic"}``.

    Parameters
    ----------
    variant : {"eic", "neic", "peic"}
        The choice of ``q̈_a*`` (docs/controllers.md).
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
