"""Gaussian-process residual models for the EIC family (docs/gp.md; paper 000 sections 3–4).

- :mod:`~eic_drake.gp.regression`: :class:`GpResidual` (per-channel ARD GPs, fast numpy
  prediction, ``.npz`` files) and :func:`fit_gp` (maximum marginal likelihood, scikit-learn);
- :mod:`~eic_drake.gp.data`: data collection on the simulated robot with the reality gap
  under an exciting LQR, targets ``H^e = B u − D̄ q̈ − H̄``;
- :mod:`~eic_drake.gp.estimator`: the :class:`GpEstimator` LeafSystem (``μ``, ``Σ``);
- :mod:`~eic_drake.gp.training`: train, report held-out errors, cache.

``CorrectedDynamics(nominal, gp)`` (:mod:`eic_drake.dynamics`) is the GP-enhanced model.
"""

from .data import DataSettings, collect, default_settings, residual_targets
from .estimator import GpEstimator, gp_extra
from .fit import fit_gp, log_marginal_likelihood
from .regression import GpResidual
from .training import TrainResult, cached_model, train

__all__ = ["GpResidual", "fit_gp", "log_marginal_likelihood", "GpEstimator", "gp_extra", "DataSettings",
           "collect", "default_settings", "residual_targets", "train", "cached_model", "TrainResult"]
