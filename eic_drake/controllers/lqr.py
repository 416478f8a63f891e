"""LQR tracking baseline: a discrete LQR on the linearised upright plant (docs/baselines.md#lqr).

Design (:func:`design_lqr`): Drake's ``Linearize`` of the controller model's
``MultibodyPlant`` at the upright ``x* = 0`` with the input ``u*`` that holds it (gravity of
the actuated links), composed with the model's input map ``τ_a = g ⊙ u − c ⊙ q̇_a`` (a DC
motor's, or the identity) in controller coordinates, a zero-order hold at the control
period, and Drake's ``DiscreteTimeLinearQuadraticRegulator`` for ``K``.

Law (:class:`LqrController`), two feed-forwards:

- ``regulator`` (default): output regulation (Francis 1977). For the reference's
  frequencies, the exosystem ``w_{k+1} = S w_k``, ``q_a^d = Q_r w`` and the solution
  ``(Π, Γ)`` of ``Π S = A_d Π + B_d Γ``, ``C Π = Q_r`` (:func:`regulator_feedforward`),
  ``u = u* + Γ w(t_k) − K (x − Π w(t_k))``: exact tracking on the linear plant unless a
  reference frequency is a transmission zero (then a :class:`ConfigurationError` says so);
- ``steady_state``: every upright state with ``q_u = 0`` and any actuated position is an
  equilibrium of the robots here (free yaw, free cart), so ``x_ref = [q_a^d; 0; q̇_a^d; 0]``
  and ``u = u* − K (x − x_ref)``.

For comparison with the EIC family the diagnostics also report the BEM the EIC law would
track under the same actuated error (``v_ext = q̈_a^d − k_p1 e_a − k_d1 ė_a``), so
``metrics.json`` gives ``|q_u − q_u^e|`` for LQR runs too; it does not enter the control.
"""

from __future__ import annotations

import math
import time
from typing import Optional, Sequence

import numpy as np
import scipy.signal
from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator
from pydrake.systems.framework import LeafSystem

from ..bem import solve_bem
from ..dynamics import DynamicsModel
from ..errors import ConfigurationError
from .autodiff import ControllerTwin, autodiff_converter
from .base import ControllerContract, DiagnosticsLayout, StepProfiler


def equilibrium_input(model: DynamicsModel) -> np.ndarray:
    """Input ``u*`` holding the upright ``q = 0, q̇ = 0`` (its actuated gravity load).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.

    Raises
    ------
    ModelError
        If the unactuated rows are not balanced at ``q = 0`` (not an equilibrium).
    """
    from ..errors import ModelError

    N = model.n + model.m
    _, H = model.dynamics(np.zeros(N), np.zeros(N))
    if np.max(np.abs(H[model.n:]), initial=0.0) > 1e-9 * max(1.0, np.abs(H).max()):
        raise ModelError(f"q = 0 is not an equilibrium of the unactuated rows (H_u = {H[model.n:].tolist()})")
    return model.input_from_force(H[:model.n], np.zeros(model.n))


def linearize_model(model: DynamicsModel):
    """Continuous ``(A, B, u*)`` at the upright by Drake's ``Linearize`` of the model's plant.

    ``Linearize`` of the model's ``MultibodyPlant`` (actuation input, plant order) at
    ``x = 0`` with the torque ``τ* = H_a(0, 0)``, composed with the input map
    ``τ_a = g ⊙ u − c ⊙ q̇_a`` (``A ← A − B_τ diag(c) S_v``, ``B = B_τ diag(g)``) and the
    constant coordinate change ``x = diag(T, T) x_p`` of the controller's coordinates.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model; a :class:`~eic_drake.dynamics.MultibodyDynamics`.

    Raises
    ------
    ConfigurationError
        If the model has no ``MultibodyPlant`` (Drake's ``Linearize`` needs one).
    """
    from pydrake.systems.primitives import Linearize

    plant = getattr(model, "plant", None)
    if plant is None:
        raise ConfigurationError(f"LQR design needs a MultibodyPlant model (Drake's Linearize), got {model.name}")
    n, N = model.n, model.n + model.m
    c = model.coordinates
    u0 = equilibrium_input(model)
    tau_a = model.force_from_input(u0, np.zeros(n))  # controller order
    ctx = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(ctx, c.input_order @ tau_a)
    lin = Linearize(plant, ctx, input_port_index=plant.get_actuation_input_port().get_index(),
                    output_port_index=plant.get_state_output_port().get_index())
    A_p, B_p = np.asarray(lin.A()), np.asarray(lin.B())
    # Model damping beyond the URDF's (MultibodyDynamics.extra_damping) is not in the plant.
    from ..robots import joint_damping

    extra = np.asarray(getattr(model, "damping", np.zeros(N)), float) - joint_damping(plant)
    if np.any(np.abs(extra) > 0):
        M = plant.CalcMassMatrix(ctx)
        A_p[N:, N:] -= np.linalg.solve(M, np.diag(extra))
    Tb = np.kron(np.eye(2), c.T)
    A = Tb @ A_p @ np.linalg.inv(Tb)
    B_tau = Tb @ B_p @ c.input_order  # columns in controller input order
    act = model.actuator
    S_v = np.zeros((n, 2 * N))
    S_v[:, N:N + n] = np.eye(n)
    A = A - B_tau @ np.diag(act.velocity_coefficient) @ S_v
    B = B_tau @ np.diag(act.gain)
    return A, B, u0


