"""Exact float forms of a coordinate change that only adds or subtracts coordinates (docs/controllers.md#lean-ceic).

The cascade evaluates its ``MultibodyPlant`` at ``q_p = P q_c`` and changes the plant's
``D_p, H_p`` to cascade order as ``D = Pᵀ D_p P``, ``H = Pᵀ H_p`` (numpy products). When
every entry of ``P`` is 0 or ±1 and every row and column of ``P`` has at most two nonzero
entries (absolute and relative link angles, permutations), each entry of those products
is a sum of at most two exact terms ``±a ± b``, which has one correctly rounded value
whatever the summation order. The same entries formed in Python floats are then *equal*
to the matrix products, bit for bit, at a fraction of their cost for small ``N``.
"""

from __future__ import annotations

from typing import Callable, NamedTuple, Optional

import numpy as np


class SignedMaps(NamedTuple):
    """The float forms of ``P`` (each a function of Python lists, returning lists).

    Attributes
    ----------
    positions : callable
        ``q_c -> P q_c``.
    state : callable
        ``(q_c, v_c) -> [P q_c; P v_c]``.
    mass : callable
        ``D_p (rows) -> (Pᵀ D_p) P`` (rows), the two products rounded as numpy rounds them.
    force : callable
        ``H_p -> Pᵀ H_p``.
    """

    positions: Callable
    state: Callable
    mass: Callable
    force: Callable


def _terms(vectors) -> Optional[list]:
    """``[(index, +1 or −1), …]`` of each vector's nonzero entries, or None if one is not 0/±1 or has more than two."""
    out = []
    for vec in vectors:
        nz = [(k, float(x)) for k, x in enumerate(vec) if x != 0.0]
        if len(nz) > 2 or any(x not in (1.0, -1.0) for _, x in nz):
            return None
        out.append([(k, x > 0) for k, x in nz])
    return out


def _combine(terms, operand: Callable[[int], str]) -> str:
    """The expression ``Σ ±operand(k)`` of one row's terms (``0.0`` for none), each operand parenthesised."""
    if not terms:
        return "0.0"
    parts = []
    for i, (k, positive) in enumerate(terms):
        sign = ("" if positive else "-") if i == 0 else (" + " if positive else " - ")
        parts.append(f"{sign}({operand(k)})")
    return "".join(parts)


def signed_maps(P: np.ndarray) -> Optional[SignedMaps]:
    """:class:`SignedMaps` of ``P`` when its products are exact sums of two terms, else None.

    The functions are compiled once from the pattern of ``P`` (no loops at run time). Each
    product entry keeps numpy's two roundings: ``(Pᵀ D_p)[i, l]`` first, then its
    combination by the columns of ``P``.

    Parameters
    ----------
    P : (N, N) ndarray
        ``q_plant = P q_cascade``.
    """
    P = np.asarray(P, float)
    rows, cols = _terms(P), _terms(P.T)
    if rows is None or cols is None:
        return None
    N = P.shape[0]
    pos = [_combine(t, lambda k: f"q[{k}]") for t in rows]
    vel = [_combine(t, lambda k: f"v[{k}]") for t in rows]
    mass = ["[" + ", ".join(_combine(cols[j], lambda l, i=i: _combine(cols[i], lambda k, l=l: f"M[{k}][{l}]"))
                            for j in range(N)) + "]" for i in range(N)]
    force = [_combine(t, lambda k: f"h[{k}]") for t in cols]
    source = (f"(lambda q: [{', '.join(pos)}], lambda q, v: [{', '.join(pos + vel)}], "
              f"lambda M: [{', '.join(mass)}], lambda h: [{', '.join(force)}])")
    return SignedMaps(*eval(source, {"__builtins__": {}}))  # noqa: S307 (source built above from indices only)
