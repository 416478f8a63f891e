"""Gains and the three choices of the actuated acceleration of the EIC family (docs/controllers.md#the-eic-family).

:class:`EicChoice`, :class:`NeicChoice` and :class:`PeicChoice` pick ``q̈_a*`` so that the
unactuated rows (U) ``D_ua q̈_a* + D_uu v_u^int + H_u = 0`` hold; ``choose`` works on arrays
(any m), ``choose_row`` on floats (m = 1, the lean path).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ..errors import ConfigurationError, PartitionError
from ..numerics import damped_divide, damped_row_solve, damped_solve

@dataclasses.dataclass
class EicGains:
    """Constant gains (diagonal; a scalar is repeated on the diagonal).

    Attributes
    ----------
    kp1, kd1 : float or sequence of float
        Tracking gains (n values or one), ``v_ext = q̈_a^d − k_p1 e_a − k_d1 ė_a``.
    kp2, kd2 : float or sequence of float
        Balance gains (m values or one), ``v_u^int = q̈_u^e − k_p2 e_u − k_d2 ė_u``.
    """

    kp1: float | Sequence[float] = 10.0
    kd1: float | Sequence[float] = 3.0
    kp2: float | Sequence[float] = 1000.0
    kd2: float | Sequence[float] = 100.0

    def arrays(self, n: int, m: int):
        """``(kp1, kd1, kp2, kd2)`` as arrays of length n, n, m, m; checks they are positive.

        Parameters
        ----------
        n, m : int
            Actuated and unactuated coordinates.
        """
        out = []
        for name, size in (("kp1", n), ("kd1", n), ("kp2", m), ("kd2", m)):
            value = np.atleast_1d(np.asarray(getattr(self, name), float))
            if value.size == 1:
                value = np.full(size, value[0])
            if value.size != size:
                raise ConfigurationError(f"gain {name} needs 1 or {size} values, got {value.size}")
            if not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise ConfigurationError(f"gain {name} must be positive and finite, got {value.tolist()}")
            out.append(value)
        return tuple(out)


@dataclasses.dataclass
class VarianceGains:
    """Variance-adaptive gain coefficients ``k_n1 .. k_n4`` (docs/controllers.md#variance-adaptive-gains).

    Attributes
    ----------
    kn1, kn2 : float
        ``k̂_p1 = k_p1 + k_n1 Σ_a``, ``k̂_d1 = k_d1 + k_n2 Σ_a``.
    kn3, kn4 : float
        ``k̂_p2 = k_p2 + k_n3 Σ_u``, ``k̂_d2 = k_d2 + k_n4 Σ_u``.
    """

    kn1: float = 0.0
    kn2: float = 0.0
    kn3: float = 0.0
    kn4: float = 0.0

    def validate(self):
        """Check the coefficients are finite and non-negative; returns ``self``."""
        for name in ("kn1", "kn2", "kn3", "kn4"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigurationError(f"variance gain {name} must be finite and >= 0, got {value}")
        return self


def null_space_basis(A: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``V_n`` (n × (n−m)) of ``ker A`` for a full-row-rank wide ``A``.

    Parameters
    ----------
    A : (m, n) ndarray
        A wide matrix of full row rank.
    """
    m, n = A.shape
    if n == m:
        return np.zeros((n, 0))
    if m == 1 and n == 2:
        a = A[0]
        norm = np.hypot(a[0], a[1])
        return (np.array([[a[1]], [-a[0]]]) / norm) if norm > 0 else np.array([[1.0], [0.0]])
    _, _, Vt = np.linalg.svd(A)
    return Vt[m:].T


class AccelerationChoice:
    """How an EIC-family controller chooses ``q̈_a*`` so that (U) holds (docs/controllers.md#the-eic-family)."""

    name = "choice"
    #: EIC's least-squares demonstration mode for n < m (EicChoice only).
    underactuated = False

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        """``(q̈_a*, σ_min, damped)``: the actuated acceleration that satisfies (U).

        Parameters
        ----------
        Dua : (m, n) ndarray
            ``D_ua`` at the current state.
        Duu : (m, m) ndarray
            ``D_uu``.
        Hu : (m,) ndarray
            ``H_u``.
        v_u : (m,) ndarray
            Balance acceleration ``v_u^int``.
        v_ext : (n,) ndarray
            Tracking acceleration ``v_ext``.
        Vn : (n, n − m) ndarray
            Orthonormal basis of ``ker D_ua`` (used by NEIC).
        tol : float
            Absolute threshold on ``σ_min`` below which the inverse is damped.

        Returns
        -------
        qdd_a : (n,) ndarray
        sigma_min : float
            Smallest singular value of the inverted block.
        damped : bool
            Whether the damped inverse was used.
        """
        raise NotImplementedError

    def choose_row(self, dua, duu, hu, v_u, v_ext, vn, tol):
        """:meth:`choose` for one unactuated coordinate (m = 1) in floats: the same operations.

        Parameters
        ----------
        dua : list of float
            The row ``D_ua`` (n entries).
        duu, hu, v_u : float
            ``D_uu``, ``H_u``, ``v_u^int``.
        v_ext : list of float
            Tracking acceleration (n).
        vn : list of float or None
            The unit vector spanning ``ker D_ua`` for n = 2 (NEIC), else None.
        tol : float
            Damping threshold on ``σ_min``.

        Returns
        -------
        qdd_a : list of float
        sigma_min : float
        damped : bool
        """
        raise NotImplementedError


class EicChoice(AccelerationChoice):
    """EIC: minimum-norm solution of (U); no motion in ``ker D_ua`` is commanded (Lemma 1).

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates.
    allow_underactuated : bool
        Accept ``n < m`` (least-squares inverse of the tall ``D_ua``, paper 001 eq. 4), only
        to demonstrate that EIC fails there; otherwise ``n < m`` raises :class:`PartitionError`.
    """

    name = "eic"

    def __init__(self, n: int, m: int, allow_underactuated: bool = False):
        if n < m and not allow_underactuated:
            raise PartitionError(
                f"EIC-family controllers need n >= m (here n = {n}, m = {m}): use CEIC "
                "(eic_drake.controllers.ceic.CeicController)")
        #: n < m opt-in, only to demonstrate EIC's failure (paper 001 eq. 4): least-squares
        #: (left) inverse of the tall D_ua; (U) then holds only in the range of D_ua.
        self.underactuated = n < m

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        if self.underactuated:
            sol, _, rank, sv = np.linalg.lstsq(Dua, -(Hu + Duu @ v_u), rcond=None)
            return sol, float(sv[-1]), bool(rank < Dua.shape[1])
        x, sigma, damped = damped_solve(Dua, Hu + Duu @ v_u, tol)
        return -x, sigma, damped

    def choose_row(self, dua, duu, hu, v_u, v_ext, vn, tol):
        rhs = hu + duu * v_u
        if len(dua) == 1:
            x, sigma, damped = damped_divide(dua[0], rhs, tol)
            return [-x], sigma, damped
        x, sigma, damped = damped_row_solve(dua, rhs, tol)
        return [-v for v in x], sigma, damped


class NeicChoice(EicChoice):
    """NEIC: EIC plus tracking in the null space, ``+ α V_n V_nᵀ v_ext``.

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates (n ≥ m).
    alpha : float
        Weight ``α > 0`` of the null-space tracking term.
    """

    name = "neic"

    def __init__(self, n: int, m: int, alpha: float):
        super().__init__(n, m)
        if not np.isfinite(alpha) or alpha <= 0:
            raise ConfigurationError(f"NEIC needs alpha > 0, got {alpha}")
        self.alpha = float(alpha)

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        qdd, sigma, damped = super().choose(Dua, Duu, Hu, v_u, v_ext, Vn, tol)
        return qdd + self.alpha * (Vn @ (Vn.T @ v_ext)), sigma, damped

    def choose_row(self, dua, duu, hu, v_u, v_ext, vn, tol):
        qdd, sigma, damped = super().choose_row(dua, duu, hu, v_u, v_ext, vn, tol)
        if vn is None:
            return qdd, sigma, damped
        p = sum(a * b for a, b in zip(vn, v_ext))
        return [q + self.alpha * (a * p) for q, a in zip(qdd, vn)], sigma, damped


class PeicChoice(AccelerationChoice):
    """PEIC: ``q_aa`` tracks, the m joints ``q_au`` solve (U).

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates (n ≥ m).
    actuated_names : sequence of str
        Names of the actuated coordinates (partition order).
    q_au : sequence of str
        The m actuated coordinates that balance.
    """

    name = "peic"

    def __init__(self, n: int, m: int, actuated_names: Sequence[str], q_au: Sequence[str]):
        if n < m:
            raise PartitionError(f"PEIC needs n >= m (here n = {n}, m = {m}): use CEIC")
        q_au = list(q_au)
        for nm in q_au:
            if nm not in actuated_names:
                raise PartitionError(
                    f"q_au joint '{nm}' is not an actuated joint (actuated: {', '.join(actuated_names)})")
        if len(q_au) != m or len(set(q_au)) != m:
            raise PartitionError(f"q_au must name exactly m = {m} distinct actuated joints, got {q_au}")
        self.au = np.array([list(actuated_names).index(nm) for nm in q_au])
        self.aa = np.array([i for i in range(n) if i not in set(self.au.tolist())], dtype=int)

    def choose(self, Dua, Duu, Hu, v_u, v_ext, Vn, tol):
        Du = Dua[:, self.au]
        qdd = v_ext.copy()
        rhs = Hu + Dua[:, self.aa] @ v_ext[self.aa] + Duu @ v_u
        if Du.shape == (1, 1):
            x, sigma, damped = damped_divide(float(Du[0, 0]), rhs, tol)
        else:
            x, sigma, damped = damped_solve(Du, rhs, tol)
        qdd[self.au] = -x
        return qdd, sigma, damped

    def choose_row(self, dua, duu, hu, v_u, v_ext, vn, tol):
        au = int(self.au[0])
        rhs = hu
        for i in self.aa.tolist():
            rhs = rhs + dua[i] * v_ext[i]
        rhs = rhs + duu * v_u
        x, sigma, damped = damped_divide(dua[au], rhs, tol)
        qdd = list(v_ext)
        qdd[au] = -x
        return qdd, sigma, damped
