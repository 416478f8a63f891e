"""The papers' experiments, assembled from eic_drake's blocks (one module per platform).

Installed as ``eic_drake.diagrams`` (the source folder is the top-level ``diagrams/``).
Each module defines :class:`~eic_drake.experiment.Experiment` objects; the string table
:data:`eic_drake.registry.EXPERIMENTS` names them, and a module is imported only when
one of its experiments is asked for (``eic-drake list`` shows them all). Importing this
package imports none of its modules.
"""

__all__ = ["furuta", "leg3", "gp", "cart3"]
