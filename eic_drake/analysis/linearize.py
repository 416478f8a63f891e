"""Local stability of the sampled-data closed loop (issue: ``eic-drake analyze``).

Drake's ``Linearize`` rejects hybrid diagrams (docs/drake-notes.md), so the whole closed loop
(plant, friction, encoders, estimator, controller, holds) is linearised through its
*one-control-period map*: with the full state ``x`` (continuous and discrete) just before
the control update at ``t_k``,

    x_{k+1} = Φ(x_k),   Φ = one ``Simulator.AdvanceTo(T)`` from ``x_k`` at ``t = 0``,

and ``A = ∂Φ/∂x`` by central differences at the upright operating point (zero reference,
zero state, reached by a few periods from rest). This works for any controller, Python
or C++. Eigenvalues ``z`` of ``A`` give the spectral radius (stable if < 1) and the
continuous-time equivalents ``s = log(z) / T``.

Noise, quantisation and Coulomb friction are switched off for the analysis (they are not
differentiable at the operating point; linearising the regularised Coulomb term would
report it as a large viscous damping that the moving robot never sees); parameter
errors, viscous friction and delay of the scenario's gap are kept. For the same reason a
learned model's smooth Coulomb feature (``structured-iv``: ``β tanh(q̇ / v_s)``, which
compensates the robot's friction) is switched off in the analysed loop: linearised alone, with
the plant's Coulomb friction gone, its slope ``β / v_s`` at ``q̇ = 0`` is a negative damping
the moving robot never sees either (docs/gp.md#analysis).
"""

from __future__ import annotations

import copy
from typing import Optional

import numpy as np
from pydrake.systems.analysis import Simulator

from ..controllers.base import ControllerContract
from ..errors import ConfigurationError
from ..experiment import get_experiment, make_scenario


class StateLayout:
    """The closed loop's state as one vector, labelled per subsystem.

    A controller (:class:`~eic_drake.controllers.base.ControllerContract`) lists the states
    that are not dynamics (stored outputs, counters, solver warm starts) in
    ``analysis_excluded_states() -> {discrete group: [indices]}``; those are held at the
    operating point and left out of the Jacobian.

    Parameters
    ----------
    diagram : Diagram
        The closed loop.
    context : Context
        A root context of it (for the state sizes).
    """

    def __init__(self, diagram, context):
        self.entries = []  # (system, kind, group, size)
        self.labels = []
        self.included = []
        offset = 0
        for system in diagram.GetSystems():
            sub = system.GetMyContextFromRoot(context)
            excluded = system.analysis_excluded_states() if isinstance(system, ControllerContract) else {}
            nc = sub.num_continuous_states()
            if nc:
                self.entries.append((system, "continuous", None, nc))
                for i in range(nc):
                    self.labels.append(f"{system.get_name()}.x[{i}]")
                    self.included.append(offset + i)
                offset += nc
            for g in range(sub.num_discrete_state_groups()):
                size = sub.get_discrete_state(g).size()
                self.entries.append((system, "discrete", g, size))
                skip = set(excluded.get(g, ()))
                for i in range(size):
                    self.labels.append(f"{system.get_name()}.xd{g}[{i}]")
                    if i not in skip:
                        self.included.append(offset + i)
                offset += size
        self.size = offset
        self.included = np.array(self.included, dtype=int)

    def get(self, context) -> np.ndarray:
        """The whole state (continuous and discrete, every subsystem) as one vector.

        Parameters
        ----------
        context : Context
            Root context of the diagram.
        """
        parts = []
        for system, kind, group, size in self.entries:
            sub = system.GetMyContextFromRoot(context)
            if kind == "continuous":
                parts.append(sub.get_continuous_state_vector().CopyToVector())
            else:
                parts.append(sub.get_discrete_state(group).CopyToVector())
        return np.concatenate(parts) if parts else np.zeros(0)

    def set(self, context, x: np.ndarray):
        """Write a whole-state vector (as from :meth:`get`) into a context.

        Parameters
        ----------
        context : Context
            Root context of the diagram.
        x : ndarray
            The state, :attr:`size` entries.
        """
        offset = 0
        for system, kind, group, size in self.entries:
            sub = system.GetMyMutableContextFromRoot(context)
            if kind == "continuous":
                sub.SetContinuousState(x[offset:offset + size])
            else:
                sub.SetDiscreteState(group, x[offset:offset + size])
            offset += size


