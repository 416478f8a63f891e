"""SIGINT and SIGTERM on the command line (see docs/errors.md#interrupts).

The command line installs :func:`handler` for both signals. The first signal raises
``KeyboardInterrupt``: a simulation in progress stops with status ``interrupted`` and
keeps its log, and the command writes what it has. A verb that would go on to another
simulation (``faults``, ``reproduce``, ``train``'s data runs) is stopped there:
:func:`raise_if_pending`, called as each simulation starts, raises again. A second
signal while the command is finishing exits the process at once (code 130).

Outside the command line a library user's Ctrl-C is Python's own; for the length of one
simulation :func:`recorded` also counts it, so that the run's monitor stops the run even when
the ``KeyboardInterrupt`` is lost on its way through Drake's C++.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading

_STATE = {"count": 0, "installed": False, "recording": False}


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


@contextlib.contextmanager
def recorded():
    """For one simulation: Python's own SIGINT handler also counts the signal (:func:`pending`).

    Only in the main thread, only over Python's default handler and only when the command
    line's :func:`handler` is not installed (that one counts already); a caller's own handler
    is left alone. The handler it puts in place still raises ``KeyboardInterrupt``.
    """
    wrap = (not _STATE["installed"] and threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    previous = None
    if wrap:
        def counting(signum, frame):
            _STATE["count"] += 1
            raise KeyboardInterrupt

        previous = signal.signal(signal.SIGINT, counting)
        _STATE["recording"] = True
    try:
        yield
    finally:
        if wrap:
            signal.signal(signal.SIGINT, previous)
            _STATE["recording"], _STATE["count"] = False, 0


def pending() -> bool:
    """Whether SIGINT or SIGTERM arrived during the current command (or :func:`recorded` run)."""
    return (_STATE["installed"] or _STATE["recording"]) and _STATE["count"] > 0


def raise_if_pending():
    """Raise ``KeyboardInterrupt`` if the current command was interrupted (start of a simulation)."""
    if pending():
        raise KeyboardInterrupt("interrupted before this simulation")
