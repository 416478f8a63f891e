"""``GpEstimator``: the GP's predicted residual mean and variance as a Drake system (docs/gp.md).

Input ``x = [q̂; q̂̇; q̂̈]`` (the state estimator's output, plant coordinates, 3N); outputs
``mean`` ``μ(x)`` and ``variance`` ``Σ(x)`` (N each, one per generalized coordinate, plant
order, units of the residual ``H^e`` and its square). Both outputs read one cache entry
that depends on the input port only, so the prediction is computed once per new input:
the input comes from the discrete state estimator, so that is once per control sample,
when the controller (or a logger) first evaluates an output; in between, the value is
reused. The variance drives the EIC controller's adaptive gains
``k̂_p1 = k_p1 + k_n1 Σ_a`` … ``k̂_d2 = k_d2 + k_n4 Σ_u`` (paper eq. 16, 18).

Normalised variance (``normalise``, the default of the GP experiments): ``Σ̃_i = Σ_i / σ²_i``
with ``σ²_i`` the channel's prior signal variance (:meth:`GpResidual.variance_bound`; the
:class:`~eic_drake.gp.structured.StructuredGp` divides by the prior variance at the query
itself), so ``Σ̃ = 0`` on the training data and ``→ 1`` far from it: the scale on which the
paper's ``k_n`` (50, 10, 500, 200) act (docs/gp.md#variance); a channel whose correction is
switched off (``active`` false) reports 0.

A non-finite input gives ``mean = NaN`` and ``variance`` = the prior bound ``σ_f² + ϑ²``
(paper eq. 19: the most uncertain the GP can be), never an exception inside a simulation.

:func:`gp_extra` returns the ``extra`` callback of
:func:`~eic_drake.closed_loop.build_closed_loop` that adds a ``GpEstimator`` fed by the
state estimator, wires its ``variance`` to the controller's ``variance`` input (when the
controller has one) and logs ``gp_mean``, ``gp_variance`` and the estimated acceleration
``a_est``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer
from pydrake.systems.primitives import Multiplexer

from ..errors import ConfigurationError
from .estimator_fast import FastGpEstimator
from .regression import GpResidual


class GpEstimator(LeafSystem):
    """GP prediction block: ``x = [q; q̇; q̈] ↦ (μ(x), Σ(x))``.

    Parameters
    ----------
    gp : GpResidual
        A trained model with ``C = N`` outputs on queries of ``3N`` entries.
    include_noise : bool
        Report the variance of a new measurement (``+ ϑ²``) instead of the latent
        function's (default, see :meth:`GpResidual.mean_and_variance`).
    variance_limit : (N,) array_like, optional
        Upper bound of the ``variance`` output per channel (raw units): with
        ``k̂ = k + k_n Σ`` it is the gain bound ``λ(k̂) ≤ k_i3, k_i4`` that paper 000 section
        4.1 requires. ``variance_raw`` is the unclipped value.
    normalise : bool
        Divide the variance by the channel's prior signal variance (``Σ̃ ∈ [0, 1]``).
    far_fraction : float
        ``far_from_data`` flags a channel (1.0) whose unclipped ``Σ`` exceeds this fraction
        of its prior variance bound (:meth:`GpResidual.variance_bound`): the query is far
        from the training data and ``μ`` has fallen back towards the prior mean.

    Raises
    ------
    ConfigurationError
        If the model's input size is not three times its output size.
    """

    def __init__(self, gp: GpResidual, include_noise: bool = False, variance_limit=None,
                 far_fraction: float = 0.5, normalise: bool = False):
        super().__init__()
        self.normalise = bool(normalise)
        if gp.input_size != 3 * gp.C:
            raise ConfigurationError(f"GpEstimator needs a GP on x = [q; v; a] (3N entries for N outputs), "
                                     f"got {gp.input_size} entries and {gp.C} outputs")
        self.gp = gp
        self.include_noise = bool(include_noise)
        C = gp.C
        limit = np.full(C, np.inf) if variance_limit is None else \
            np.broadcast_to(np.asarray(variance_limit, float), (C,)).copy()
        if np.any(~(limit > 0)):
            raise ConfigurationError(f"variance_limit must be positive, got {limit.tolist()}")
        self.variance_limit = limit
        if not (0 < far_fraction <= 1):
            raise ConfigurationError(f"far_fraction must be in (0, 1], got {far_fraction}")
        bound = np.asarray(gp.variance_bound(self.include_noise), float)
        active = np.asarray(getattr(gp, "active", np.ones(C, bool)), float)
        # normalised: Σ / σ², and 0 where the channel's correction is not used (the nominal row
        # is then the model, which carries no GP uncertainty; docs/gp.md#variance)
        self._var_scale = active / bound if self.normalise else np.ones(C)
        self._far_level = float(far_fraction) * bound * self._var_scale
        self._x_port = self.DeclareVectorInputPort("x", gp.input_size)
        self._cache = self.DeclareCacheEntry(
            "GP mean and variance",
            ValueProducer(allocate=lambda: AbstractValue.Make(BasicVector(2 * C)), calc=self._predict),
            prerequisites_of_calc={self._x_port.ticket()})
        ticket = {self._cache.ticket()}
        self.DeclareVectorOutputPort("mean", C, self._calc_mean, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("variance", C, self._calc_variance, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("variance_raw", C, self._calc_variance_raw, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("far_from_data", C, self._calc_far, prerequisites_of_calc=ticket)

    def _predict(self, context, value):
        x = self._x_port.Eval(context)
        if np.all(np.isfinite(x)):
            mu, var = self.gp.mean_and_variance(x, self.include_noise)
        else:
            mu, var = np.full(self.gp.C, np.nan), self.gp.variance_bound(self.include_noise)
        value.get_mutable_value().SetFromVector(np.concatenate([mu, var * self._var_scale]))

    def _calc_mean(self, context, output):
        output.SetFromVector(self._cache.Eval(context).value()[:self.gp.C])

    def _calc_variance(self, context, output):
        output.SetFromVector(np.minimum(self._cache.Eval(context).value()[self.gp.C:], self.variance_limit))

    def _calc_variance_raw(self, context, output):
        output.SetFromVector(self._cache.Eval(context).value()[self.gp.C:])

    def _calc_far(self, context, output):
        var = self._cache.Eval(context).value()[self.gp.C:]
        output.SetFromVector((var > self._far_level).astype(float))


def gp_extra(gp: GpResidual, wire_variance: bool = True, log_acceleration: bool = True, variance_limit=None,
             include_noise: bool = False, normalise: bool = False, one_callback: bool = True):
    """An ``extra`` callback for :func:`~eic_drake.closed_loop.build_closed_loop`.

    Adds ``[estimated_state; estimated_acceleration] → GpEstimator``, connects its
    ``variance`` to the controller's ``variance`` input when ``wire_variance`` and the
    controller has that port, and returns the log ports ``gp_mean``, ``gp_variance`` (as
    fed to the gains, clipped at ``variance_limit``), ``gp_variance_raw``, ``gp_far`` (the
    ``far_from_data`` flags; counted in ``metrics.json`` as ``gp_far_samples``) and
    ``a_est``.

    Parameters
    ----------
    gp : GpResidual
        The trained model.
    wire_variance : bool
        Feed the variance to the controller's ``variance`` input (variance-adaptive gains).
    log_acceleration : bool
        Also log the estimator's acceleration as ``a_est``.
    variance_limit : (N,) array_like, optional
        Clip of the ``variance`` output (see :class:`GpEstimator`).
    include_noise : bool
        Variance of a new measurement instead of the latent function's.
    normalise : bool
        Normalised variance (see :class:`GpEstimator`).
    one_callback : bool
        Use :class:`~eic_drake.gp.estimator_fast.FastGpEstimator` (same ports and values, one
        Python callback per new input; docs/gp-speed.md#one-callback) instead of the
        :class:`GpEstimator` leaf.

    Returns
    -------
    callable
        ``extra(builder, handles) -> {"log_ports": ..., "gp_estimator": block}``.
    """

    def extra(builder, handles):
        estimator = handles["estimator"]
        controller = handles["controller"]
        N = gp.C
        mux = builder.AddNamedSystem("gp_input", Multiplexer([2 * N, N]))
        builder.Connect(estimator.GetOutputPort("estimated_state"), mux.get_input_port(0))
        builder.Connect(estimator.GetOutputPort("estimated_acceleration"), mux.get_input_port(1))
        block = GpEstimator(gp, include_noise, variance_limit, normalise=normalise)
        if one_callback:
            block = FastGpEstimator(block)
        block = builder.AddNamedSystem("gp_estimator", block)
        builder.Connect(mux.get_output_port(0), block.GetInputPort("x"))
        if wire_variance and controller.HasInputPort("variance"):
            builder.Connect(block.GetOutputPort("variance"), controller.GetInputPort("variance"))
        ports = {"gp_mean": block.GetOutputPort("mean"), "gp_variance": block.GetOutputPort("variance"),
                 "gp_variance_raw": block.GetOutputPort("variance_raw"),
                 "gp_far": block.GetOutputPort("far_from_data")}
        if log_acceleration:
            ports["a_est"] = estimator.GetOutputPort("estimated_acceleration")
        return {"log_ports": ports, "gp_estimator": block}

    return extra


def acceleration_extra(builder, handles):
    """``extra`` callback logging the state estimator's acceleration as ``a_est``.

    Parameters
    ----------
    builder : DiagramBuilder
        The closed loop's builder.
    handles : dict
        Blocks of the loop (``estimator`` is used).
    """
    return {"log_ports": {"a_est": handles["estimator"].GetOutputPort("estimated_acceleration")}}
