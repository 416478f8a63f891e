"""The string tables of the package: experiments and run hooks, loaded on demand.

Each entry is ``"module:attribute"`` and is imported with :mod:`importlib` the first time
it is asked for, so importing the library never imports an experiment module (the
``eic_drake.diagrams`` package builds on the library, not the other way round). Adding
an experiment is one module under ``diagrams/`` with an :class:`~eic_drake.experiment.Experiment`
object plus one line in :data:`EXPERIMENTS` (see docs/architecture.md#registry).
"""

from __future__ import annotations

import importlib

from .errors import ConfigurationError

#: Experiment name -> ``"module:attribute"`` of its :class:`~eic_drake.experiment.Experiment`.
EXPERIMENTS = {
    "furuta-eic": "eic_drake.diagrams.furuta:furuta_eic",
    "furuta-lqr": "eic_drake.diagrams.furuta:furuta_lqr",
    "leg3-eic": "eic_drake.diagrams.leg3:leg3_eic",
    "leg3-peic": "eic_drake.diagrams.leg3:leg3_peic",
    "leg3-neic": "eic_drake.diagrams.leg3:leg3_neic",
    "furuta-eic-gp": "eic_drake.diagrams.gp:furuta_eic_gp",
    "leg3-peic-gp": "eic_drake.diagrams.gp:leg3_peic_gp",
    "leg3-neic-gp": "eic_drake.diagrams.gp:leg3_neic_gp",
    "cart3-ceic": "eic_drake.diagrams.cart3:cart3_ceic",
    "cart3-ceic-tuned": "eic_drake.diagrams.cart3:cart3_ceic_tuned",
    "cart3-eic": "eic_drake.diagrams.cart3:cart3_eic",
    "cart3-lqr": "eic_drake.diagrams.cart3:cart3_lqr",
    "cart3-ceic-gp": "eic_drake.diagrams.cart3:cart3_ceic_gp",
    "cart3-ceic-id": "eic_drake.diagrams.cart3:cart3_ceic_id",
    "leg3-lqr": "eic_drake.diagrams.baselines:leg3_lqr",
    "furuta-tvlqr": "eic_drake.diagrams.baselines:furuta_tvlqr",
    "leg3-tvlqr": "eic_drake.diagrams.baselines:leg3_tvlqr",
    "cart3-tvlqr": "eic_drake.diagrams.baselines:cart3_tvlqr",
    "eic": "eic_drake.diagrams.generic:generic_eic",
    "peic": "eic_drake.diagrams.generic:generic_peic",
    "neic": "eic_drake.diagrams.generic:generic_neic",
    "ceic": "eic_drake.diagrams.generic:generic_ceic",
}

#: ``hook(result) -> dict`` merged into every run's ``metrics.json`` (in this order).
METRICS_HOOKS = [
    "eic_drake.analysis.lyapunov:lyapunov_metrics",
    "eic_drake.analysis.bound:bound_metrics",
    "eic_drake.analysis.model_error:model_error_metrics",
    "eic_drake.analysis.orbit_bound:orbit_metrics",
]

#: ``hook(result, out_dir) -> [paths]`` writing more plots for every saved run.
PLOT_HOOKS = [
    "eic_drake.analysis.lyapunov:plot_lyapunov",
]


def load(entry: str):
    """The object named by ``"module:attribute"`` (imports the module).

    Parameters
    ----------
    entry : str
        ``"package.module:attribute"``.

    Returns
    -------
    object
        ``getattr(importlib.import_module(module), attribute)``.

    Raises
    ------
    ConfigurationError
        When the entry is malformed or the module or attribute does not exist.
    """
    module_name, sep, attribute = entry.partition(":")
    if not sep or not module_name or not attribute:
        raise ConfigurationError(f"registry entry '{entry}' is not 'module:attribute'")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ConfigurationError(f"registry entry '{entry}': module '{exc.name}' not found") from None
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise ConfigurationError(f"registry entry '{entry}': '{module_name}' has no '{attribute}' "
                                 "(an optional part may be missing)") from None
