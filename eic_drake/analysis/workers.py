"""Worker processes of a Monte Carlo pool that never outlive their parent (docs/errors.md#interrupts).

The default pool's workers ignore Ctrl-C (the parent handles it and stops them with
:func:`stop_pool`) and watch their parent: a worker whose parent has gone, even killed
with SIGKILL, exits by itself instead of lingering as an orphan.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor

_ERRORS = (OSError, ValueError, AttributeError, AssertionError)


def worker_init(parent_pid: int):
    """Initializer of a pool worker: ignore SIGINT, default SIGTERM, exit when the parent is gone.

    Parameters
    ----------
    parent_pid : int
        The pid of the process that started the pool.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, name="eic-drake-parent-watch", daemon=True).start()


def stop_pool(executor: ProcessPoolExecutor, timeout: float = 5.0):
    """Stop a process pool now: cancel queued tasks, terminate its workers, wait for them.

    Parameters
    ----------
    executor : ProcessPoolExecutor
        The pool.
    timeout : float
        Seconds to wait for each worker after SIGTERM before SIGKILL.
    """
    procs = list((getattr(executor, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(*_ERRORS):
            p.terminate()
    executor.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(*_ERRORS):
            p.join(timeout)
            if p.is_alive():
                p.kill()
                p.join(timeout)
