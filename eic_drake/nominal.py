"""The papers' nominal models (paper 000 sections 6.1-6.2; SPEC.md section 4).

Each factory returns a :class:`~eic_drake.dynamics.NominalDynamics` on a robot's
partition, checked against conditions C1–C2. The functions take plant coordinates
(joint order of the URDF, relative angles); a coordinate change, if given, is applied
on top (``D̄' = Jᵀ D̄ J``, ``H̄' = Jᵀ H̄``).
"""

from __future__ import annotations

import numpy as np

from .dynamics import ActuatorMap, NominalDynamics
from .errors import ConfigurationError
from .robots import Partition


def furuta_sn1_D(q):
    """``S^n1``: ``D̄ = [[5, −2 c2], [−2 c2, 2]] / 100`` (input in volts).

    Parameters
    ----------
    q : (N,) array_like
        Plant joint positions (rad).
    """
    c2 = np.cos(q[1])
    return np.array([[5.0, -2.0 * c2], [-2.0 * c2, 2.0]]) / 100.0


def furuta_sn1_H(q, v):
    """``S^n1``: ``H̄ = [0; −s2]``.

    Parameters
    ----------
    q : (N,) array_like
        Plant joint positions (rad).
    v : (N,) array_like
        Plant joint velocities (rad/s).
    """
    return np.array([0.0, -np.sin(q[1])])


def furuta_sn2_D(q):
    """``S^n2``: constant ``D̄ = [[2, 1], [1, 2]] / 100``.

    Parameters
    ----------
    q : (N,) array_like
        Plant joint positions (rad).
    """
    return np.array([[2.0, 1.0], [1.0, 2.0]]) / 100.0


def furuta_sn2_H(q, v):
    """``S^n2``: ``H̄ = 0``.

    Parameters
    ----------
    q : (N,) array_like
        Plant joint positions (rad).
    v : (N,) array_like
        Plant joint velocities (rad/s).
    """
    return np.zeros(2)


def leg3_D(q):
    """3-link nominal ``D̄`` (paper 000 section 6.2), relative angles.

    Parameters
    ----------
    q : (N,) array_like
        Plant joint positions (rad).
    """
    c2, c3, c23 = np.cos(q[1]), np.cos(q[2]), np.cos(q[1] - q[2])
    return np.array([[0.15, 0.025 * c2, 0.025 * c3],
                     [0.025 * c2, 0.15, 0.05 * c23],
                     [0.025 * c3, 0.05 * c23, 0.1]])


def leg3_H(q, v):
    """3-link nominal ``H̄ = [0; 0.2 c2; 0.1 s3]``.

    Parameters
    ----------
    q : (N,) array_like
        Plant joint positions (rad).
    v : (N,) array_like
        Plant joint velocities (rad/s).
    """
    return np.array([0.0, 0.2 * np.cos(q[1]), 0.1 * np.sin(q[2])])


#: name -> (D̄, H̄, unit of u). Which robot a model is written for is in that robot's
#: description file (``nominal_models``, docs/robots.md#schema), not here.
NOMINAL_FUNCTIONS = {
    "n1": (furuta_sn1_D, furuta_sn1_H, "V"),
    "n2": (furuta_sn2_D, furuta_sn2_H, "V"),
    "leg3": (leg3_D, leg3_H, "N m"),
}


def nominal_applies(name: str, robot: str, description: str = "") -> bool:
    """Whether nominal model ``name`` is written for ``robot`` (its description's ``nominal_models``).

    Parameters
    ----------
    name : str
        Nominal model name.
    robot : str
        Shipped name, robot file or ``package://`` URL.
    description : str
        Explicit description file.
    """
    from .robot_description import nominal_models_of

    return name in nominal_models_of(robot, description)


def _shipped_platform(name: str) -> str:
    from .robot_description import nominal_models_of
    from .robots import SHIPPED_ROBOTS

    return next((robot for robot in SHIPPED_ROBOTS if name in nominal_models_of(robot)), "")


#: Compatibility view (name -> (platform, D̄, H̄, unit)) for code that still compares the
#: platform with a robot name; the platform is read from the shipped description files.
#: New code: :func:`nominal_applies`.
NOMINAL_MODELS = {name: (_shipped_platform(name), *fns) for name, fns in NOMINAL_FUNCTIONS.items()}


def nominal_model(name: str, partition: Partition, coordinate_change=None, coordinate_names=None) -> NominalDynamics:
    """Build a paper nominal model by name (``n1``, ``n2`` for the Furuta, ``leg3``).

    Parameters
    ----------
    name : str
        ``n1``, ``n2`` or ``leg3`` (:data:`NOMINAL_MODELS`).
    partition : Partition
        The robot's partition.
    coordinate_change : (N, N) array_like, optional
        ``J`` in ``q_p = J q'`` (e.g. the leg's absolute link-3 angle).
    coordinate_names : sequence of str, optional
        Names of the primed coordinates.

    Returns
    -------
    NominalDynamics

    Raises
    ------
    ModelError
        If the functions violate C1–C2 on this partition.
    KeyError
        Never: unknown names raise :class:`~eic_drake.errors.ConfigurationError`.
    """

    if name not in NOMINAL_MODELS:
        raise ConfigurationError(f"unknown nominal model '{name}': use one of {', '.join(NOMINAL_MODELS)}")
    _, D_fn, H_fn, unit = NOMINAL_MODELS[name]
    return NominalDynamics(partition, D_fn, H_fn, coordinate_change, coordinate_names,
                           actuator=ActuatorMap.identity(partition.n, unit), name=f"nominal {name}")
