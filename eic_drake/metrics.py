"""Metrics of a run (the ``metrics.json`` contract of ``eic-drake run``).

- ``errors``: coordinate name → ``{mean, std}`` of ``|e|`` over the steady window,
  actuated coordinates against the reference, unactuated ones against the BEM (controller
  coordinates: for the leg the absolute link-3 angle, for the cart absolute link angles);
- ``steady_window``: start of that window (s); it ends at the end of the run (or where it
  diverged);
- ``effort``: ``∫ uᵀu dt`` of the applied (saturated) input, in the input's units² s;
- ``wall_s``, ``realtime_factor`` (simulated / wall seconds).
"""

from __future__ import annotations

import numpy as np


def steady_mask(t: np.ndarray, start: float) -> np.ndarray:
    """Samples at or after ``start``; all samples if the run ended before it.

    Parameters
    ----------
    t : (T,) ndarray
        Sample times (s).
    start : float
        Start of the window (s).

    Returns
    -------
    (T,) ndarray of bool
    """
    mask = t >= start - 1e-12
    return mask if mask.any() else np.ones_like(t, dtype=bool)


def error_stats(values: np.ndarray) -> dict:
    """``{mean, std}`` of ``|values|`` (NaN-free floats, ``None`` if empty).

    Parameters
    ----------
    values : array_like
        Errors; non-finite entries are dropped.
    """
    a = np.abs(np.asarray(values, float))
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"mean": None, "std": None}
    return {"mean": float(a.mean()), "std": float(a.std())}


def effort(t: np.ndarray, u: np.ndarray) -> float:
    """``∫ uᵀu dt`` by the rectangle rule (``u`` is held between samples).

    Parameters
    ----------
    t : (T,) ndarray
        Sample times (s).
    u : (T, n) array_like
        Applied inputs.

    Returns
    -------
    float
        In the input's units² s.
    """
    if len(t) < 2:
        return 0.0
    dt = np.diff(t)
    uu = np.sum(np.asarray(u)[:-1] ** 2, axis=1)
    return float(np.sum(uu * dt))
