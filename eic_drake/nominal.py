"""The papers' nominal models in the robots' joint conventions (see docs/gp.md#conventions).

Paper 000 prints its nominal models (sections 6.1–6.2) in the authors' joint conventions.
A :class:`JointConvention` maps them onto a URDF: ``q_paper = S q_robot + o`` with ``S``
a signed permutation (axis signs) or a relative/absolute change whose actuated rows are
signed unit rows, and ``o`` zero offsets. The model in the robot's coordinates is

    D̄'(q) = Sᵀ D̄(S q + o) S,   H̄'(q, q̇) = Sᵀ H̄(S q + o, S q̇),

and, because ``Sᵀ B = B diag(s_a)``, its input is ``u_robot = s_a ⊙ u_paper`` in the same
unit (volts for the Furuta, N m for the leg). Names:

- ``n1``, ``n2``, ``leg3``: the converted models (what the experiments use);
- ``n1-literal``, ``n2-literal``, ``leg3-literal``: the printed formulas read in the
  URDF's coordinates unchanged (for comparison);
- ``leg3_riser``: the paper's recipe applied to the shipped leg by hand.

:func:`nominal_model` is the one lookup (name -> :class:`~eic_drake.dynamics.NominalDynamics`);
:func:`nominal_report` gives C1–C3 and ``ρ(I − D⁻¹ D̄)`` over the operating region.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from .dynamics import ActuatorMap, NominalDynamics
from .errors import ConfigurationError
from .robots import Partition


# ----------------------------------------------------------------------------- printed formulas

def furuta_sn1_D(q):
    """``S^n1``: ``D̄ = [[5, −2 c2], [−2 c2, 2]] / 100`` (input in volts).

    Parameters
    ----------
    q : (N,) array_like
        Joint positions (rad).
    """
    c2 = np.cos(q[1])
    return np.array([[5.0, -2.0 * c2], [-2.0 * c2, 2.0]]) / 100.0


def furuta_sn1_H(q, v):
    """``S^n1``: ``H̄ = [0; −s2]``.

    Parameters
    ----------
    q : (N,) array_like
        Joint positions (rad).
    v : (N,) array_like
        Joint velocities (rad/s).
    """
    return np.array([0.0, -np.sin(q[1])])


def furuta_sn2_D(q):
    """``S^n2``: constant ``D̄ = [[2, 1], [1, 2]] / 100``.

    Parameters
    ----------
    q : (N,) array_like
        Joint positions (rad).
    """
    return np.array([[2.0, 1.0], [1.0, 2.0]]) / 100.0


def furuta_sn2_H(q, v):
    """``S^n2``: ``H̄ = 0``.

    Parameters
    ----------
    q : (N,) array_like
        Joint positions (rad).
    v : (N,) array_like
        Joint velocities (rad/s).
    """
    return np.zeros(2)


def leg3_D(q):
    """3-link nominal ``D̄`` as printed (paper 000 section 6.2), relative angles.

    Parameters
    ----------
    q : (N,) array_like
        Joint positions (rad).
    """
    c2, c3, c23 = np.cos(q[1]), np.cos(q[2]), np.cos(q[1] - q[2])
    return np.array([[0.15, 0.025 * c2, 0.025 * c3],
                     [0.025 * c2, 0.15, 0.05 * c23],
                     [0.025 * c3, 0.05 * c23, 0.1]])


def leg3_H(q, v):
    """3-link nominal ``H̄ = [0; 0.2 c2; 0.1 s3]`` as printed.

    Parameters
    ----------
    q : (N,) array_like
        Joint positions (rad).
    v : (N,) array_like
        Joint velocities (rad/s).
    """
    return np.array([0.0, 0.2 * np.cos(q[1]), 0.1 * np.sin(q[2])])


def leg3_riser_D(q):
    """``D̄`` for the shipped leg (riser) URDF by the paper's recipe, the URDF's signs.

    ``[[0.05, −0.005 c2, −0.0025 c23], [−0.005 c2, 0.07, 0.015 c3], [−0.0025 c23, 0.015 c3, 0.008]]``
    (relative angles).

    Parameters
    ----------
    q : (3,) array_like
        Joint positions (rad).
    """
    c2, c3, c23 = np.cos(q[1]), np.cos(q[2]), np.cos(q[1] + q[2])
    return np.array([[0.05, -0.005 * c2, -0.0025 * c23],
                     [-0.005 * c2, 0.07, 0.015 * c3],
                     [-0.0025 * c23, 0.015 * c3, 0.008]])


def leg3_riser_H(q, v):
    """``H̄ = [0; 2 c2; −0.35 s23]`` (gravity of links 2–3 and of link 3, rounded).

    Parameters
    ----------
    q : (3,) array_like
        Joint positions (rad).
    v : (3,) array_like
        Joint velocities (rad/s; unused).
    """
    return np.array([0.0, 2.0 * np.cos(q[1]), -0.35 * np.sin(q[1] + q[2])])


# ----------------------------------------------------------------------------- conventions

@dataclasses.dataclass(frozen=True)
class JointConvention:
    """``q_paper = S q_robot + o``: how a paper's joint angles read on a URDF.

    Attributes
    ----------
    S : tuple of tuple of float
        ``N × N`` map (axis signs; a relative/absolute change as a triangular matrix).
    offset : tuple of float
        Zero offsets ``o`` (rad).
    reason : str
        Why this map (the evidence in the paper and the URDF).
    """

    S: tuple
    offset: tuple
    reason: str

    def matrix(self) -> np.ndarray:
        """``S`` as an array."""
        return np.asarray(self.S, float)

    def convert(self, D_fn: Callable, H_fn: Callable):
        """``(D̄', H̄')`` in the robot's coordinates (module docstring).

        Parameters
        ----------
        D_fn, H_fn : callable
            The printed ``D̄(q)``, ``H̄(q, q̇)`` in the paper's coordinates.
        """
        S = self.matrix()
        o = np.asarray(self.offset, float)
        if np.allclose(S, np.eye(len(o))) and not np.any(o):
            return D_fn, H_fn

        def D(q):
            return S.T @ np.asarray(D_fn(S @ np.asarray(q, float) + o), float) @ S

        def H(q, v):
            return S.T @ np.asarray(H_fn(S @ np.asarray(q, float) + o, S @ np.asarray(v, float)), float)

        D.__doc__ = f"Converted D̄ ({self.reason})."
        H.__doc__ = f"Converted H̄ ({self.reason})."
        return D, H


IDENTITY2 = ((1.0, 0.0), (0.0, 1.0))

#: Maps of each printed model onto the shipped URDFs (docs/gp.md#conventions).
CONVENTIONS = {
    "n1": JointConvention(IDENTITY2, (0.0, 0.0),
                          "appendix B1's conventions are the URDF's: θ2 = 0 upright, D_au = −0.5 C m_p l_p l_r c2 "
                          "< 0, gravity −s2; S^n1 has both signs"),
    "n2": JointConvention(((1.0, 0.0), (0.0, -1.0)), (0.0, 0.0),
                          "the printed coupling +0.01 has the opposite sign of appendix B1 and of S^n1 at the "
                          "upright: S^n2 is read with the pendulum angle counted the other way (H̄ = 0 is "
                          "unchanged by the flip)"),
    "leg3": JointConvention(((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)), (0.0, 0.0, np.pi),
                            "H̄3 = 0.1 s3 restores in every axis sign, so θ3 is counted from the opposite "
                            "direction (offset π); the signs then follow from the URDF at the upright: "
                            "D12 < 0, D13 < 0, D23 > 0 and the gravity load +c2 on θ2, which fix "
                            "s = (−1, +1, −1) (θ1 and θ3 axes reversed)"),
}

_PRINTED = {
    "n1": ("furuta", furuta_sn1_D, furuta_sn1_H, "V"),
    "n2": ("furuta", furuta_sn2_D, furuta_sn2_H, "V"),
    "leg3": ("leg3", leg3_D, leg3_H, "N m"),
}


def _table():
    out = {}
    for name, (platform, D, H, unit) in _PRINTED.items():
        Dc, Hc = CONVENTIONS[name].convert(D, H)
        out[name] = (platform, Dc, Hc, unit)
    for name, (platform, D, H, unit) in _PRINTED.items():
        out[f"{name}-literal"] = (platform, D, H, unit)
    out["leg3_riser"] = ("leg3", leg3_riser_D, leg3_riser_H, "N m")
    return out


#: name -> (platform, D̄, H̄, unit of u); the converted, literal and hand-built models.
NOMINAL_MODELS = _table()


def nominal_functions(name: str):
    """``(platform, D̄, H̄, unit)`` of a nominal model by name (the one lookup).

    Parameters
    ----------
    name : str
        A key of :data:`NOMINAL_MODELS`.

    Raises
    ------
    ConfigurationError
        For an unknown name.
    """
    if name not in NOMINAL_MODELS:
        raise ConfigurationError(f"unknown nominal model '{name}': use one of {', '.join(NOMINAL_MODELS)}")
    return NOMINAL_MODELS[name]


def nominal_model(name: str, partition: Partition, coordinate_change=None, coordinate_names=None) -> NominalDynamics:
    """Build a nominal model by name, in the robot's conventions (checked against C1–C2).

    Parameters
    ----------
    name : str
        A key of :data:`NOMINAL_MODELS` (``n1``, ``n2``, ``leg3``, their ``-literal``
        versions, ``leg3_riser``).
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
    ConfigurationError
        For an unknown name.
    ModelError
        If the functions violate C1–C2 on this partition.
    """
    _, D_fn, H_fn, unit = nominal_functions(name)
    return NominalDynamics(partition, D_fn, H_fn, coordinate_change, coordinate_names,
                           actuator=ActuatorMap.identity(partition.n, unit), name=f"nominal {name}")


# ----------------------------------------------------------------------------- report

def operating_samples(n: int, m: int, samples: int = 200, seed: int = 0, actuated: float = 1.0,
                      unactuated: float = 0.3) -> np.ndarray:
    """Seeded positions (controller coordinates) of the operating region.

    Uniform in ``±actuated`` rad on ``q_a`` and ``±unactuated`` rad on ``q_u`` around the
    upright (``q = 0``); the first sample is the upright.

    Parameters
    ----------
    n, m : int
        Actuated and unactuated coordinates.
    samples : int
        Number of positions.
    seed : int
        Seed of the draw.
    actuated, unactuated : float
        Half-widths (rad).
    """
    rng = np.random.default_rng([int(seed), 2024])
    Q = np.hstack([rng.uniform(-actuated, actuated, (samples, n)), rng.uniform(-unactuated, unactuated, (samples, m))])
    Q[0] = 0.0
    return Q


def nominal_report(nominal, physical, samples: int = 200, seed: int = 0) -> dict:
    """C1–C3 and ``ρ(I − D⁻¹ D̄)`` of a nominal model against the robot's model.

    ``D`` is the physical model's mass matrix in the nominal's input unit (divided by the
    actuator gain: volts for the Furuta behind its motor); ``ρ`` is the spectral radius
    of the time-delay-control iteration ``q̈_k = D⁻¹D̄ v + (I − D⁻¹D̄) q̈_{k−1}`` that the
    literal GP formulation runs (docs/gp.md#formulations). C3 (``ker D̄_ua`` not constant)
    is checked for ``n > m`` and reported ``None`` for ``n = m``.

    Parameters
    ----------
    nominal : DynamicsModel
        The nominal model (controller coordinates).
    physical : DynamicsModel
        The robot's model in the same coordinates (e.g. :class:`~eic_drake.dynamics.MultibodyDynamics`).
    samples : int
        Positions of :func:`operating_samples`.
    seed : int
        Their seed.

    Returns
    -------
    dict
        ``C1``, ``C2``, ``C3`` (bool or None), ``rho_max``, ``rho_upright``, ``rho_median``,
        ``coupling_signs_match`` (every off-diagonal sign of ``D̄`` equals ``D``'s at the
        upright, joint coordinates), ``coupling_nominal`` / ``coupling_robot`` (the rows
        ``D_ua / D_uu`` in controller coordinates at the upright), ``samples``, ``seed``.
    """
    n, m = nominal.n, nominal.m
    gain = np.asarray(physical.actuator.gain, float)
    scale = float(gain[0]) if np.allclose(gain, gain[0]) else 1.0
    Q = operating_samples(n, m, samples, seed)
    rhos, c1, c2, kernels = [], True, True, []
    for q in Q:
        Db = nominal.mass_matrix(q)
        D = physical.mass_matrix(q) / scale
        c1 &= bool(np.allclose(Db, Db.T) and np.linalg.eigvalsh(0.5 * (Db + Db.T))[0] > 0)
        c2 &= bool(np.linalg.matrix_rank(Db[:n, :n]) == n and np.linalg.matrix_rank(Db[n:, n:]) == m)
        rhos.append(float(np.max(np.abs(np.linalg.eigvals(np.eye(n + m) - np.linalg.solve(D, Db))))))
        if n > m:
            _, _, Vt = np.linalg.svd(Db[n:, :n])
            kernels.append(Vt[m:].T)
    c3 = None
    if n > m:
        base = kernels[0]
        c3 = bool(max(np.linalg.norm(K - base @ (base.T @ K)) for K in kernels) > 1e-6)
    zero = np.zeros(n + m)
    Db0, D0 = nominal.plant_dynamics(zero, zero)[0], physical.plant_dynamics(zero, zero)[0]
    iu = np.triu_indices(n + m, 1)
    signs = bool(np.all(np.sign(np.round(Db0[iu], 12)) == np.sign(np.round(D0[iu], 12))))
    Dbc, Dc = nominal.mass_matrix(Q[0]), physical.mass_matrix(Q[0])
    return {"C1": c1, "C2": c2, "C3": c3, "rho_max": float(np.max(rhos)), "rho_upright": rhos[0],
            "rho_median": float(np.median(rhos)), "coupling_signs_match": signs,
            "coupling_nominal": (Dbc[n:, :n] / np.diag(Dbc)[n:, None]).ravel().tolist(),
            "coupling_robot": (Dc[n:, :n] / np.diag(Dc)[n:, None]).ravel().tolist(),
            "samples": int(samples), "seed": int(seed)}


def nominal_applies(name: str, robot: str, description: str = "") -> bool:
    """Whether nominal model ``name`` is written for ``robot``: its description's ``nominal_models``.

    The robot-file lookup of docs/robots.md#schema (no file-stem table); the platform column
    of :data:`NOMINAL_MODELS` says the same for the shipped robots.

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
