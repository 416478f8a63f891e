"""The controller contract: ports, named diagnostics, analysis exclusions, owned plant context, profiler.

Every controller of the library is a :class:`ControllerBase` (a ``LeafSystem``) or, for a
diagram that wraps one, a :class:`ControllerContract`. The closed loop, the metrics, the
linearisation and the commands use only what is declared here; nothing probes a
controller's attributes. See docs/controllers.md#the-controller-contract.

Ports (fixed)
    inputs ``estimated_state`` ``[q; q̇]`` (plant order, 2N), ``reference``
    ``[q_a^d; q̇_a^d; q̈_a^d]`` (partition order, 3n), optionally ``estimated_acceleration``
    (N) and ``variance`` (N); outputs ``u`` (plant actuation order, n, held between samples)
    and ``diagnostics`` (:class:`DiagnosticsLayout`).
Discrete state
    group ``u``, group ``diagnostics``, group ``memory`` (warm starts, histories). The
    diagnostics and the memory are excluded from the analysis by default; a controller whose
    memory carries dynamics (a filter) lists those entries in :meth:`ControllerBase.dynamic_memory`.
Timing
    The wall-clock time of a step is never in the state or a port: a :class:`StepProfiler`
    records it outside the context, so two runs with the same seed log identical arrays.
Plant context
    A controller whose model is a ``MultibodyPlant`` evaluates it in a plant context that
    lives in a cache entry of the controller's own context (as Drake's
    ``InverseDynamics`` does): :meth:`ControllerBase.plant_context`.
"""

from __future__ import annotations

import math
import re
import time
from typing import Optional, Sequence

import numpy as np
from pydrake.common.containers import namedview
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from ..dynamics import DynamicsModel, MultibodyDynamics
from ..errors import ConfigurationError, SignalError
from .autodiff import AutoDiffModel, ControllerTwin, autodiff_converter