def discretize(A, B, period: float):
    """Zero-order-hold discretisation ``(A_d, B_d)`` (``scipy.signal.cont2discrete``).

    Parameters
    ----------
    A : (k, k) ndarray
        Continuous state matrix.
    B : (k, p) ndarray
        Continuous input matrix.
    period : float
        Sampling period (s).
    """
    nx, nu = B.shape
    Ad, Bd, _, _, _ = scipy.signal.cont2discrete((A, B, np.eye(nx), np.zeros((nx, nu))), period, method="zoh")
    return Ad, Bd


def design_lqr(model: DynamicsModel, period: float, Q_diag: Sequence[float], R_diag: Sequence[float]):
    """Discrete LQR gain ``K`` (n × 2N) and ``u*`` for a model at a control period.

    Drake's ``Linearize`` (:func:`linearize_model`), a zero-order hold (:func:`discretize`)
    and Drake's ``DiscreteTimeLinearQuadraticRegulator``.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model (controller coordinates).
    period : float
        Control period (s).
    Q_diag : sequence of float
        State weights, ``2N`` values for ``[q; q̇]`` (controller coordinates).
    R_diag : sequence of float
        Input weights, ``n`` values (controller input units).

    Returns
    -------
    K : ndarray
    u_star : ndarray
    Ad, Bd : ndarray
        The discretised linearisation.
    """
    N = model.n + model.m
    Q = np.diag(np.asarray(Q_diag, float))
    R = np.diag(np.asarray(R_diag, float))
    if Q.shape != (2 * N, 2 * N) or np.any(np.diag(Q) < 0) or not np.all(np.isfinite(Q)):
        raise ConfigurationError(f"LQR state weights need {2 * N} non-negative values, got {list(Q_diag)}")
    if R.shape != (model.n, model.n) or np.any(np.diag(R) <= 0) or not np.all(np.isfinite(R)):
        raise ConfigurationError(f"LQR input weights need {model.n} positive values, got {list(R_diag)}")
    if not (period > 0):
        raise ConfigurationError(f"control period must be positive, got {period}")
    A, B, u0 = linearize_model(model)
    Ad, Bd = discretize(A, B, period)
    K, _ = DiscreteTimeLinearQuadraticRegulator(Ad, Bd, Q, R)
    return K, u0, Ad, Bd


# ----------------------------------------------------------------------------- output regulation

def reference_exosystem(terms, period: float):
    """Exosystem ``w_{k+1} = S w_k``, ``q_a^d = Q_r w`` of sum-of-sinusoid references.

    ``w = [sin ω_1 t, cos ω_1 t, sin ω_2 t, ...]`` over the distinct frequencies of all
    coordinates; ``S`` rotates each pair by ``ω T``.

    Parameters
    ----------
    terms : list of list
        Per actuated coordinate, its ``[A, ω]`` or ``[A, ω, φ]`` terms.
    period : float
        Control period (s).

    Returns
    -------
    S : (2f, 2f) ndarray
    Q_r : (n, 2f) ndarray
    omegas : (f,) ndarray
    """
    rows = [[(float(t[0]), float(t[1]), float(t[2]) if len(t) > 2 else 0.0) for t in coord] for coord in terms]
    omegas = sorted({w for coord in rows for _, w, _ in coord})
    f = len(omegas)
    S = np.zeros((2 * f, 2 * f))
    Q_r = np.zeros((len(rows), 2 * f))
    for i, w in enumerate(omegas):
        c, s = np.cos(w * period), np.sin(w * period)
        S[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[c, s], [-s, c]]
    for j, coord in enumerate(rows):
        for a, w, phi in coord:
            i = omegas.index(w)
            Q_r[j, 2 * i] += a * np.cos(phi)
            Q_r[j, 2 * i + 1] += a * np.sin(phi)
    return S, Q_r, np.array(omegas)


