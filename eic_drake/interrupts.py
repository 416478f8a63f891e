"""SIGINT and SIGTERM on the command line (see docs/errors.md#interrupts).

The command line installs :func:`handler` for both signals. The first signal raises
``KeyboardInterrupt``: a simulation in progress stops with status ``interrupted`` and
keeps its log, and the command writes what it has. A verb that would go on to another
simulation (``faults``, ``reproduce``, ``train``'s data runs) is stopped there:
:func:`raise_if_pending`, called as each simulation starts, raises again. A second
signal while the command is finishing exits the process at once (code 130).

Outside the command line nothing is installed and nothing is pending: a library user's
Ctrl-C is Python's own.
"""

from __future__ import annotations

import os
import signal

_STATE = {"count": 0, "installed": False}


def handler(signum, frame):
    """Signal handler: count the signal; the first raises ``KeyboardInterrupt``, a second exits.

    Parameters
    ----------
    signum : int
        The signal.
    frame : frame
        Python's current frame (unused).
    """
    _STATE["count"] += 1
    if _STATE["count"] > 1:
        os.write(2, b"eic-drake: interrupted again: exiting now\n")
        os._exit(130)
    raise KeyboardInterrupt(f"signal {signum}")


def install() -> dict:
    """Install :func:`handler` for SIGINT and SIGTERM (main thread); return the previous handlers."""
    _STATE["count"] = 0
    _STATE["installed"] = True
    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def restore(previous: dict):
    """Put back the handlers :func:`install` replaced and forget any pending interrupt.

    Parameters
    ----------
    previous : dict
        What :func:`install` returned.
    """
    for sig, old in previous.items():
        signal.signal(sig, old)
    _STATE["installed"] = False
    _STATE["count"] = 0


def pending() -> bool:
    """Whether the command line received SIGINT or SIGTERM during the current command."""
    return _STATE["installed"] and _STATE["count"] > 0


def raise_if_pending():
    """Raise ``KeyboardInterrupt`` if the current command was interrupted (start of a simulation)."""
    if pending():
        raise KeyboardInterrupt("interrupted before this simulation")