class DiagnosticsLayout:
    """Named fields of a ``diagnostics`` vector.

    A field is a name and either ``None`` (one scalar entry named ``name``) or a list of
    labels (entries named ``name[label]``). The flat names are what ``log.npz`` stores as
    ``diagnostics_names``.

    Parameters
    ----------
    fields : sequence of (str, sequence of str or None)
        The fields in order.
    """

    def __init__(self, fields: Sequence[tuple]):
        self.fields = []
        self._slices = {}
        names = []
        for name, labels in fields:
            if name in self._slices:
                raise ConfigurationError(f"diagnostics field '{name}' declared twice")
            start = len(names)
            if labels is None:
                names.append(name)
            else:
                names.extend(f"{name}[{lab}]" for lab in labels)
            self._slices[name] = slice(start, len(names))
            self.fields.append(name)
        self.names = tuple(names)
        self.size = len(names)
        self.View = namedview("Diagnostics", [re.sub(r"\W", "_", nm).strip("_") or "x" for nm in names]) \
            if len(set(re.sub(r"\W", "_", nm) for nm in names)) == len(names) else None

    def has(self, field: str) -> bool:
        """Whether a field is declared.

        Parameters
        ----------
        field : str
            Field name (e.g. ``"q_bem"``).
        """
        return field in self._slices

    def slice(self, field: str) -> slice:
        """The entries of a field.

        Parameters
        ----------
        field : str
            A declared field.
        """
        if field not in self._slices:
            raise ConfigurationError(f"unknown diagnostics field '{field}' (fields: {', '.join(self.fields)})")
        return self._slices[field]

    def columns(self, field: str) -> list:
        """Indices of a field's entries (empty if the field is not declared).

        Parameters
        ----------
        field : str
            Field name.
        """
        s = self._slices.get(field)
        return [] if s is None else list(range(s.start, s.stop))

    def index(self, name: str) -> int:
        """Index of a flat entry name (``"bem_converged"``, ``"q_bem[theta2]"``).

        Parameters
        ----------
        name : str
            A flat name.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigurationError(f"unknown diagnostic '{name}'") from None


class StepProfiler:
    """Wall-clock time of each controller step, kept outside the context (measurement only).

    Parameters
    ----------
    enabled : bool
        Record steps (two ``perf_counter`` calls a step when on).
    """

    def __init__(self, enabled: bool = True):
        self.enabled = bool(enabled)
        self.samples = []

    def reset(self):
        """Forget the recorded steps."""
        self.samples = []

    def summary(self) -> Optional[dict]:
        """``{median, p95}`` in µs of the recorded steps after the first, or ``None``."""
        if len(self.samples) < 2:
            return None
        a = np.asarray(self.samples[1:]) * 1e6
        return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95))}


class ControllerContract:
    """What every controller (leaf or diagram) gives its users.

    Attributes expected from subclasses: ``model`` (:class:`~eic_drake.dynamics.DynamicsModel`),
    ``period`` (s), ``diagnostics_layout`` (:class:`DiagnosticsLayout`), ``profiler``
    (:class:`StepProfiler`).
    """

    model: DynamicsModel
    period: float
    diagnostics_layout: DiagnosticsLayout
    profiler: StepProfiler

    @property
    def diagnostics_names(self) -> tuple:
        """Flat names of the ``diagnostics`` entries."""
        return self.diagnostics_layout.names

    def diagnostic(self, name: str) -> int:
        """Index of a named diagnostic (:meth:`DiagnosticsLayout.index`).

        Parameters
        ----------
        name : str
            A flat diagnostics name.
        """
        return self.diagnostics_layout.index(name)

    def analysis_excluded_states(self) -> dict:
        """``{discrete group: [indices]}`` that are not dynamics (none by default)."""
        return {}

    def initial_bem_guess(self, context, q_u_guess):
        """Set the BEM warm start in a context (controllers without a BEM ignore it).

        Parameters
        ----------
        context : Context
            This system's context.
        q_u_guess : (m,) array_like
            Warm start (unactuated controller coordinates).
        """

    def use_exact_bem(self):
        """Solve BEMs to ~1e-11 (for clean finite differences in the analysis); no-op without a BEM."""

    # -- AutoDiffXd (docs/bounds.md#drake-linearize) -------------------------------------
    def ToAutoDiffXd(self):
        """This controller on ``AutoDiffXd``: its :class:`~eic_drake.controllers.autodiff.ControllerTwin`.

        (From Python; a ``Diagram`` holding the controller converts it through the same
        converter from C++.)
        """
        from pydrake.autodiffutils import AutoDiffXd
        if not self.get_system_scalar_converter().IsConvertible[AutoDiffXd, float]():
            raise ConfigurationError(f"{type(self).__name__} does not convert to AutoDiffXd")
        twin = ControllerTwin(self)
        twin._HandlePostConstructionScalarConversion[float](self)
        return twin

    def state_groups(self) -> tuple:
        """``(u group, diagnostics group)``: the discrete groups behind the ``u`` and ``diagnostics`` outputs."""
        raise NotImplementedError

    def autodiff_scratch(self):
        """The scratch evaluator of :meth:`autodiff_law` (the model's plant on ``AutoDiffXd``)."""
        return AutoDiffModel(self.model)

    def autodiff_law(self, admodel, t, x, ref, acc, memory):
        """``u`` (plant actuation order) on ``AutoDiffXd`` from the inputs (the :class:`ControllerTwin`'s update).

        Parameters
        ----------
        admodel : AutoDiffModel
            :meth:`autodiff_scratch`.
        t : float or AutoDiffXd
            Time of the update.
        x : (2N,) ndarray of AutoDiffXd
            ``estimated_state``.
        ref : (3n,) ndarray of AutoDiffXd
            ``reference``.
        acc : ndarray of AutoDiffXd or None
            ``estimated_acceleration``.
        memory : list of ndarray
            Float values of every discrete group before the update.
        """
        raise ConfigurationError(f"{type(self).__name__} has no AutoDiffXd law (the Drake linearisation "
                                 "covers the EIC family and the LQR)")


class ControllerBase(ControllerContract, LeafSystem):
    """Base ``LeafSystem`` of the library's controllers: the contract's ports, state groups and step.

    A subclass calls ``super().__init__`` with its layout and memory size and implements
    :meth:`step`. See docs/controllers.md#the-controller-contract and
    docs/controllers.md#an-example-controller.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model.
    rate : float
        Control rate (Hz); the update is periodic with offset 0.
    diagnostics : DiagnosticsLayout
        The diagnostics fields.
    memory_size : int
        Entries of the ``memory`` group.
    acceleration_input : bool
        Declare ``estimated_acceleration`` (N).
    variance_input : bool
        Declare ``variance`` (N).
    initial_u : (n,) array_like, optional
        Initial (held) input, plant actuation order (default zeros).
    """

    def __init__(self, model: DynamicsModel, rate: float, diagnostics: DiagnosticsLayout, memory_size: int = 0,
                 acceleration_input: bool = True, variance_input: bool = False, initial_u=None):
        LeafSystem.__init__(self, autodiff_converter(ControllerTwin))  # ToAutoDiffXd: docs/bounds.md#drake-linearize
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        self.model = model
        n, m = model.n, model.m
        self.n, self.m, self.N = n, m, n + m
        self.period = 1.0 / rate
        self.diagnostics_layout = diagnostics
        self.profiler = StepProfiler()
        N = self.N
        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * N)
        self._ref_port = self.DeclareVectorInputPort("reference", 3 * n)
        self._acc_port = self.DeclareVectorInputPort("estimated_acceleration", N) if acceleration_input else None
        self._var_port = self.DeclareVectorInputPort("variance", N) if variance_input else None
        self._u_index = self.DeclareDiscreteState(np.zeros(n) if initial_u is None else np.asarray(initial_u, float))
        self._diag_index = self.DeclareDiscreteState(diagnostics.size)
        self.memory_size = int(memory_size)
        self._mem_index = self.DeclareDiscreteState(np.zeros(self.memory_size)) if self.memory_size else None
        self.DeclareStateOutputPort("u", self._u_index)
        self.DeclareStateOutputPort("diagnostics", self._diag_index)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._discrete_update)
        self._plant_entry = None
        if isinstance(model, MultibodyDynamics) and model.plain:
            proto = AbstractValue.Make(model.plant.CreateDefaultContext())
            self._plant_entry = self.DeclareCacheEntry(
                description="controller's plant context (scratch: every evaluation sets q, v first)",
                value_producer=ValueProducer(allocate=proto.Clone, calc=lambda context, value: None),
                prerequisites_of_calc={self.nothing_ticket()})

    # -- contract ------------------------------------------------------------------------
    def plant_context(self, context):
        """The plant context this controller evaluates its ``MultibodyPlant`` model in (a cache entry of ``context``).

        Parameters
        ----------
        context : Context
            This system's context.
        """
        if self._plant_entry is None:
            raise ConfigurationError(f"the model '{self.model.name}' is not a MultibodyPlant model")
        return self._plant_entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()

    def state_groups(self) -> tuple:
        """``(u group, diagnostics group)`` of this controller's context."""
        return int(self._u_index), int(self._diag_index)

    def dynamic_memory(self) -> list:
        """Indices of the ``memory`` group that are dynamics (kept by the analysis); none by default."""
        return []

    def analysis_excluded_states(self) -> dict:
        """Diagnostics and memory (except :meth:`dynamic_memory`) are not dynamics."""
        out = {int(self._diag_index): list(range(self.diagnostics_layout.size))}
        if self._mem_index is not None:
            keep = set(self.dynamic_memory())
            out[int(self._mem_index)] = [i for i in range(self.memory_size) if i not in keep]
        return out

    def memory(self, context) -> np.ndarray:
        """A copy of the ``memory`` group of a context.

        Parameters
        ----------
        context : Context
            This system's context.
        """
        return context.get_discrete_state(self._mem_index).CopyToVector()

    def set_memory(self, context, value):
        """Write the ``memory`` group of a context.

        Parameters
        ----------
        context : Context
            This system's context.
        value : (memory_size,) array_like
            The new memory.
        """
        context.get_mutable_discrete_state(self._mem_index).SetFromVector(np.asarray(value, float))

    # -- the step ------------------------------------------------------------------------
    def step(self, context, x, ref, acc, var, u, diagnostics, memory):
        """One control step: read the inputs, write ``u``, ``diagnostics`` and ``memory`` in place.

        ``u`` and ``memory`` hold the previous values on entry (``u`` in plant actuation order).

        Parameters
        ----------
        context : Context
            This system's context (parameters, plant context cache).
        x : (2N,) ndarray
            ``estimated_state`` (finite; read once).
        ref : (3n,) ndarray
            ``reference``.
        acc : (N,) ndarray or None
            ``estimated_acceleration`` when declared and connected.
        var : (N,) ndarray or None
            ``variance`` when declared.
        u : (n,) ndarray
            Output, written in place.
        diagnostics : ndarray
            Output, written in place (:attr:`diagnostics_layout`).
        memory : ndarray
            Memory, read and written in place.
        """
        raise NotImplementedError

    def _discrete_update(self, context, discrete_state):
        x = self._state_port.Eval(context)
        if not math.isfinite(float(x @ x)):
            raise SignalError(f"{self.get_name()}: estimated_state is not finite at t = {context.get_time():g} s "
                              f"({np.asarray(x).tolist()})")
        ref = self._ref_port.Eval(context)
        acc = self._acc_port.Eval(context) if (self._acc_port is not None and self.model.uses_acceleration
                                               and self._acc_port.HasValue(context)) else None
        var = self._var_port.Eval(context) if self._var_port is not None else None
        # numpy views of the groups (one binding call each: DiscreteValues.get_mutable_value)
        u = discrete_state.get_mutable_value(self._u_index)
        diag = discrete_state.get_mutable_value(self._diag_index)
        mem = discrete_state.get_mutable_value(self._mem_index) if self._mem_index is not None else None
        if self.profiler.enabled:
            start = time.perf_counter()
            self.step(context, x, ref, acc, var, u, diag, mem)
            self.profiler.samples.append(time.perf_counter() - start)
        else:
            self.step(context, x, ref, acc, var, u, diag, mem)