def regulator_feedforward(Ad, Bd, C, S, Q_r, omegas, period: float, tol: float = 1e-9):
    """Solve the discrete regulator (Francis) equations ``Π S = A_d Π + B_d Γ``, ``C Π = Q_r``.

    With ``u = u* + Γ w − K (x − Π w)`` the output ``C x`` of the linear plant tracks
    ``Q_r w`` exactly once the transient of ``A_d − B_d K`` has died out.

    Parameters
    ----------
    Ad, Bd : ndarray
        Discrete plant.
    C : (p, k) ndarray
        Regulated output (the actuated positions), ``p`` = inputs.
    S, Q_r, omegas : ndarray
        The exosystem (:func:`reference_exosystem`).
    period : float
        Control period (s).
    tol : float
        Relative smallest singular value of the Rosenbrock matrix below which a
        frequency counts as a transmission zero.

    Returns
    -------
    Pi : (k, 2f) ndarray
    Gamma : (p, 2f) ndarray

    Raises
    ------
    ConfigurationError
        If a reference frequency is a transmission zero of ``(A_d, B_d, C)`` (the
        equations have no solution), naming it.
    """
    nx, nu = Bd.shape
    p = C.shape[0]
    if p != nu:
        raise ConfigurationError(f"output regulation needs as many outputs as inputs, got {p} and {nu}")
    for w in omegas:
        z = np.exp(1j * w * period)
        R = np.block([[Ad - z * np.eye(nx), Bd], [C, np.zeros((p, nu))]])
        sv = np.linalg.svd(R, compute_uv=False)
        if sv[-1] <= tol * sv[0]:
            raise ConfigurationError(
                f"reference frequency {w:g} rad/s is a transmission zero of the linearised plant: "
                "output regulation cannot track it")
    nw = S.shape[0]
    # Unknowns vec(Π) (nx nw), vec(Γ) (nu nw), column-major.
    I_w = np.eye(nw)
    top = np.hstack([np.kron(S.T, np.eye(nx)) - np.kron(I_w, Ad), -np.kron(I_w, Bd)])
    bottom = np.hstack([np.kron(I_w, C), np.zeros((p * nw, nu * nw))])
    rhs = np.concatenate([np.zeros(nx * nw), Q_r.reshape(-1, order="F")])
    sol = np.linalg.solve(np.vstack([top, bottom]), rhs)
    Pi = sol[:nx * nw].reshape((nx, nw), order="F")
    Gamma = sol[nx * nw:].reshape((nu, nw), order="F")
    return Pi, Gamma


def exosystem_state(omegas, t: float) -> np.ndarray:
    """``w(t) = [sin ω_1 t, cos ω_1 t, ...]``.

    Parameters
    ----------
    omegas : (f,) array_like
        Frequencies (rad/s).
    t : float
        Time (s).
    """
    w = np.asarray(omegas, float) * t
    return np.column_stack([np.sin(w), np.cos(w)]).ravel()


