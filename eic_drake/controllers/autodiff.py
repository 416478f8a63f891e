"""The controllers on ``AutoDiffXd``: scalar conversion for Drake's ``Linearize`` (docs/bounds.md#drake-linearize).

A controller of the library is a ``LeafSystem`` (double). Its scalar converter
(:func:`autodiff_converter`, the mechanism ``pydrake.systems.scalar_conversion.TemplateSystem``
uses) makes, on ``ToAutoDiffXd()``, a :class:`ControllerTwin`: a ``LeafSystem_[AutoDiffXd]``
with the same input ports, the same discrete state groups and the same output ports, whose
periodic update evaluates the controller's law on ``AutoDiffXd`` values through the
controller's :meth:`autodiff_law`. The float classes, their fast paths and the public contract
are unchanged; a ``Diagram`` that holds a controller converts as a whole.

What the twin propagates derivatives through: the law's ``u``. The diagnostics and the
non-dynamic memory (warm starts, counters) keep their values with zero derivatives (they
do not feed back; the analysis excludes them). The BEM is solved in floats to 1e-12 and
differentiated by the implicit function theorem at the converged root::

    Γ0(q_u^e(p), p) = 0  ⇒  ∂q_u^e/∂p = −(∂Γ0/∂q_u)⁻¹ ∂Γ0/∂p,

with ``p = (q_a, q̇_a, v_ext)`` and both Jacobians from ``AutoDiffXd`` evaluations of
``Γ0`` on the model's ``MultibodyPlant`` (:func:`bem_autodiff`).
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.tree import MultibodyForces_
from pydrake.systems.framework import BasicVector_, LeafSystem_, SystemScalarConverter

from ..errors import ConfigurationError
from ..numerics import broyden_solve

__all__ = ["autodiff_converter", "ControllerTwin", "AutoDiffModel", "bem_autodiff", "values", "constant"]


def values(a) -> np.ndarray:
    """Float values of an array of ``AutoDiffXd`` (or floats).

    Parameters
    ----------
    a : array_like
        ``AutoDiffXd`` or float entries.
    """
    a = np.asarray(a)
    if a.dtype != object:
        return a.astype(float)
    return np.asarray(ExtractValue(a), float).reshape(a.shape)


def constant(a) -> np.ndarray:
    """``AutoDiffXd`` array with the values of ``a`` and no derivatives.

    Parameters
    ----------
    a : array_like
        Float values.
    """
    a = np.asarray(a, float)
    return np.array([AutoDiffXd(float(v)) for v in a.ravel()], dtype=object).reshape(a.shape)


def autodiff_converter(make_twin) -> SystemScalarConverter:
    """A ``SystemScalarConverter`` with one conversion double → ``AutoDiffXd``: ``make_twin(system)``.

    Parameters
    ----------
    make_twin : callable
        ``make_twin(system_double) -> LeafSystem_[AutoDiffXd]``.
    """
    converter = SystemScalarConverter()
    converter._AddConstructor[AutoDiffXd, float](make_twin)
    return converter


class AutoDiffModel:
    """A controller model's ``MultibodyPlant`` on ``AutoDiffXd``: ``D``, ``H`` and ``Γ0`` in controller coordinates.

    ``D = T⁻ᵀ D_p T⁻¹``, ``H = T⁻ᵀ (C_p q̇_p − τ_g + b q̇_p)`` (docs/conventions.md).

    Parameters
    ----------
    model : MultibodyDynamics
        A plain multibody model (URDF physics unchanged).
    """

    def __init__(self, model):
        from ..dynamics import MultibodyDynamics
        if not (isinstance(model, MultibodyDynamics) and model.plain):
            raise ConfigurationError(
                f"the Drake linearisation needs a controller whose model is the URDF's MultibodyPlant "
                f"(model '{model.name}' is {type(model).__name__})")
        self.model = model
        self.plant = model.plant.ToAutoDiffXd()
        self.context = self.plant.CreateDefaultContext()
        self.forces = MultibodyForces_[AutoDiffXd](self.plant)
        c = model.coordinates
        self.T, self.Ti = np.asarray(c.T, float), np.asarray(c.T_inv, float)
        self.damping = np.asarray(model.damping, float)
        self.n, self.m = model.n, model.m

    def dynamics(self, x_p):
        """``(D, H)`` in controller coordinates at the plant state ``x_p = [q_p; q̇_p]``.

        Parameters
        ----------
        x_p : (2N,) ndarray of AutoDiffXd
            Plant positions and velocities.
        """
        plant, ctx, Ti = self.plant, self.context, self.Ti
        N = self.n + self.m
        plant.SetPositionsAndVelocities(ctx, x_p)
        D = plant.CalcMassMatrix(ctx)
        H = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx) + self.damping * x_p[N:]
        return Ti.T @ D @ Ti, Ti.T @ H

    def gamma(self, q_a, q_u, v_bem, v_ext):
        """``Γ0 = [T⁻ᵀ (ID(q_p, q̇_p, q̈_p) − τ_g + b q̇_p)]_u`` with ``q̇ = [q̇_a; 0]``, ``q̈ = [v_ext; 0]``.

        Parameters
        ----------
        q_a, q_u : ndarray of AutoDiffXd
            Actuated and unactuated positions (controller coordinates).
        v_bem, v_ext : ndarray of AutoDiffXd
            Actuated velocities of the centrifugal terms and the tracking acceleration.
        """
        n, Ti = self.n, self.Ti
        zero = constant(np.zeros(self.m))
        q = np.concatenate([q_a, q_u])
        v_p = Ti @ np.concatenate([v_bem, zero])
        a_p = Ti @ np.concatenate([v_ext, zero])
        plant, ctx = self.plant, self.context
        plant.SetPositions(ctx, Ti @ q)
        plant.SetVelocities(ctx, v_p)
        tau = plant.CalcInverseDynamics(ctx, a_p, self.forces) - plant.CalcGravityGeneralizedForces(ctx) \
            + self.damping * v_p
        return (Ti.T @ tau)[n:]


def bem_autodiff(admodel: AutoDiffModel, q_a, v_bem, v_ext, guess, tolerance: float = 1e-12):
    """The BEM ``q_u^e`` on ``AutoDiffXd``: float solve, then the implicit function theorem.

    ``q_u^e`` has the float root's value and derivatives ``−(∂Γ0/∂q_u)⁻¹ ∂Γ0/∂p`` at it
    (module docstring).

    Parameters
    ----------
    admodel : AutoDiffModel
        The model on ``AutoDiffXd``.
    q_a, v_bem, v_ext : (n,) ndarray of AutoDiffXd
        The BEM's parameters ``p``.
    guess : (m,) array_like
        Float warm start.
    tolerance : float
        Step tolerance of the float solve.
    """
    m = admodel.m
    qa0, vb0, ve0 = constant(values(q_a)), constant(values(v_bem)), constant(values(v_ext))

    def gamma_float(qu):
        qu = np.atleast_1d(qu)
        return values(admodel.gamma(qa0, constant(qu), vb0, ve0))

    if m == 1:
        r = broyden_solve(lambda p: float(gamma_float(np.array([p]))[0]), float(np.asarray(guess).ravel()[0]),
                          None, step_tolerance=tolerance)
        root = np.array([r.x])
    else:
        r = broyden_solve(gamma_float, np.asarray(guess, float), None, step_tolerance=tolerance)
        root = np.asarray(r.x, float)
    if not r.converged:
        raise ConfigurationError("the BEM did not converge at the linearisation point")
    J_u = ExtractGradient(admodel.gamma(qa0, InitializeAutoDiff(root).ravel(), vb0, ve0))  # (m, m)
    g_p = admodel.gamma(q_a, constant(root), v_bem, v_ext)
    G = np.asarray(ExtractGradient(g_p))  # (m, k): ∂Γ0/∂p · dp/d(seed)
    if G.size == 0:
        return constant(root)
    dq = -np.linalg.solve(np.asarray(J_u, float), G)
    return np.array([AutoDiffXd(float(root[i]), dq[i]) for i in range(m)], dtype=object)


class ControllerTwin(LeafSystem_[AutoDiffXd]):
    """The ``AutoDiffXd`` version of a controller: same ports and state groups, its law on ``AutoDiffXd``.

    Made by the controller's scalar converter (:func:`autodiff_converter`); the update
    writes ``u = source.autodiff_law(...)`` and keeps the other groups' values with zero
    derivatives (module docstring).

    Parameters
    ----------
    source : LeafSystem
        The double controller (:class:`~eic_drake.controllers.base.ControllerBase` or
        :class:`~eic_drake.controllers.lqr.LqrController`).
    """

    def __init__(self, source):
        LeafSystem_[AutoDiffXd].__init__(self)
        self.source = source
        self.set_name(source.get_name())
        self.model = source.model
        self.period = source.period
        self._inputs = {}
        for i in range(source.num_input_ports()):
            port = source.get_input_port(i)
            self._inputs[port.get_name()] = self.DeclareVectorInputPort(port.get_name(), port.size())
        ctx = source.CreateDefaultContext()
        for i in range(ctx.num_numeric_parameter_groups()):  # same parameters (a context copies them)
            self.DeclareNumericParameter(BasicVector_[AutoDiffXd](constant(ctx.get_numeric_parameter(i).CopyToVector())))
        if ctx.num_abstract_parameters() or ctx.num_abstract_states():
            raise ConfigurationError(f"{type(source).__name__} has abstract parameters or state: no AutoDiffXd twin")
        self._groups = []
        for g in range(ctx.num_discrete_state_groups()):
            self._groups.append(self.DeclareDiscreteState(constant(ctx.get_discrete_state(g).CopyToVector())))
        self._u_group, diag_group = source.state_groups()
        self.DeclareStateOutputPort("u", self._groups[self._u_group])
        self.DeclareStateOutputPort("diagnostics", self._groups[diag_group])
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        # The law's AutoDiffXd model: a scratch evaluator (every evaluation sets its plant
        # state first), not state: the update reads everything from the context.
        self._scratch = source.autodiff_scratch()

    def _input(self, context, name):
        port = self._inputs.get(name)
        if port is None or not port.HasValue(context):
            return None
        return port.Eval(context)

    def _update(self, context, discrete_state):
        x = self._input(context, "estimated_state")
        ref = self._input(context, "reference")
        acc = self._input(context, "estimated_acceleration")
        var = self._input(context, "variance")
        if var is not None and np.any(values(var) != 0):
            raise ConfigurationError("the Drake linearisation does not cover variance-adaptive gains")
        memory = [values(context.get_discrete_state(g).CopyToVector()) for g in range(len(self._groups))]
        u = self.source.autodiff_law(self._scratch, context.get_time(), x, ref, acc, memory)
        for g in range(len(self._groups)):
            vec = discrete_state.get_mutable_vector(g)
            vec.SetFromVector(u if g == self._u_group else constant(memory[g]))
