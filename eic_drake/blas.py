"""One BLAS thread for repeatable GP runs (docs/simulation.md#repeatability).

Imports nothing but ``os``, so it can run before numpy is loaded, which is when OpenBLAS
reads these variables.
"""

from __future__ import annotations

import os

#: The thread-count variables of OpenBLAS, OpenMP and MKL.
VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def pin_one_thread() -> None:
    """Set each of :data:`VARIABLES` to 1 unless it is set already (a user's value wins).

    Effective only before numpy is first imported; processes started afterwards (the
    command line's workers) inherit it.
    """
    for var in VARIABLES:
        os.environ.setdefault(var, "1")