class PeriodMap:
    """``Φ``: the closed loop's state after one control period from a given state.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop (its own context and simulator are created here).
    q0, v0 : (N,) array_like
        Plant state the context starts from.
    bem_guess : (m,) array_like, optional
        Warm start of the controller's BEM.
    """

    def __init__(self, loop, q0, v0, bem_guess=None):
        self.loop = loop
        self.period = loop.period
        self.context = loop.create_context(np.asarray(q0, float), np.asarray(v0, float))
        ctrl = loop.controller
        if bem_guess is not None:
            ctrl.initial_bem_guess(ctrl.GetMyMutableContextFromRoot(self.context), bem_guess)
        ctrl.use_exact_bem()  # exact BEM for clean finite differences
        self.layout = StateLayout(loop.diagram, self.context)
        self.simulator = Simulator(loop.diagram, self.context)
        integ = self.simulator.get_mutable_integrator()
        integ.set_maximum_step_size(self.period / 4)
        # The first step must not exceed the maximum step at high control rates.
        integ.request_initial_step_size_target(self.period / 8)
        integ.set_target_accuracy(1e-10)
        self.simulator.Initialize()

    def state(self) -> np.ndarray:
        return self.layout.get(self.context)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.context.SetTime(0.0)
        self.layout.set(self.context, x)
        self.simulator.Initialize()
        self.simulator.AdvanceTo(self.period)
        return self.layout.get(self.context)

    def settle(self, periods: int = 4) -> np.ndarray:
        """Run a few periods from the current state; return the state before the next update.

        Parameters
        ----------
        periods : int
            Control periods to run.
        """
        x = self.state()
        for _ in range(periods):
            x = self(x)
        return x


