"""``FastGpEstimator``: the GpEstimator's ports with one Python callback per control period.

See docs/gp-speed.md#one-callback. The :class:`~eic_drake.gp.estimator.GpEstimator` runs
five Python callbacks per new input (its cache entry and four output ports). This diagram
has the same input ``x`` and outputs ``mean``, ``variance``, ``variance_raw`` and
``far_from_data`` (same values): one Python ``LeafSystem`` output computes the
concatenation ``[μ; min(Σ, Σ_max); Σ; far]`` once per new input (Drake caches an output
port's value in the context until its input changes), and a C++ ``Demultiplexer`` splits
it into the four ports.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer

from .estimator import GpEstimator

_PORTS = ("mean", "variance", "variance_raw", "far_from_data")


class _GpPrediction(LeafSystem):
    """One output ``[μ; min(Σ, Σ_max); Σ; far]`` (4C) of the settings of a :class:`GpEstimator`."""

    def __init__(self, settings: GpEstimator):
        super().__init__()
        self._s = settings
        C = settings.gp.C
        self._C = C
        self._x = self.DeclareVectorInputPort("x", settings.gp.input_size)
        self.DeclareVectorOutputPort("prediction", 4 * C, self._calc,
                                     prerequisites_of_calc={self._x.ticket()})

    def _calc(self, context, output):
        s, C = self._s, self._C
        x = self._x.Eval(context)
        if np.all(np.isfinite(x)):
            mu, var = s.gp.mean_and_variance(x, s.include_noise)
        else:
            mu, var = np.full(C, np.nan), s.gp.variance_bound(s.include_noise)
        var = var * s._var_scale
        out = output.get_mutable_value()
        out[:C] = mu
        out[C:2 * C] = np.minimum(var, s.variance_limit)
        out[2 * C:3 * C] = var
        out[3 * C:] = var > s._far_level


class FastGpEstimator(Diagram):
    """GP prediction block ``x ↦ (μ, Σ clipped, Σ, far)`` with one Python callback per new input.

    Parameters are those of :class:`~eic_drake.gp.estimator.GpEstimator` (checked the same
    way; it is built once to hold them and is not part of the diagram).

    Parameters
    ----------
    gp : model
        A trained GP (``mean_and_variance``, ``variance_bound``, ``C``, ``input_size``).
    include_noise : bool
        Variance of a new measurement instead of the latent function's.
    variance_limit : (N,) array_like, optional
        Upper bound of the ``variance`` output per channel.
    far_fraction : float
        ``far_from_data`` threshold as a fraction of the prior variance bound.
    normalise : bool
        Normalised variance ``Σ̃`` (docs/gp.md#variance).
    """

    def __init__(self, gp, include_noise: bool = False, variance_limit=None, far_fraction: float = 0.5,
                 normalise: bool = False):
        super().__init__()
        settings = GpEstimator(gp, include_noise, variance_limit, far_fraction, normalise)
        self.gp = gp
        C = gp.C
        builder = DiagramBuilder()
        leaf = builder.AddNamedSystem("gp_prediction", _GpPrediction(settings))
        demux = builder.AddNamedSystem("gp_outputs", Demultiplexer([C] * 4))
        builder.Connect(leaf.get_output_port(0), demux.get_input_port(0))
        builder.ExportInput(leaf.get_input_port(0), "x")
        for k, name in enumerate(_PORTS):
            builder.ExportOutput(demux.get_output_port(k), name)
        builder.BuildInto(self)
