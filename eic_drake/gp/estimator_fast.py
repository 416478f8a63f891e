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

_PORTS = ("mean", "variance", "variance_raw", "far_from_data")


class _GpPrediction(LeafSystem):
    """One output ``[μ; min(Σ, Σ_max); Σ; far]`` (4C) from the settings of a ``GpEstimator``."""

    def __init__(self, settings):
        super().__init__()
        self._s = settings
        C = settings.gp.C
        self._C = C
        self._x = self.DeclareVectorInputPort("x", settings.gp.input_size)
        self._scale = np.asarray(settings._var_scale, float).tolist()
        self._limit = np.asarray(settings.variance_limit, float).tolist()
        self._far = np.broadcast_to(np.asarray(settings._far_level, float), (C,)).tolist()
        self.DeclareVectorOutputPort("prediction", 4 * C, self._calc,
                                     prerequisites_of_calc={self._x.ticket()})

    def _calc(self, context, output):
        s, C = self._s, self._C
        x = self._x.Eval(context)
        if np.isfinite(x).all():
            mu, var = s.gp.mean_and_variance(x, s.include_noise)
        else:
            mu, var = np.full(C, np.nan), s.gp.variance_bound(s.include_noise)
        # [μ; min(Σ, Σ_max); Σ; Σ > far] in floats: the same products, minima and comparisons
        # (Σ_max is finite and positive, so min() answers as np.minimum, NaN included)
        var = [a * b for a, b in zip(var.tolist(), self._scale)]
        output.get_mutable_value()[:] = (mu.tolist() + [min(a, b) for a, b in zip(var, self._limit)] + var
                                         + [float(a > b) for a, b in zip(var, self._far)])


class FastGpEstimator(Diagram):
    """GP prediction block ``x ↦ (μ, Σ clipped, Σ, far)`` with one Python callback per new input.

    Built from a :class:`~eic_drake.gp.estimator.GpEstimator`, which holds (and has checked)
    the model and the settings; that leaf is not part of this diagram.

    Parameters
    ----------
    settings : GpEstimator
        The model and its settings (``gp``, ``include_noise``, ``variance_limit``, the
        normalisation and the ``far_from_data`` level).
    """

    def __init__(self, settings):
        super().__init__()
        gp = settings.gp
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