def linearize(period_map: PeriodMap, x_star: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """``∂Φ/∂x`` over the dynamic states at ``x_star`` (central differences, step ``eps (1 + |x|)``).

    Parameters
    ----------
    period_map : PeriodMap
        ``Φ``.
    x_star : ndarray
        The operating point (whole state, as from :meth:`PeriodMap.settle`).
    eps : float
        Relative finite-difference step.
    """
    idx = period_map.layout.included
    A = np.zeros((idx.size, idx.size))
    for k, j in enumerate(idx):
        h = eps * (1.0 + abs(x_star[j]))
        xp = x_star.copy()
        xm = x_star.copy()
        xp[j] += h
        xm[j] -= h
        A[:, k] = (period_map(xp)[idx] - period_map(xm)[idx]) / (2 * h)
    return A


def refine_fixed_point(period_map: PeriodMap, x: np.ndarray, A: np.ndarray, iterations: int = 4,
                       tol: float = 1e-10) -> np.ndarray:
    """Chord-Newton steps ``x ← x − (A − I)⁻¹ (Φ(x) − x)`` on the dynamic states.

    A few settling periods from rest leave a residual on slowly settling loops (the leg:
    ``‖Φ(x) − x‖ ≈ 0.2`` after 6 periods, mostly estimator accelerations); this removes it.

    Parameters
    ----------
    period_map : PeriodMap
        ``Φ``.
    x : ndarray
        Starting point (whole state).
    A : ndarray
        ``∂Φ/∂x`` over the dynamic states (:func:`linearize`), near ``x``.
    iterations : int
        Most steps.
    tol : float
        Stop when the residual's norm is below this.
    """
    idx = period_map.layout.included
    M = A - np.eye(idx.size)
    if np.linalg.cond(M) > 1e10:  # an eigenvalue at 1 (a drifting loop): no isolated fixed point
        return x.copy()
    y = period_map(x)
    r = y[idx] - x[idx]
    for _ in range(iterations):
        if np.linalg.norm(r) < tol:
            break
        cand = y.copy()  # excluded states (stored outputs) as the map leaves them
        cand[idx] = x[idx] - np.linalg.solve(M, r)
        y_c = period_map(cand)
        r_c = y_c[idx] - cand[idx]
        if not np.linalg.norm(r_c) < np.linalg.norm(r):
            break
        x, y, r = cand, y_c, r_c
    return x


def eigen_report(A: np.ndarray, period: float) -> dict:
    """Eigenvalues sorted by magnitude, spectral radius, continuous-time real parts.

    Parameters
    ----------
    A : (k, k) ndarray
        Jacobian of the period map.
    period : float
        Control period T (s), for ``s = log(z) / T``.
    """
    z = np.linalg.eigvals(A)
    order = np.argsort(-np.abs(z))
    z = z[order]
    nz = np.abs(z) > 1e-12
    s = np.full(z.shape, -np.inf + 0j, dtype=complex)
    s[nz] = np.log(z[nz]) / period
    rho = float(np.max(np.abs(z)))
    return {
        "period": period,
        "state_dimension": int(A.shape[0]),
        "spectral_radius": rho,
        "stable": bool(rho < 1.0 - 1e-9),
        "max_real_part": float(np.max(s[nz].real)) if nz.any() else float("-inf"),
        "eigenvalue_magnitudes": [float(abs(v)) for v in z],
        "eigenvalues": [[float(v.real), float(v.imag)] for v in z],
        "continuous_eigenvalues": [[float(v.real), float(v.imag)] for v in s if np.isfinite(v.real)],
        "_z": z,
        "_s": s,
    }


def without_learned_coulomb(setup) -> bool:
    """Switch off the smooth Coulomb feature of the loop's learned model (module docstring).

    The model's parametric part (``structured-iv``, :class:`~eic_drake.gp.instrumental.ParametricPart`)
    is replaced by a copy whose Coulomb coefficients are 0; the estimator and the law share
    it. The setup is changed: use it on a setup built for the analysis only.

    Parameters
    ----------
    setup : Setup
        A built setup.

    Returns
    -------
    bool
        Whether the loop had a learned Coulomb feature.
    """
    from ..gp.instrumental import ParametricPart, PhysicalBasis

    residual = getattr(setup.loop.controller.model, "residual", None)
    gp = getattr(residual, "gp", residual)  # the fast path wraps the model's own GP
    part = getattr(gp, "parametric", None)
    if part is None:
        return False
    if hasattr(part, "without_coulomb"):  # inertial-iv (docs/gp.md#inertial-basis)
        gp.parametric = part.without_coulomb()
        return True
    k = PhysicalBasis.FEATURES.index("coulomb")
    beta = [b.copy() for b in part.beta]
    for c, b in enumerate(beta):
        b[len(part.basis.columns[c]) + k] = 0.0
    gp.parametric = ParametricPart(part.basis, beta)
    return True


def analyze_setup(setup, eps: float = 1e-6, learned_coulomb: bool = False) -> dict:
    """Linearise a built setup (reference, state, disturbance ignored: upright, zero reference).

    Parameters
    ----------
    setup : Setup
        Built from an :func:`analysis_scenario`.
    eps : float
        Relative finite-difference step.
    learned_coulomb : bool
        Keep a learned model's smooth Coulomb feature (default: off, as the plant's Coulomb
        friction; :func:`without_learned_coulomb`).

    Returns
    -------
    dict
        :func:`eigen_report` plus ``fixed_point_residual``, the Jacobian ``A`` and
        ``learned_coulomb_removed``.
    """
    removed = False if learned_coulomb else without_learned_coulomb(setup)
    N = len(setup.loop.partition.joint_names)
    q_star = np.zeros(N) if getattr(setup, "upright", None) is None else setup.upright  # docs/robots.md#upright
    pm = PeriodMap(setup.loop, q_star, np.zeros(N), setup.bem_guess)
    x_star = pm.settle(6)
    drift = np.linalg.norm(pm(x_star) - x_star)
    A = linearize(pm, x_star, eps)
    report = eigen_report(A, pm.period)
    report["fixed_point_residual"] = float(drift)
    report["learned_coulomb_removed"] = removed
    report["A"] = A
    return report


def analysis_scenario(name: str, overrides: Optional[dict] = None, seed: Optional[int] = None):
    """The experiment's scenario prepared for linearisation (zero reference, no noise).

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict, optional
        Scenario overrides (``--set``).
    seed : int, optional
        Seed of the parameter errors.
    """

    from .scenario_copies import analysis_copy

    return analysis_copy(make_scenario(name, copy.deepcopy(overrides) if overrides else {}, seed=seed))


def analyze_experiment(name: str, overrides: Optional[dict] = None, seed: Optional[int] = None,
                       eps: float = 1e-6, learned_coulomb: bool = False) -> dict:
    """Build an experiment at the upright with zero reference and linearise its period map.

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict, optional
        Scenario overrides (``--set``).
    seed : int, optional
        Seed of the parameter errors (kept in the analysis; noise is off).
    eps : float
        Relative finite-difference step.
    learned_coulomb : bool
        Keep a learned model's smooth Coulomb feature (:func:`analyze_setup`).

    Returns
    -------
    dict
        ``spectral_radius``, ``stable``, ``max_real_part``, ``eigenvalues`` (z),
        ``continuous_eigenvalues`` (s), ``state_dimension``, ``period``, ``A``, ...
    """

    if not (eps > 0):
        raise ConfigurationError(f"--eps must be positive, got {eps}")
    scenario = analysis_scenario(name, overrides, seed)
    setup = get_experiment(name).build(scenario)
    report = analyze_setup(setup, eps, learned_coulomb=learned_coulomb)
    report["experiment"] = name
    return report
