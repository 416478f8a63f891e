"""The papers' experiments, assembled from eic_drake's blocks (one module per platform).

Importing this package registers every experiment with :mod:`eic_drake.experiment`;
``eic-drake list`` shows them.
"""

from . import furuta, leg3  # noqa: F401
from . import gp  # noqa: F401  (after furuta and leg3: builds on their scenarios)
from . import cart3  # noqa: F401
from . import generic  # noqa: F401  (eic, peic, neic, ceic on any robot)

__all__ = ["furuta", "leg3", "gp", "cart3", "generic"]
