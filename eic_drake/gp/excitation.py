"""Exciting, stabilising controllers of the GP data runs (see docs/gp.md#data).

- :class:`ExcitationController`: LQR state feedback around a moving target plus an input
  dither (the Furuta's data controller, the paper's choice);
- :class:`DitheredController`: an EIC-family controller plus an input dither (the leg's).
"""

import math
import time

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, MatrixGain, ZeroOrderHold

from ..controllers.base import ControllerContract, DiagnosticsLayout, StepProfiler
from ..controllers.lqr import design_lqr
from ..dynamics import DynamicsModel
from ..errors import ConfigurationError
from ..trajectory import SumOfSinusoids


class ExcitationController(ControllerContract, LeafSystem):
    """Exciting, stabilising state feedback for data collection (periodic at ``rate`` Hz).

    ``u = u* − K (x − x^t) + d(t)``, ``x^t = [q_a^d; q_u^t(t); q̇_a^d; q̇_u^t(t)]`` with ``q_a^d``
    from the ``reference`` input, ``q_u^t`` and the dither ``d`` sums of sinusoids of time;
    ``K``, ``u*`` from :func:`~eic_drake.controllers.lqr.design_lqr` on ``model``. Ports as
    the EIC family (``estimated_state``, ``reference`` → ``u``, ``diagnostics``).

    Parameters
    ----------
    model : DynamicsModel
        Design model (controller coordinates).
    rate : float
        Control rate (Hz).
    lqr_q, lqr_r : sequence of float
        LQR weights.
    unactuated_target : list
        Sinusoid terms per unactuated coordinate.
    dither : list
        Sinusoid terms per input.
    """

    def __init__(self, model: DynamicsModel, rate: float, lqr_q, lqr_r, unactuated_target=(), dither=()):
        LeafSystem.__init__(self)
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        self.model = model
        self.period = 1.0 / rate
        self.profiler = StepProfiler()
        self.K, self.u_star, _, _ = design_lqr(model, self.period, lqr_q, lqr_r)
        n, m = model.n, model.m
        self.n, self.m, self.N = n, m, n + m
        ut = list(unactuated_target) + [[]] * (m - len(unactuated_target))
        di = list(dither) + [[]] * (n - len(dither))
        self._target = SumOfSinusoids(ut[:m])
        self._dither = SumOfSinusoids(di[:n])
        self._coords = model.coordinates
        self._input_order = self._coords.input_order
        names = model.coordinate_names
        self.diagnostics_layout = DiagnosticsLayout([("q_t", names[n:]), ("e_a", names[:n])])
        self.DeclareVectorInputPort("estimated_state", 2 * self.N)
        self.DeclareVectorInputPort("reference", 3 * n)
        self._u = self.DeclareDiscreteState(self._input_order @ self.u_star)
        self._diag = self.DeclareDiscreteState(len(self.diagnostics_names))
        self.DeclareStateOutputPort("u", self._u)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def _update(self, context, discrete_state):
        start = time.perf_counter()
        n, N = self.n, self.N
        c = self._coords
        t = context.get_time()
        x = self.get_input_port(0).Eval(context)
        ref = self.get_input_port(1).Eval(context)
        q, v = c.to_model(x[:N]), c.to_model(x[N:])
        qt, vt, _ = self._target.evaluate(t)
        d, _, _ = self._dither.evaluate(t)
        x_ref = np.concatenate([ref[:n], qt, ref[n:2 * n], vt])
        u = self.u_star - self.K @ (np.concatenate([q, v]) - x_ref) + d
        if not math.isfinite(float(u @ u)):
            u = self._input_order.T @ context.get_discrete_state(self._u).CopyToVector()
        diag = np.concatenate([qt, q[:n] - ref[:n]])
        self.profiler.samples.append(time.perf_counter() - start)
        discrete_state.get_mutable_vector(self._u).SetFromVector(self._input_order @ u)
        discrete_state.get_mutable_vector(self._diag).SetFromVector(diag)


class DitheredController(ControllerContract, Diagram):
    """An EIC-family controller with an input dither: ``u = u_base + d(t)`` (data collection).

    ``d`` is a sum of sinusoids per input held over each control period (a
    ``ZeroOrderHold``, so the Python source runs once per sample). Exports the base
    controller's ports (``estimated_state``, ``reference``, ``estimated_acceleration`` →
    ``u``, ``diagnostics``) and its ``model`` and ``diagnostics_names``.

    Parameters
    ----------
    base : LeafSystem
        The controller (e.g. from :func:`~eic_drake.controllers.eic.make_eic_family_controller`).
    dither : list
        Sinusoid terms per input (controller units, plant actuation order).
    period : float
        Control period (s).
    """

    def __init__(self, base, dither, period: float):
        Diagram.__init__(self)
        n = base.GetOutputPort("u").size()
        terms = list(dither) + [[]] * (n - len(dither))
        builder = DiagramBuilder()
        ctrl = builder.AddNamedSystem("base", base)
        source = builder.AddNamedSystem("dither", SumOfSinusoids(terms[:n]))
        select = builder.AddNamedSystem("dither_value", MatrixGain(np.hstack([np.eye(n), np.zeros((n, 2 * n))])))
        hold = builder.AddNamedSystem("dither_hold", ZeroOrderHold(period, n))
        add = builder.AddNamedSystem("add", Adder(2, n))
        builder.Connect(source.get_output_port(0), select.get_input_port())
        builder.Connect(select.get_output_port(), hold.get_input_port())
        builder.Connect(ctrl.GetOutputPort("u"), add.get_input_port(0))
        builder.Connect(hold.get_output_port(), add.get_input_port(1))
        for name in ("estimated_state", "reference", "estimated_acceleration"):
            if base.HasInputPort(name):
                builder.ExportInput(ctrl.GetInputPort(name), name)
        builder.ExportOutput(add.get_output_port(), "u")
        builder.ExportOutput(ctrl.GetOutputPort("diagnostics"), "diagnostics")
        builder.BuildInto(self)
        self.base = base
        self.model = base.model
        self.period = base.period
        self.diagnostics_layout = base.diagnostics_layout
        self.profiler = base.profiler

    def analysis_excluded_states(self) -> dict:
        """The base controller's (a diagram's own states are its subsystems')."""
        return {}

    def initial_bem_guess(self, context, q_u_guess):
        """Set the base controller's BEM warm start.

        Parameters
        ----------
        context : Context
            This diagram's context.
        q_u_guess : (m,) array_like
            Warm start.
        """
        self.base.initial_bem_guess(self.GetMutableSubsystemContext(self.base, context), q_u_guess)

    def use_exact_bem(self):
        """The base controller's exact BEM."""
        self.base.use_exact_bem()