class LqrController(ControllerContract, LeafSystem):
    """Discrete LQR tracking controller, periodic at ``rate`` Hz (ports as the EIC family).

    Parameters
    ----------
    model : DynamicsModel
        Model used for the design (and for the comparison BEM in the diagnostics).
    rate : float
        Control rate (Hz).
    Q_diag, R_diag : sequence of float
        LQR weights (see :func:`design_lqr`).
    bem_gains : (kp1, kd1), optional
        Tracking gains of the comparison BEM in the diagnostics (default (10, 3)).
    reference_terms : list, optional
        The reference's sinusoid terms per actuated coordinate (needed by the
        ``regulator`` feed-forward; without them the law falls back to ``steady_state``).
    feedforward : str
        ``regulator`` (default) or ``steady_state`` (module docstring).
    """

    def __init__(self, model: DynamicsModel, rate: float, Q_diag, R_diag,
                 bem_gains: Optional[tuple] = None, reference_terms=None, feedforward: str = "regulator"):
        LeafSystem.__init__(self, autodiff_converter(ControllerTwin))  # ToAutoDiffXd: docs/bounds.md#drake-linearize
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        self.model = model
        self.period = 1.0 / rate
        self.profiler = StepProfiler()
        self.K, self.u_star, self.Ad, self.Bd = design_lqr(model, self.period, Q_diag, R_diag)
        n, m = model.n, model.m
        self.n, self.m, self.N = n, m, n + m
        self.bem_gains = (10.0, 3.0) if bem_gains is None else tuple(float(g) for g in bem_gains)
        if feedforward not in ("regulator", "steady_state", "trajectory"):
            raise ConfigurationError(f"LQR feedforward must be 'regulator' or 'steady_state', got '{feedforward}'")
        self.omegas = np.zeros(0)
        self.Pi = np.zeros((2 * self.N, 0))
        self.Gamma = np.zeros((n, 0))
        has_terms = reference_terms is not None and any(len(t) for t in reference_terms)
        self.feedforward = feedforward if (has_terms or feedforward == "trajectory") else "steady_state"
        if self.feedforward == "regulator":
            S, Q_r, self.omegas = reference_exosystem(reference_terms, self.period)
            C = np.zeros((n, 2 * self.N))
            C[:, :n] = np.eye(n)
            self.Pi, self.Gamma = regulator_feedforward(self.Ad, self.Bd, C, S, Q_r, self.omegas, self.period)
        names = model.coordinate_names
        self.diagnostics_layout = DiagnosticsLayout([("q_bem", names[n:]), ("e_a", names[:n]), ("e_u", names[n:]),
                                                     ("bem_converged", None)])
        self._coords = model.coordinates
        self._input_order = self._coords.input_order
        self.DeclareVectorInputPort("estimated_state", 2 * self.N)
        self.DeclareVectorInputPort("reference", 3 * n)
        self._u = self.DeclareDiscreteState(self._input_order @ self.u_star)
        self._diag = self.DeclareDiscreteState(len(self.diagnostics_names))
        self._mem = self.DeclareDiscreteState(m + m * m + 1)  # BEM warm start, Jacobian, samples
        self.DeclareStateOutputPort("u", self._u)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def _update(self, context, discrete_state):
        start = time.perf_counter()
        n, m, N = self.n, self.m, self.N
        c = self._coords
        x = self.get_input_port(0).Eval(context)
        ref = self.get_input_port(1).Eval(context)
        q, v = c.to_model(x[:N]), c.to_model(x[N:])
        if self.feedforward == "trajectory":
            u = self._trajectory_law(context.get_time(), x)
        elif self.feedforward == "regulator":
            w = exosystem_state(self.omegas, context.get_time())
            u = self.u_star + self.Gamma @ w - self.K @ (np.concatenate([q, v]) - self.Pi @ w)
        else:
            x_ref = np.zeros(2 * N)
            x_ref[:n] = ref[:n]
            x_ref[N:N + n] = ref[n:2 * n]
            u = self.u_star - self.K @ (np.concatenate([q, v]) - x_ref)
        if not math.isfinite(float(u @ u)):
            u = context.get_discrete_state(self._u).CopyToVector()
        # Comparison BEM (not used by the control).
        mem = context.get_discrete_state(self._mem).CopyToVector()
        kp1, kd1 = self.bem_gains
        e_a = q[:n] - ref[:n]
        v_ext = ref[2 * n:] - kp1 * e_a - kd1 * (v[:n] - ref[n:2 * n])
        guess = mem[:m] if mem[-1] > 0 else q[n:]
        jac = mem[m:m + m * m] if mem[-1] > 0 else None
        bem = solve_bem(self.model, q[:n], v[:n], v_ext, guess, jac)
        if math.isfinite(float(bem.jacobian.sum())):
            mem[m:m + m * m] = bem.jacobian.ravel()
        mem[:m] = bem.q_u
        mem[-1] = 1.0
        diag = np.concatenate([bem.q_u, e_a, q[n:] - bem.q_u,
                               (float(bem.converged),)])
        self.profiler.samples.append(time.perf_counter() - start)
        discrete_state.get_mutable_vector(self._u).SetFromVector(self._input_order @ u)
        discrete_state.get_mutable_vector(self._diag).SetFromVector(diag)
        discrete_state.get_mutable_vector(self._mem).SetFromVector(mem)

    def analysis_excluded_states(self) -> dict:
        """Stored outputs and solver memory are not dynamics."""
        return {int(self._diag): list(range(len(self.diagnostics_names))),
                int(self._mem): list(range(self.m + self.m * self.m + 1))}

    def state_groups(self) -> tuple:
        """``(u group, diagnostics group)`` of this controller's context."""
        return int(self._u), int(self._diag)

    def autodiff_scratch(self):
        """The coordinate change (the law is linear: no model evaluation)."""
        return self._coords

    def autodiff_law(self, coords, t, x, ref, acc, memory):
        """The law of the update on ``AutoDiffXd`` (docs/bounds.md#drake-linearize); ``u`` in plant actuation order.

        Parameters
        ----------
        coords : Coordinates
            :meth:`autodiff_scratch`.
        t : float
            Time of the update.
        x, ref : ndarray of AutoDiffXd
            ``estimated_state`` and ``reference``.
        acc : ndarray or None
            Unused.
        memory : list of ndarray
            Float values of the discrete groups (unused: the law has no memory).
        """
        n, N = self.n, self.N
        T = np.asarray(coords.T, float)
        z = np.concatenate([T @ x[:N], T @ x[N:]])
        if self.feedforward == "trajectory":
            raise ConfigurationError("the Drake linearisation does not cover the TVLQR (a time-varying law)")
        if self.feedforward == "regulator":
            w = exosystem_state(self.omegas, float(t))
            u = self.u_star + self.Gamma @ w - self.K @ (z - self.Pi @ w)
        else:
            x_ref = np.zeros(2 * N, dtype=object)
            x_ref[:] = 0.0
            x_ref[:n] = ref[:n]
            x_ref[N:N + n] = ref[n:2 * n]
            u = self.u_star - self.K @ (z - x_ref)
        return self._input_order @ u


