"""eic-drake: EIC-family balance controllers (EIC, PEIC, NEIC, CEIC, GP-enhanced) as Drake systems.

The package is a block library (``eic_drake.controllers``, ``eic_drake.gp``, the sensor,
estimator, motor and reference blocks) plus the papers' experiments
(``eic_drake.diagrams``, registered by name in :mod:`eic_drake.registry`). Importing
``eic_drake`` imports nothing else: every sub-module is loaded when it is used. The
layout is described in docs/architecture.md.
"""

#: The package version (the single source: pyproject reads it from here).
__version__ = "0.1.0"

__all__ = ["__version__"]
