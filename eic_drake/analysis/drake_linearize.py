"""The whole sampled loop linearised by Drake's own ``Linearize`` (docs/bounds.md#drake-linearize).

Drake's ``Linearize`` accepts a discrete system only if it is a *difference-equation system*:
no continuous state and exactly one discrete state group with one periodic update. A
``Diagram`` of several discrete blocks has one group per block, so no diagram of the loop
qualifies, however its plant is discretised (checked: two discrete ``LinearSystem`` s in
feedback already fail). :class:`OnePeriodLoop` is the loop as such a system:

- its one discrete group is the loop's whole state ``x_k`` (plant, encoders, estimator,
  controller groups; :class:`~eic_drake.analysis.linearize.StateLayout` order) just before
  the control update at ``t_k``;
- its periodic update (period ``T``, the control period) is the loop diagram itself,
  ``x_{k+1} = Φ(x_k)``: a Drake ``Simulator_[T]`` of the loop's diagram from ``x_k`` at
  ``t_k`` to ``t_k + T``. It processes the diagram's own discrete events at ``t_k``
  (encoders, estimator and controller update together from the values at ``t_k``), then
  integrates the continuous plant (with friction, motor and saturation) with the discrete
  state held, by the ``RungeKutta3Integrator`` in fixed steps of ``T / substeps``; the
  events at ``t_k + T`` belong to the next update. This is the zero-order-hold
  discretisation ``DiscreteTimeApproximation`` performs for a continuous system; that
  function cannot take the loop, which has discrete state (nor a plant split out of it
  without a second group), so the wrapper performs the same step on the loop's own diagram.

The wrapper is a ``TemplateSystem`` on double and ``AutoDiffXd``: the ``AutoDiffXd`` instance
holds ``loop.ToAutoDiffXd()`` (every block converts: Drake primitives, the ``MultibodyPlant``,
the controllers through :class:`~eic_drake.controllers.autodiff.ControllerTwin`), so
``Linearize(OnePeriodLoop(...), context)`` differentiates one period exactly (no finite
differences) and returns ``A = ∂Φ/∂x``.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.analysis import Simulator, Simulator_
from pydrake.systems.framework import InputPortSelection, LeafSystem_, OutputPortSelection
from pydrake.systems.primitives import Linearize
from pydrake.systems.scalar_conversion import TemplateSystem

from ..errors import ConfigurationError
from .linearize import PeriodMap, StateLayout, analysis_scenario, eigen_report, linearize, refine_fixed_point


@TemplateSystem.define("OnePeriodLoop_", T_list=[float, AutoDiffXd])
def OnePeriodLoop_(T):
    """``OnePeriodLoop_[T]``: the closed loop as a difference-equation system (module docstring)."""

    class Impl(LeafSystem_[T]):
        """One discrete group (the loop's state), updated every period by the loop's diagram.

        Parameters
        ----------
        diagram : Diagram_[T]
            The closed loop (no abstract state, no random sources).
        period : float
            Control period T (s).
        x0 : (k,) array_like
            Initial state (:class:`~eic_drake.analysis.linearize.StateLayout` order).
        substeps : int
            Fixed integration steps per period.
        parameters : Context, optional
            A double context of the loop whose parameters (the reality gap's parameter
            errors, :meth:`~eic_drake.closed_loop.ClosedLoop.create_context`) the loop keeps.
        """

        def _construct(self, diagram, period, x0, substeps=8, parameters=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if not (period > 0 and np.isfinite(period)) or int(substeps) < 1:
                raise ConfigurationError(f"period must be positive and substeps >= 1, got {period}, {substeps}")
            self.diagram = diagram
            self.period = float(period)
            self.substeps = int(substeps)
            # Scratch (not state): the loop's context the update writes x_k into first.
            self._scratch = diagram.CreateDefaultContext()
            self.parameters = None if parameters is None else parameters.Clone()
            if self.parameters is not None:
                self._scratch.SetTimeStateAndParametersFrom(self.parameters)
            if self._scratch.num_abstract_states():
                raise ConfigurationError("the loop has abstract state: not a difference-equation system")
            self.layout = StateLayout(diagram, self._scratch)
            x0 = np.asarray(x0)
            if x0.shape != (self.layout.size,):
                raise ConfigurationError(f"x0 needs {self.layout.size} entries, got {x0.shape}")
            self.x0 = np.array([float(v.value()) if isinstance(v, AutoDiffXd) else float(v) for v in x0])
            init = self.x0 if T is float else np.array([AutoDiffXd(v) for v in self.x0], dtype=object)
            group = self.DeclareDiscreteState(init)
            self.DeclareStateOutputPort("x", group)
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self._simulator = Simulator_[T](diagram, self._scratch)
            integrator = self._simulator.get_mutable_integrator()  # RungeKutta3Integrator
            integrator.set_fixed_step_mode(True)
            integrator.set_maximum_step_size(self.period / self.substeps)
            integrator.request_initial_step_size_target(self.period / self.substeps)

        def _construct_copy(self, other, converter=None):
            diagram = other.diagram.ToAutoDiffXd() if T is AutoDiffXd else other.diagram
            Impl._construct(self, diagram, other.period, other.x0, other.substeps, other.parameters,
                            converter=converter)

        def _update(self, context, discrete_state):
            ctx = self._scratch
            t = context.get_time()
            ctx.SetTime(t)
            self.layout.set(ctx, context.get_discrete_state_vector().CopyToVector())
            # The loop's own events at t_k (all discrete blocks from the values at t_k), then
            # the flow to t_k + T; the events at t_k + T are the next update's.
            # The end is the next event time as Drake computes it ((k + 1) T, not t + T, which
            # rounds past it and lets the next update fire inside this one).
            k = round((t.value() if isinstance(t, AutoDiffXd) else float(t)) / self.period)
            self._simulator.Initialize()
            self._simulator.AdvanceTo((k + 1) * self.period)
            discrete_state.get_mutable_vector(0).SetFromVector(self.layout.get(ctx))

    return Impl


#: The double instantiation.
OnePeriodLoop = OnePeriodLoop_[None]


def check_linearisable(loop, autodiff: bool = True):
    """Raise :class:`ConfigurationError` if a built loop has blocks the wrapper cannot take.

    The wrapper takes no random source (encoder noise); on ``AutoDiffXd`` no push either.

    Parameters
    ----------
    loop : ClosedLoop
        The built closed loop.
    autodiff : bool
        Check for the ``AutoDiffXd`` instance (``Linearize``) too.
    """
    if loop.gap.noise_std > 0:
        raise ConfigurationError("the Drake linearisation needs the encoder noise off (noise_std = 0)")
    if autodiff and loop.push is not None:
        raise ConfigurationError("the Drake linearisation needs no push (a disturbance)")


def drake_linearize(loop, context, x_star, substeps: int = 8) -> np.ndarray:
    """``A = ∂Φ/∂x`` at ``x_star`` by ``Linearize(OnePeriodLoop)``, all states (layout order).

    Parameters
    ----------
    loop : ClosedLoop
        The built closed loop.
    context : Context
        A context of ``loop.diagram`` with the run's parameters (:meth:`ClosedLoop.create_context`).
    x_star : (k,) ndarray
        Operating point (whole state).
    substeps : int
        Fixed integration steps per period.
    """
    check_linearisable(loop)
    system = OnePeriodLoop(loop.diagram, loop.period, x_star, substeps, context)
    lin = Linearize(system, system.CreateDefaultContext(), input_port_index=InputPortSelection.kNoInput,
                    output_port_index=OutputPortSelection.kNoOutput, equilibrium_check_tolerance=1e300)
    if abs(lin.time_period() - loop.period) > 1e-12:
        raise ConfigurationError(f"Linearize returned period {lin.time_period()}, expected {loop.period}")
    return np.asarray(lin.A())


def compare_experiment(name: str, overrides: Optional[dict] = None, seed: Optional[int] = None,
                       eps: float = 1e-6, substeps: int = 8) -> dict:
    """Drake's ``Linearize`` of the whole loop against ``analyze``'s finite differences, one experiment.

    Both linearise the same analysis scenario (:func:`~eic_drake.analysis.linearize.analysis_scenario`)
    at the same fixed point (settled, then refined); the eigenvalues are matched in order of
    magnitude over the dynamic states.

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict, optional
        Scenario overrides.
    seed : int, optional
        Seed of the parameter errors.
    eps : float
        Relative finite-difference step of ``analyze``.
    substeps : int
        Fixed integration steps per period of the Drake assembly.

    Returns
    -------
    dict
        ``A_drake``, ``A_analyze`` (dynamic states), their eigen reports, the largest relative
        eigenvalue difference ``eigenvalue_error`` (:func:`match_eigenvalues`), ``matrix_error``
        (largest ``|ΔA_ij|`` over ``max |A_ij|``), the largest
        entry of ``A_drake`` in excluded columns ``excluded_column_max`` (0: they do not feed back).
    """
    from ..experiment import get_experiment
    scenario = analysis_scenario(name, overrides, seed)
    setup = get_experiment(name).build(scenario)
    loop = setup.loop
    N = len(loop.partition.joint_names)
    q_star = np.zeros(N) if getattr(setup, "upright", None) is None else setup.upright
    pm = PeriodMap(loop, q_star, np.zeros(N), setup.bem_guess)
    x = pm.settle(6)
    A_fd = linearize(pm, x, eps)
    x = refine_fixed_point(pm, x, A_fd)
    A_fd = linearize(pm, x, eps)
    idx = pm.layout.included
    A_full = drake_linearize(loop, pm.context, x, substeps)
    A_dr = A_full[np.ix_(idx, idx)]
    excluded = np.setdiff1d(np.arange(A_full.shape[0]), idx)
    rep_fd, rep_dr = eigen_report(A_fd, loop.period), eigen_report(A_dr, loop.period)
    z_fd, z_dr = rep_fd["_z"], rep_dr["_z"]
    err = match_eigenvalues(z_dr, z_fd)
    return {"experiment": name, "A_drake": A_dr, "A_analyze": A_fd, "drake": rep_dr, "analyze": rep_fd,
            "eigenvalue_error": err,
            "matrix_error": float(np.max(np.abs(A_dr - A_fd)) / np.max(np.abs(A_dr))),
            "excluded_column_max": float(np.max(np.abs(A_full[:, excluded]))) if excluded.size else 0.0,
            "fixed_point_residual": float(np.linalg.norm(pm(x)[idx] - x[idx])), "x_star": x, "loop": loop,
            "context": pm.context}


def match_eigenvalues(z_ref, z_other, cluster: float = 1e-2) -> float:
    """Largest relative difference of two spectra, cluster by cluster.

    The eigenvalues of ``z_ref`` closer than ``cluster`` form clusters (the estimator's
    triple pole per joint is a Jordan block: a perturbation ``ε`` of the matrix moves its
    eigenvalues by ``ε^(1/3)``, while their mean moves by ``ε``). Each cluster's mean is
    compared with the mean of as many nearest eigenvalues of ``z_other``:
    ``|Δ mean| / max(|mean|, 1e-3)``.

    Parameters
    ----------
    z_ref, z_other : (k,) array_like of complex
        Eigenvalues.
    cluster : float
        Distance below which eigenvalues of ``z_ref`` share a cluster.
    """
    z_ref, rest = np.asarray(z_ref, complex), list(np.asarray(z_other, complex))
    if len(z_ref) != len(rest):
        raise ConfigurationError(f"spectra of different sizes ({len(z_ref)}, {len(rest)})")
    groups, left = [], list(z_ref)
    while left:
        group = [left.pop(0)]
        grown = True
        while grown:
            grown = False
            for v in list(left):
                if min(abs(v - g) for g in group) < cluster:
                    group.append(v)
                    left.remove(v)
                    grown = True
        groups.append(group)
    worst = 0.0
    for group in groups:
        centre = np.mean(group)
        picked = []
        for _ in group:
            j = int(np.argmin([abs(centre - b) for b in rest]))
            picked.append(rest.pop(j))
        worst = max(worst, abs(centre - np.mean(picked)) / max(abs(centre), 1e-3))
    return float(worst)


def simulate_discrete(loop, q0, v0, duration: float, substeps: int = 8, bem_guess=None):
    """Run the loop as :class:`OnePeriodLoop` (double) from ``(q0, v0)``; the plant state at every ``t_k``.

    Parameters
    ----------
    loop : ClosedLoop
        The built closed loop (noise off).
    q0, v0 : (N,) array_like
        Initial plant state.
    duration : float
        Simulated time (s).
    substeps : int
        Fixed integration steps per period.
    bem_guess : (m,) array_like, optional
        Initial BEM warm start of the controller.

    Returns
    -------
    t : (K,) ndarray
    x : (K, 2N) ndarray
        Plant ``[q; q̇]`` at ``t_k``, before the update.
    """
    check_linearisable(loop, autodiff=False)
    context = loop.create_context(np.asarray(q0, float), np.asarray(v0, float))
    if bem_guess is not None:
        loop.controller.initial_bem_guess(loop.controller.GetMyMutableContextFromRoot(context), bem_guess)
    layout = StateLayout(loop.diagram, context)
    system = OnePeriodLoop(loop.diagram, loop.period, layout.get(context), substeps, context)
    plant_rows = _plant_rows(layout, loop.plant)
    sim = Simulator(system)
    sim.Initialize()
    steps = int(round(duration / loop.period))
    ts, xs = [], []
    ctx = sim.get_context()
    for k in range(steps + 1):
        ts.append(k * loop.period)
        xs.append(ctx.get_discrete_state_vector().CopyToVector()[plant_rows])
        if k < steps:
            sim.AdvanceTo((k + 1) * loop.period - 0.5 * loop.period)  # the update at t_k, then up to before t_{k+1}
    return np.array(ts), np.array(xs)


def _plant_rows(layout: StateLayout, plant) -> np.ndarray:
    offset = 0
    for system, kind, group, size in layout.entries:
        if system is plant and kind == "continuous":
            return np.arange(offset, offset + size)
        offset += size
    raise ConfigurationError("the plant's continuous state is not in the layout")


def compare_runs(name: str, seed: int = 0, duration: float = 5.0, overrides: Optional[dict] = None,
                 substeps: int = 8) -> dict:
    """The same run with the continuous plant (the Simulator) and as :class:`OnePeriodLoop`: their errors.

    The scenario is the experiment's (reference, initial offset, reality gap) with the encoder
    noise off (the wrapper takes no random source). Errors in controller coordinates: the
    actuated tracking error ``e_a = q_a − q_a^d`` and the unactuated ``e_u = q_u − q_u^up``
    at every ``t_k``.

    Parameters
    ----------
    name : str
        Experiment name.
    seed : int
        Seed of the parameter errors.
    duration : float
        Simulated time (s).
    overrides : dict, optional
        Scenario overrides.
    substeps : int
        Fixed integration steps per period of the discrete assembly.

    Returns
    -------
    dict
        ``continuous`` and ``discrete``: ``mean_abs_e_a``, ``max_abs_e_a``, ``max_abs_e_u``;
        ``relative_difference``: the largest relative difference of the three.
    """
    import copy

    from ..experiment import get_experiment, make_scenario
    from ..simulation import simulate
    over = copy.deepcopy(overrides) if overrides else {}
    scenario = make_scenario(name, over, seed=seed)
    scenario.duration = float(duration)
    scenario.gap_options = dict(scenario.gap_options, noise_std=0.0)
    scenario.validate()
    setup = get_experiment(name).build(scenario)
    loop = setup.loop
    log = simulate(loop, duration, setup.q0, setup.v0, bem_guess=setup.bem_guess, upright=setup.upright)
    if log.status != "ok":
        raise ConfigurationError(f"the continuous run ended with status {log.status}")
    t_d, x_d = simulate_discrete(loop, setup.q0, setup.v0, duration, substeps, bem_guess=setup.bem_guess)
    N, n = len(loop.partition.joint_names), loop.partition.n
    T = loop.controller.model.coordinates.T
    q_up = np.zeros(N) if setup.upright is None else np.asarray(setup.upright, float)

    def errors(t, x):
        q = (T @ (x[:, :N] - q_up).T).T
        qd = np.array([loop.reference.evaluate(tk)[0] for tk in t])
        e_a, e_u = q[:, :n] - qd, q[:, n:]
        return {"mean_abs_e_a": float(np.mean(np.abs(e_a))), "max_abs_e_a": float(np.max(np.abs(e_a))),
                "max_abs_e_u": float(np.max(np.abs(e_u)))}

    k = min(len(log.t), len(t_d))
    cont, disc = errors(log.t[:k], log.state[:k]), errors(t_d[:k], x_d[:k])
    rel = max(abs(disc[key] - cont[key]) / max(abs(cont[key]), 1e-12) for key in cont)
    return {"experiment": name, "seed": seed, "duration": duration, "continuous": cont, "discrete": disc,
            "relative_difference": float(rel)}