# ----------------------------------------------------------------------------- time-varying LQR

def actuated_plant(plant, model: DynamicsModel):
    """``plant`` behind the model's input map, as one diagram of C++ blocks (AutoDiff-able).

    Input ``u`` (plant actuation order, the model's unit), output the plant state:
    ``τ = diag(g) u − diag(c) q̇_a`` by a ``Multiplexer`` and a ``MatrixGain``.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized continuous plant of the model's robot, not yet in a diagram.
    model : DynamicsModel
        Its input map (``model.actuator``) and coordinates.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import MatrixGain, Multiplexer

    from ..robots import partition_of

    part = partition_of(plant)
    N, n = len(part.joint_names), part.n
    order = model.coordinates.input_order
    g, cv = order @ model.actuator.gain, order @ model.actuator.velocity_coefficient
    builder = DiagramBuilder()
    builder.AddNamedSystem("plant", plant)
    mux = builder.AddNamedSystem("mux", Multiplexer([n, 2 * N]))
    D = np.zeros((n, n + 2 * N))
    for row, name in enumerate(part.actuator_joint_order):
        D[row, row] = g[row]
        D[row, n + N + plant.GetJointByName(name).velocity_start()] = -cv[row]
    gain = builder.AddNamedSystem("input_map", MatrixGain(D))
    builder.Connect(mux.get_output_port(0), gain.get_input_port())
    builder.Connect(plant.get_state_output_port(), mux.get_input_port(1))
    builder.Connect(gain.get_output_port(), plant.get_actuation_input_port())
    builder.ExportInput(mux.get_input_port(0), "u")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    return builder.Build()


def design_tvlqr(system, t, x0, u0, Q, R, Qf):
    """Drake's ``FiniteHorizonLinearQuadraticRegulator`` along a sampled trajectory.

    Parameters
    ----------
    system : System
        :func:`actuated_plant` (input ``u``, continuous state ``x``, plant order).
    t : (k,) ndarray
        Sample times (s).
    x0 : (k, 2N) ndarray
        Nominal state at the samples (first-order hold between them).
    u0 : (k, n) ndarray
        Nominal input held over ``[t_i, t_{i+1})``.
    Q, R, Qf : ndarray
        Running state and input costs and the final cost (plant coordinates).

    Returns
    -------
    K : (k, n, 2N) ndarray
        ``K(t_i)``: ``u = u0(t) − K(t) (x − x0(t))``.
    """
    from pydrake.systems.controllers import (FiniteHorizonLinearQuadraticRegulator,
                                             FiniteHorizonLinearQuadraticRegulatorOptions)
    from pydrake.trajectories import PiecewisePolynomial

    options = FiniteHorizonLinearQuadraticRegulatorOptions()
    options.x0 = PiecewisePolynomial.FirstOrderHold(t, x0.T)
    options.u0 = PiecewisePolynomial.ZeroOrderHold(t, u0.T)
    options.Qf = Qf
    options.use_square_root_method = True  # the plain Riccati integration loses S over long horizons
    options.simulator_config.accuracy = 1e-2  # gains within 0.1 % of 1e-3 on the leg, 3.5x faster
    context = system.CreateDefaultContext()
    result = FiniteHorizonLinearQuadraticRegulator(system, context, float(t[0]), float(t[-1]), Q, R, options)
    K = np.array([result.K.value(float(ti)) for ti in t])
    S0 = np.asarray(result.S.value(float(t[0])))
    if not (np.all(np.isfinite(K)) and np.max(np.abs(S0)) < 1e6 * max(1.0, np.max(np.abs(Qf)))):
        raise ConfigurationError(
            f"FiniteHorizonLinearQuadraticRegulator diverged along the trajectory (max |K| = {np.max(np.abs(K)):.3g}); "
            "no time-varying gains")
    return K


class TvlqrController(LqrController):
    """Time-varying LQR along a dynamically feasible trajectory (docs/baselines.md#tvlqr).

    ``u = u0(t_k) − K(t_k) (x̂ − x0(t_k))`` with ``K`` from :func:`design_tvlqr`; ports,
    diagnostics and the comparison BEM as :class:`LqrController`.

    Parameters
    ----------
    model : DynamicsModel
        Controller model (its upright LQR gives the final cost).
    rate : float
        Control rate (Hz).
    Q_diag, R_diag : sequence of float
        Weights (controller coordinates, as :class:`LqrController`).
    t, x0, u0 : ndarray
        The nominal trajectory (plant order; ``u0`` in plant actuation order).
    plant : MultibodyPlant
        A fresh finalized plant of the model's robot (goes into the design diagram).
    bem_gains : (kp1, kd1), optional
        Gains of the comparison BEM in the diagnostics.
    discrete : bool
        Design in discrete time (:func:`~eic_drake.controllers.riccati.discrete_tvlqr`: per-knot
        ``Linearize`` and ``DiscreteTimeApproximation``, the Riccati difference equation, the
        final cost from the discrete LQR) instead of Drake's continuous
        ``FiniteHorizonLinearQuadraticRegulator``.
    """

    def __init__(self, model: DynamicsModel, rate: float, Q_diag, R_diag, t, x0, u0, plant,
                 bem_gains: Optional[tuple] = None, discrete: bool = False):
        super().__init__(model, rate, Q_diag, R_diag, bem_gains=bem_gains, feedforward="trajectory")
        from pydrake.systems.controllers import LinearQuadraticRegulator

        c = model.coordinates
        Tb = np.kron(np.eye(2), c.T)
        Qc = np.diag(np.asarray(Q_diag, float))
        Rc = np.diag(np.asarray(R_diag, float))
        A, B, _ = linearize_model(model)
        if discrete:
            _, Sc = DiscreteTimeLinearQuadraticRegulator(self.Ad, self.Bd, Qc, Rc)
        else:
            _, Sc = LinearQuadraticRegulator(A, B, Qc, Rc)
        order = c.input_order
        Q, Qf = Tb.T @ Qc @ Tb, Tb.T @ Sc @ Tb
        R = order @ Rc @ order.T
        self.t_nom = np.asarray(t, float)
        self.x_nom = np.asarray(x0, float)
        self.u_nom = np.asarray(u0, float)
        if discrete:
            from .riccati import discrete_tvlqr
            self.K_nom = discrete_tvlqr(actuated_plant(plant, model), self.t_nom, self.x_nom, self.u_nom, Q, R, Qf,
                                        self.period)
        else:
            self.K_nom = design_tvlqr(actuated_plant(plant, model), self.t_nom, self.x_nom, self.u_nom, Q, R, Qf)
        self._order = order

    def _trajectory_law(self, t: float, x: np.ndarray) -> np.ndarray:
        i = int(np.clip(np.searchsorted(self.t_nom, t + 1e-9) - 1, 0, len(self.t_nom) - 1))
        u_p = self.u_nom[i] - self.K_nom[i] @ (x - self.x_nom[i])
        return self._order.T @ u_p  # controller input order
