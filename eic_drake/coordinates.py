"""Constant coordinate changes between plant and controller coordinates (docs/conventions.md#absolute-and-relative-coordinates).

Models are defined on the plant's generalized coordinates ``q_p``. A constant change
``q_p = J q'`` (e.g. the leg's absolute link-3 angle, or the cart's absolute link angles) and
the partition ordering give ``q = T q_p`` with ``T = P J⁻¹``; then ``D = T⁻ᵀ D_p T⁻¹`` and
``H = T⁻ᵀ H_p``. The change must keep ``B = [I; 0]``; :class:`Coordinates` checks it.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .errors import ModelError, PartitionError
from .robots import Partition

class Coordinates:
    """Constant map between plant coordinates and controller coordinates, ``q = T q_p``.

    Parameters
    ----------
    partition : Partition
        The plant's partition (joint order, actuated flags).
    coordinate_change : (N, N) array_like, optional
        ``J`` in ``q_p = J q'`` (plant joint order). Default identity.
    names : sequence of str, optional
        Names of the primed coordinates in plant joint order (default: joint names).
    """

    def __init__(self, partition: Partition, coordinate_change=None, names: Optional[Sequence[str]] = None):
        size = len(partition.joint_names)
        J = np.eye(size) if coordinate_change is None else np.asarray(coordinate_change, float)
        if J.shape != (size, size):
            raise ModelError(f"coordinate change must be {size}x{size}, got {J.shape}")
        if not np.all(np.isfinite(J)) or abs(np.linalg.det(J)) < 1e-9:
            raise ModelError("coordinate change J is singular or not finite")
        names = tuple(partition.joint_names) if names is None else tuple(names)
        if len(names) != size:
            raise ModelError(f"coordinate change needs {size} coordinate names, got {len(names)}")
        P = partition.permutation()
        self.partition = partition
        self.J = J
        self.T = P @ np.linalg.inv(J)
        self.T_inv = J @ P.T
        self.n = partition.n
        self.m = partition.m
        order = [int(i) for i in partition.position_indices]
        self.names = tuple(names[i] for i in order)
        # The actuated generalized forces must stay B = [I; 0] in controller coordinates.
        B = self.T_inv.T @ partition.actuation_matrix()
        top, bottom = B[: self.n], B[self.n:]
        if np.max(np.abs(bottom), initial=0.0) > 1e-12 or not np.allclose(np.abs(top) @ np.ones(self.n), 1.0) \
                or not np.allclose(top @ top.T, np.eye(self.n)) or np.any(top < -1e-12):
            raise ModelError(
                "the coordinate change does not keep B = [I; 0]: the actuated coordinates "
                "must stay the actuated joints (change only the unactuated ones)")
        #: u_plant = input_order @ u (plant actuation-input order from partition order)
        self.input_order = np.round(top.T).astype(float)
        self._is_permutation = bool(np.allclose(self.T, P))
        self._is_identity = bool(np.allclose(self.T, np.eye(size)))
        self._perm = np.asarray(partition.position_indices)

    @property
    def actuated_names(self):
        return self.names[: self.n]

    @property
    def unactuated_names(self):
        return self.names[self.n:]

    def to_model(self, q_p):
        """Controller coordinates of plant positions (or velocities, accelerations).

        Parameters
        ----------
        q_p : (N,) array_like
            Plant-coordinate vector (plant joint order).
        """
        if self._is_identity:
            return np.asarray(q_p, float)
        q_p = np.asarray(q_p)
        return q_p[self._perm] if self._is_permutation else self.T @ q_p

    def to_plant(self, q):
        """Plant coordinates of controller coordinates.

        Parameters
        ----------
        q : (N,) array_like
            Controller-coordinate vector (partition order).
        """
        if self._is_identity:
            return np.asarray(q, float)
        q = np.asarray(q)
        if self._is_permutation:
            out = np.empty_like(q, dtype=float)
            out[self._perm] = q
            return out
        return self.T_inv @ q

    def force_to_model(self, tau_p):
        """Generalized force in controller coordinates, ``T⁻ᵀ τ_p``.

        Parameters
        ----------
        tau_p : (N,) ndarray
            Generalized force in plant coordinates.
        """
        if self._is_identity:
            return tau_p
        if self._is_permutation:
            return tau_p[self._perm]
        return self.T_inv.T @ tau_p

    def transform(self, D_p, H_p):
        """``(T⁻ᵀ D_p T⁻¹, T⁻ᵀ H_p)``.

        Parameters
        ----------
        D_p : (N, N) ndarray
            Mass matrix in plant coordinates.
        H_p : (N,) ndarray
            Bias vector in plant coordinates.
        """
        if self._is_identity:
            return D_p, H_p
        if self._is_permutation:
            p = self._perm
            return D_p[p][:, p], H_p[p]
        Ti = self.T_inv
        return Ti.T @ D_p @ Ti, Ti.T @ H_p


def absolute_angle_change(partition: Partition, chains: dict) -> np.ndarray:
    """Coordinate change ``J`` (``q_p = J q'``) making chained relative joints absolute.

    Parameters
    ----------
    partition : Partition
        Plant partition (joint order).
    chains : dict
        ``{joint: parent_joint}``: the primed coordinate of ``joint`` is the sum of its own
        relative angle and its parent's primed coordinate, ``φ_j = φ_parent + θ_j``; so
        ``θ_j = φ_j − φ_parent``.
    """
    names = list(partition.joint_names)
    J = np.eye(len(names))
    for joint, parent in chains.items():
        for nm in (joint, parent):
            if nm not in names:
                raise PartitionError(f"unknown joint '{nm}' in coordinate change")
        J[names.index(joint), names.index(parent)] = -1.0
    return J
