"""CEIC structure: level sizes, elimination order, gains, block elimination (docs/controllers.md#ceic)."""

from __future__ import annotations

import dataclasses
import math
from typing import Optional, Sequence

import numpy as np

from eic_drake.dynamics import DynamicsModel
from eic_drake.errors import ConfigurationError, PartitionError


def cascade_sizes(n: int, m: int) -> list:
    """Level sizes ``[n, n, …, n, z]`` (k + 2 levels, ``m = k n + z``, ``1 ≤ z ≤ n``).

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates (n < m).

    Raises
    ------
    PartitionError
        For ``n ≥ m`` (use the EIC family).
    """
    if n < 1 or m <= n:
        raise PartitionError(
            f"CEIC is for highly underactuated robots, n < m (here n = {n}, m = {m}): "
            "use the EIC family (EIC, NEIC, PEIC in eic_drake.controllers.eic) for n >= m")
    k = -(-m // n) - 1
    z = m - k * n
    return [n] * (k + 1) + [z]


def resolve_order(model: DynamicsModel, order: Optional[Sequence[str]]) -> np.ndarray:
    """Indices (controller coordinates) of the cascade order.

    ``order`` names either all N coordinates (the actuated ones first) or only the m
    unactuated ones; a name is a controller coordinate name (``theta2_abs``) or the plant
    joint it comes from (``theta2``). ``None`` or empty: the partition's order.

    Parameters
    ----------
    model : DynamicsModel
        The controller's model (its coordinate names).
    order : sequence of str, optional
        The elimination order.
    """
    c = model.coordinates
    n, N = model.n, model.n + model.m
    names = list(c.names)
    if not order:
        return np.arange(N)
    joints = [c.partition.joint_names[i] for i in c.partition.position_indices]

    def index(name):
        if name in names:
            return names.index(name)
        if name in joints:
            return joints.index(name)
        raise PartitionError(f"order: unknown coordinate '{name}' (coordinates: {', '.join(names)})")

    idx = [index(str(nm)) for nm in order]
    if len(set(idx)) != len(idx):
        raise PartitionError(f"order lists a coordinate twice: {list(order)}")
    if len(idx) == model.m:
        if any(i < n for i in idx):
            raise PartitionError(f"an order of {model.m} names must list the unactuated coordinates: {list(order)}")
        idx = list(range(n)) + idx
    elif len(idx) == N:
        if sorted(idx[:n]) != list(range(n)):
            raise PartitionError(
                f"order must start with the actuated coordinates ({', '.join(names[:n])}): {list(order)}")
    else:
        raise PartitionError(f"order must name all {N} coordinates or the {model.m} unactuated ones, got {len(idx)}")
    return np.array(idx, dtype=int)


@dataclasses.dataclass
class CascadeGains:
    """Gains of the cascade, ``a[i], b[i]`` for level ``i`` (a scalar is repeated on the level's diagonal).

    Parameters
    ----------
    a, b : sequence
        One entry per level (``k + 2`` of them), each a scalar or the level's size.
    """

    a: Sequence
    b: Sequence

    def vector(self, sizes) -> np.ndarray:
        """``[a; b]`` expanded to one entry per coordinate in cascade order (2N).

        Parameters
        ----------
        sizes : sequence of int
            Level sizes (:func:`cascade_sizes`).
        """
        L = len(sizes)
        out = {"a": [], "b": []}
        for key in ("a", "b"):
            values = list(getattr(self, key))
            if len(values) != L:
                raise ConfigurationError(
                    f"CEIC needs {L} gains {key}0..{key}{L - 1} (one per level), got {len(values)}")
            for i, (value, size) in enumerate(zip(values, sizes)):
                arr = np.atleast_1d(np.asarray(value, float))
                if arr.size == 1:
                    arr = np.full(size, arr[0])
                if arr.size != size:
                    raise ConfigurationError(f"gain {key}{i} needs 1 or {size} values, got {arr.size}")
                if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                    raise ConfigurationError(f"gain {key}{i} must be positive and finite, got {arr.tolist()}")
                out[key].append(arr)
        return np.concatenate(out["a"] + out["b"])


@dataclasses.dataclass
class Level:
    """Blocks of ``S^(i)``: ``D_aa, D_au, H_a, B_a`` (the last level: ``D^(k+1), ∅, H^(k+1), B^(k+1)``).

    Attributes
    ----------
    Daa : ndarray
        ``D_aa^(i)``, the level's pivot block.
    Dau : ndarray
        ``D_au^(i)``, its coupling to the deeper levels.
    Ha : ndarray
        ``H_a^(i)``.
    Ba : ndarray
        ``B_a^(i)``.
    """

    Daa: np.ndarray
    Dau: np.ndarray
    Ha: np.ndarray
    Ba: np.ndarray


def eliminate(D: np.ndarray, H: np.ndarray, B: np.ndarray, bounds, levels: Optional[int] = None) -> list:
    """Block elimination of ``[D | H | B]``: the levels' Schur complements (docs/controllers.md#ceic).

    Parameters
    ----------
    D : (N, N) array
        Mass matrix, cascade order.
    H : (N,) array
        Bias vector, cascade order.
    B : (N, n) array
        Input matrix, cascade order.
    bounds : list of (start, stop)
        Index range of each level.
    levels : int, optional
        How many levels to return (default all); the last one returned is not eliminated.

    Returns
    -------
    list of Level
        ``Level(D_aa^(i), D_au^(i), H_a^(i), B_a^(i))`` for ``i = 0 … levels−1``.
    """
    L = len(bounds) if levels is None else levels
    N = D.shape[0]
    A = np.empty((N, N + 1 + B.shape[1]))
    A[:, :N] = D
    A[:, N] = H
    A[:, N + 1:] = B
    out = []
    for i in range(L):
        s, e = bounds[i]
        if i == L - 1:
            out.append(Level(A[s:e, s:e], A[s:e, e:N], A[s:e, N], A[s:e, N + 1:]))
            break
        piv = A[s:e, s:e]
        if e - s == 1:
            A[e:, e:] -= np.outer(A[e:, s] / piv[0, 0], A[s, e:])
        else:
            A[e:, e:] -= A[e:, s:e] @ np.linalg.solve(piv, A[s:e, e:])
        out.append(Level(piv, A[s:e, e:N], A[s:e, N], A[s:e, N + 1:]))
    return out


def back_substitute(levels: list, bounds, rhs: np.ndarray) -> np.ndarray:
    """``D⁻¹ R`` through the eliminated levels, where ``rhs[i]`` is the level-``i`` block of ``R`` *after* elimination.

    ``rhs`` is given as a callable ``rhs(i, level) -> block``; returns the solution
    (N, ...) in cascade order. This is the paper's backward pass (eqs. 14–16).

    Parameters
    ----------
    levels : list of Level
        From :func:`eliminate`.
    bounds : list of (start, stop)
        Index range of each level.
    rhs : callable
        ``rhs(i, level) -> ndarray``: the level-``i`` block of the right-hand side.
    """
    N = bounds[-1][1]
    out = None
    for i in range(len(levels) - 1, -1, -1):
        s, e = bounds[i]
        lev = levels[i]
        r = rhs(i, lev)
        if out is None:
            out = np.zeros((N,) + np.shape(r)[1:])
        if e < N:
            r = r - lev.Dau @ out[e:]
        out[s:e] = r / lev.Daa[0, 0] if e - s == 1 else np.linalg.solve(lev.Daa, r)
    return out


def rank_report(Daa: np.ndarray, Ba: np.ndarray):
    """``(rank D_aa, cond₂ D_aa, rank B_a, σ_min B_a)`` of one level (paper §IV.B conditions).

    Parameters
    ----------
    Daa : ndarray
        The level's ``D_aa^(i)``.
    Ba : ndarray
        The level's ``B_a^(i)``.
    """
    if Daa.shape == (1, 1) and Ba.size == 1:
        d = abs(float(Daa[0, 0]))
        bm = abs(float(Ba.flat[0]))
        return (1.0 if d > 1e-12 else 0.0), (1.0 if d > 0 else math.inf), (1.0 if bm > 1e-12 else 0.0), bm
    sv = np.linalg.svd(Daa, compute_uv=False)
    bsv = np.linalg.svd(Ba, compute_uv=False)
    rd = float(np.sum(sv > 1e-12 * max(float(sv[0]), 1e-300)))
    rb = float(np.sum(bsv > 1e-12 * max(float(bsv[0]) if bsv.size else 0.0, 1e-300)))
    return rd, (float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf), rb, (float(bsv[-1]) if bsv.size else 0.0)

