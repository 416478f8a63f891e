"""Cascaded EIC (CEIC) for highly underactuated robots, n < m (docs/controllers.md#ceic; paper 001).

The published cascade (``variant="published"``)
-----------------------------------------------
In *cascade order* (the actuated coordinates first, then the unactuated ones in the
elimination ``order``) the coordinates form levels ``q = [q^(0); q^(1); …; q^(k+1)]`` of
``n`` coordinates each, the last of ``z`` (``m = k n + z``, ``1 ≤ z ≤ n``). With
``S^0: D q̈ + H = B u``, ``B = [I; 0]``, every level is eliminated by a Schur complement::

    D^(i+1) = D_uu^(i) − D_ua^(i) (D_aa^(i))⁻¹ D_au^(i)
    H^(i+1) = H_u^(i) − D_ua^(i) (D_aa^(i))⁻¹ H_a^(i)
    B^(i+1) = B_u^(i) − D_ua^(i) (D_aa^(i))⁻¹ B_a^(i)

which is one block elimination of ``[D | H | B]`` (:func:`eliminate`): each pivot
``D_aa^(i)`` is factorised once per step, and the same factors give the backward pass.

Forward pass (paper eqs. 11–13)::

    v_0 = q̈_0^d − a_0 e_0 − b_0 ė_0,                      e_0 = q^(0) − q^(0),d
    u_i^ext = (B_a^(i))⁻¹ (D_aa^(i) v_i + D_au^(i) q̈_u^(i) + H_a^(i)),  q̈_u^(i) = 0
    BEM:  Γ_{i+1}(p) = D_aa^(i+1) q̈^(i+1) + H_a^(i+1) − B_a^(i+1) u_i^ext = 0  with
          q^(i+1) = p, q̇^(i+1) = q̈^(i+1) = 0, deeper accelerations 0, all blocks at that
          candidate state;
    v_{i+1} = −a_{i+1} e_{i+1} − b_{i+1} ė_{i+1},  e_{i+1} = q^(i+1) − q^(i+1),e, ė = q̇^(i+1)
    (q̇^e = q̈^e = 0 as for the EIC family, docs/controllers.md)

and the deepest level ``u = (B^(k+1))⁺ (D^(k+1) v_{k+1} + H^(k+1))``. The BEMs are found by
a warm-started secant/Broyden iteration (:func:`solve_level_bem`, as
:func:`eic_drake.bem.solve_bem`).

Backward pass (eqs. 14–16): ``v_i^int = (D_aa^(i))⁻¹ (B_a^(i) u − D_au^(i) q̈_u^(i) − H_a^(i))``
with the deeper levels' accelerations under that input, and ``u_i^int = (B_a^(i))⁻¹
(D_aa^(i) v_i^int + D_au^(i) q̈_u^(i) + H_a^(i))``. It is the back-substitution of
``D q̈ = B u − H`` through the same factors: ``v_i^int`` is the acceleration the applied
input gives level ``i``, and whenever ``B_a^(i)`` is square and invertible (always for
n = 1) ``u_i^int = u_{i+1}^int`` — the backward pass is the identity (docs/findings.md; checked
each step, diagnostic ``backward_residual``). For n = 1 the applied force is the deepest
level's partial feedback linearisation (``q̈^(k+1) = v_{k+1}`` exactly on the model); the
upper levels act on the input only through the nested BEM references.

Two alternative nested-reference formations were tried as options of the published
structure (they do not stabilise the triple cart either, see the issue note):
``bem_reference="chained"`` evaluates ``Γ_{i+1}`` with the upper unactuated levels at
their own BEMs (at rest) instead of their measured positions; ``bem_acceleration=
"designed"`` uses level ``i+1``'s own designed acceleration ``−a (q − p) − b q̇`` toward the
candidate ``p`` instead of zero.

Rank conditions (paper §IV.B): ``D_aa^(i)`` and ``B_a^(i)`` must be full rank; every step
reports their rank and conditioning, and near a rank loss the inverse of ``B_a^(i)`` /
``B^(k+1)`` is damped so that the input is never NaN.

Why the published law fails on the triple cart, and ours (``variant="flat"``, n = 1)
------------------------------------------------------------------------------------
Linearised at the upright the true acceleration of level ``i`` is
``q̈_i = v_i + β_i e_{i+1} + Σ_{j>i} γ_ij q̈_j``. The BEM sets the deeper accelerations to
zero and ``ė_{i+1} = q̇^(i+1)`` ignores the motion of the BEM, so ``γ_ij q̈_j`` and
``q̈^e_{i+1}`` are not the vanishing perturbations ``O_i`` of the paper's error system
(eq. 20): they are as large as the signals (each level-to-level channel has a
right-half-plane zero). And the BEMs are *relative* (``q^(i+1),e ≈ Σ_j α_ij q^(j) + c_i v_i``,
``Σ_j α_ij = 1``: a link balances on its pivot), so a uniform lean ``δ`` of all links is
nearly its own BEM: with the paper's gains ``q^(3),e = 0.979 δ`` and the deepest level pulls
back only ``2 %`` of the lean — the slow mode through which the loop falls (eigenvalues
``+0.11 ± 0.44j`` and ``+6.2 ± 20.4j``, exact plant). Gains can rescue the structure only in a
stiff corner (found by ``eic-drake tune``: ``a_1 ≈ 700``, about 5.5× link 1's gravity
stiffness, and ``b_2 ≈ 0.2``), where the level-2 reference reverses (``−1.18 δ``) and 25 % of
the lean is pulled back, at the price of a lightly damped 50 rad/s pair.

Ours takes as the cascade's levels the coordinates in which (20) is exact. With the model
linearised at the upright, ``q̈ ≈ A q + b u`` (``A = D0⁻¹ G0``, ``b = D0⁻¹ B``), let ``c``
solve ``cᵀ A^j b = 0`` (``j = 0 … m−1``, normalised ``c_x = 1``: the linearised flat output)
and ``ψ_j = cᵀ A^j q`` (``j = 0 … m``). Then ``ψ̈_j = ψ_{j+1}`` for ``j < m``: each level is driven
by the next *through its position only* (``γ = 0``, ``β = 1``), the BEM of level ``j+1`` is
exactly ``ψ_{j+1}^e = v_j``, and its derivatives ``ψ̇^e_{j+1} = v̇_j``, ``ψ̈^e_{j+1} = v̈_j`` are
functions of the measured state (``ψ_j^(2r) = ψ_{j+r}``), so they are fed forward exactly.
With ``v_j = ψ̈_j^e − a_j e_j − b_j ė_j``, ``e_j = ψ_j − ψ_j^e``::

    e_{j+1} = ë_j + b_j ė_j + a_j e_j,   and at the deepest level  ë_m + b_m ė_m + a_m e_m = 0,

the paper's block-triangular error system (20) with ``O_j = e_{j+1}``: the linearised
closed-loop poles are the roots of ``Π_j (s² + b_j s + a_j)`` for *every* positive gain set.
The deepest level keeps CEIC's exact nonlinear feedback linearisation, of ``ψ_m`` instead of
the last joint: ``u`` solves ``c_m D(q)⁻¹ (B u − H(q, q̇)) = v_m`` with the full model, through
the same factorisation of ``D``. The cart reference enters as ``ψ_0^d = x^d − t_1 ẍ^d``
(``x = Σ_r t_r ψ_r`` in the linearisation), with the reference's third and fourth
derivatives taken by backward differences of the (noise-free) reference input. The
joint-space BEM reported for the unactuated coordinates is the configuration with
``ψ_j = ψ_j^e`` (``j = 1 … m``) at the measured actuated position. The elimination
``order`` has no effect on this variant (the chain ``ψ`` is unique).

Ports
-----
inputs
    ``estimated_state`` — ``[q; q̇]`` plant order, 2N.
    ``reference`` — ``[q_a^d; q̇_a^d; q̈_a^d]``, 3n, partition order.
    ``estimated_acceleration`` — ``q̈`` plant order, N (used by learned models).
outputs
    ``u`` — input (model units), n, held between samples (plant actuation order).
    ``diagnostics`` — :attr:`CeicController.diagnostics_names`.

The gains ``a_i, b_i`` are a numeric parameter of the context (a tuner changes them on a
built diagram); BEM warm starts, Jacobians and reference history are discrete state.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from eic_drake.dynamics import DynamicsModel, MultibodyDynamics
from eic_drake.errors import ConfigurationError, ModelError, PartitionError

#: Variants of the cascade: the published law and ours (module docstring).
VARIANTS = ("published", "flat")


# ----------------------------------------------------------------------------- structure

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
    """Block elimination of ``[D | H | B]`` (docs/controllers.md#ceic): the levels' Schur complements.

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


def damped_solve(M: np.ndarray, rhs: np.ndarray, tol: float):
    """``M⁻¹ rhs`` (square) or ``M⁺ rhs`` (right inverse of a wide ``M``), damped when ``σ_min(M) < tol``.

    Returns ``(x, sigma_min, damped)``.

    Parameters
    ----------
    M : (r, c) ndarray
        Square, or wide (r < c); a tall one gets the damped least-squares solution.
    rhs : ndarray
        Right-hand side (r, ...).
    tol : float
        Damping starts when ``σ_min(M)`` falls below this.
    """
    r, c = M.shape
    if r == 1 and c == 1:
        m = float(M[0, 0])
        s = abs(m)
        if s >= tol:
            return rhs / m, s, False
        return rhs * m / (s * s + (tol * tol - s * s)), s, True
    sv = np.linalg.svd(M, compute_uv=False)
    s = float(sv[-1]) if sv.size else 0.0
    if s >= tol:
        if r == c:
            return np.linalg.solve(M, rhs), s, False
        return M.T @ np.linalg.solve(M @ M.T, rhs), s, False
    lam2 = tol * tol - s * s
    if r <= c:
        return M.T @ np.linalg.solve(M @ M.T + lam2 * np.eye(r), rhs), s, True
    return np.linalg.solve(M.T @ M + lam2 * np.eye(c), M.T @ rhs), s, True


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


# ----------------------------------------------------------------------------- BEM solver

@dataclasses.dataclass
class LevelBem:
    """Outcome of one level's BEM solve (``residual`` at the last evaluated point).

    Attributes
    ----------
    q : ndarray
        The level's BEM point (the warm start on failure).
    residual : float
        ``max |fun|`` at the last evaluated point.
    converged : bool
        Whether a step fell below the tolerance with finite values.
    iterations : int
        Iterations used.
    jacobian : ndarray
        The final slope / Jacobian (warm start of the next solve).
    """

    q: np.ndarray
    residual: float
    converged: bool
    iterations: int
    jacobian: np.ndarray


def solve_level_bem(fun, x0, jac0=None, max_iterations: int = 10, step_tolerance: float = 1e-4,
                    max_step: float = 0.5, fd_step: float = 1e-6) -> LevelBem:
    """Warm-started secant (size 1) / Broyden iteration for ``fun(x) = 0``.

    A step shorter than ``step_tolerance`` is accepted without evaluating ``fun`` again
    (its error is second order in the step with a good slope), so a well warm-started
    control step costs one evaluation per level. Never returns non-finite values: on
    failure ``q`` is the warm start and ``converged`` is False.

    Parameters
    ----------
    fun : callable
        ``fun(x) -> ndarray`` of the size of ``x``.
    x0 : array_like
        Warm start.
    jac0 : array_like, optional
        Warm-start Jacobian (a forward-difference one when missing or singular).
    max_iterations : int
        Iterations at most.
    step_tolerance : float
        Accept a step shorter than this.
    max_step : float
        Largest step norm per iteration.
    fd_step : float
        Forward-difference step of a fresh Jacobian.

    Returns
    -------
    LevelBem
    """
    x = np.array(x0, float).reshape(-1)
    x_start = x.copy()
    s = x.size
    g = fun(x)

    def fd_jacobian(x, g):
        J = np.empty((s, s))
        for j in range(s):
            xp = x.copy()
            xp[j] += fd_step
            J[:, j] = (fun(xp) - g) / fd_step
        return J

    J = None if jac0 is None else np.array(jac0, float).reshape(s, s)
    refreshed = False
    if J is None or not np.all(np.isfinite(J)) or (J[0, 0] == 0.0 if s == 1 else abs(np.linalg.det(J)) < 1e-14):
        J = fd_jacobian(x, g)
        refreshed = True
    for it in range(1, max_iterations + 1):
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(J))):
            break
        if s == 1:
            step = None if J[0, 0] == 0.0 else -g / J[0, 0]
        else:
            try:
                step = -np.linalg.solve(J, g)
            except np.linalg.LinAlgError:
                step = None
        if step is None or not np.all(np.isfinite(step)):
            if refreshed:
                break
            J = fd_jacobian(x, g)
            refreshed = True
            continue
        norm = abs(float(step[0])) if s == 1 else float(np.linalg.norm(step))
        if norm > max_step:
            step = step * (max_step / norm)
        x_new = x + step
        if norm < step_tolerance:
            return LevelBem(x_new, float(np.max(np.abs(g))), True, it, J)
        g_new = fun(x_new)
        if s == 1:
            J = np.array([[(g_new[0] - g[0]) / step[0]]])
        else:
            J = J + np.outer(g_new - g - J @ step, step) / float(step @ step)
        x, g = x_new, g_new
        if it == max_iterations // 2 and not refreshed:
            J = fd_jacobian(x, g)
            refreshed = True
    residual = float(np.max(np.abs(g))) if np.all(np.isfinite(g)) else math.inf
    return LevelBem(x_start, residual, False, max_iterations,
                    J if np.all(np.isfinite(J)) else np.full((s, s), np.nan))


# ----------------------------------------------------------------------------- the law

class CascadeLaw:
    """One CEIC control step, independent of Drake's systems framework.

    Parameters
    ----------
    model : DynamicsModel
        Controller model with ``n < m``.
    order : sequence of str, optional
        Elimination order (:func:`resolve_order`).
    variant : {"published", "flat"}
        Paper 001 as written, or our flat cascade (module docstring; n = 1).
    bem_reference : {"measured", "chained"}
        Upper unactuated levels in ``Γ_{i+1}`` at their measured positions (paper) or at
        their BEMs, at rest (tried, published variant only).
    bem_acceleration : {"zero", "designed"}
        Level ``i+1``'s acceleration in ``Γ_{i+1}``: zero (paper) or its designed PD
        toward the candidate (tried, published variant only).
    bem_velocity : {"measured", "reference"}
        Actuated velocities in the BEMs' velocity terms.
    period : float
        Control period (s), for the flat variant's reference differences.
    singular_tolerance : float
        Damping threshold on ``σ_min`` of ``B_a^(i)``, ``B^(k+1)`` (relative to ``‖D_aa^(i)‖``).
    bem_step_tolerance : float
        BEM acceptance tolerance (rad).
    """

    def __init__(self, model: DynamicsModel, order: Optional[Sequence[str]] = None, variant: str = "published",
                 bem_reference: str = "measured", bem_acceleration: str = "zero", bem_velocity: str = "measured",
                 period: float = 0.005, singular_tolerance: float = 1e-6, bem_step_tolerance: float = 1e-4):
        if variant not in VARIANTS:
            raise ConfigurationError(f"CEIC variant must be one of {', '.join(VARIANTS)}, got '{variant}'")
        for key, value, allowed in (("bem_reference", bem_reference, ("measured", "chained")),
                                    ("bem_acceleration", bem_acceleration, ("zero", "designed")),
                                    ("bem_velocity", bem_velocity, ("measured", "reference"))):
            if value not in allowed:
                raise ConfigurationError(f"{key} must be one of {', '.join(allowed)}, got '{value}'")
        if not (np.isfinite(period) and period > 0):
            raise ConfigurationError(f"control period must be positive, got {period}")
        n, m = model.n, model.m
        self.sizes = cascade_sizes(n, m)
        if variant == "flat" and n != 1:
            raise ConfigurationError(f"the flat CEIC variant is implemented for one input (n = 1), here n = {n}")
        self.model = model
        self.n, self.m, self.N = n, m, n + m
        self.perm = resolve_order(model, order)
        self.inv_perm = np.argsort(self.perm)
        self.variant = variant
        self.chained = bem_reference == "chained"
        self.designed_acceleration = bem_acceleration == "designed"
        self.bem_use_reference = bem_velocity == "reference"
        self.period = float(period)
        self.singular_tolerance = float(singular_tolerance)
        self.bem_step_tolerance = float(bem_step_tolerance)
        #: Use the general (block) computation also for n = 1 (tests compare the two).
        self.force_general = False
        self.bounds = []
        s = 0
        for size in self.sizes:
            self.bounds.append((s, s + size))
            s += size
        self.L = len(self.sizes)
        names = list(model.coordinate_names)
        self.order_names = [names[i] for i in self.perm]
        B = np.zeros((self.N, n))
        B[:n] = np.eye(n)
        self.B = B[self.perm]
        self._Bcol = self.B[:, 0].copy()
        self._Bcol_list = self._Bcol.tolist()
        # Fast path for a multibody model: evaluate Drake's plant directly in cascade order.
        self._fast = isinstance(model, MultibodyDynamics) and not model.uses_acceleration
        if self._fast:
            self._plant, self._ctx = model.plant, model.plant.CreateDefaultContext()
            self._Pc = model.coordinates.T_inv[:, self.perm]  # q_plant = Pc q_cascade
            self._PcT = self._Pc.T.copy()
            N = self.N
            self._P2 = np.zeros((2 * N, 2 * N))
            self._P2[:N, :N] = self._Pc
            self._P2[N:, N:] = self._Pc
            self._damping = np.asarray(model.damping, float)
            self._has_damping = bool(np.any(self._damping != 0))
        # Memory: [samples, per BEM level (prev, prev2, jac), reference history (ẍ^d, x⃛^d)].
        self.mem = {}
        off = 1
        for i in range(1, self.L):
            sz = self.sizes[i]
            for key, size in (("prev", sz), ("prev2", sz), ("jac", sz * sz)):
                self.mem[(key, i)] = slice(off, off + size)
                off += size
        self._mem_offsets = [(self.mem[("prev", i)].start, self.mem[("prev2", i)].start, self.mem[("jac", i)].start)
                             for i in range(1, self.L)]
        self.mem["ref_acc"] = slice(off, off + n)
        self.mem["ref_jerk"] = slice(off + n, off + 2 * n)
        off += 2 * n
        self.memory_size = off
        if variant == "flat":
            self._setup_flat()

    # -- model evaluations in cascade order --------------------------------------------
    def dynamics(self, qc, vc, acc=None):
        """``(D, H)`` in cascade order at cascade-order ``qc, vc``.

        Parameters
        ----------
        qc, vc : (N,) ndarray
            Positions and velocities in cascade order.
        acc : (N,) ndarray, optional
            Accelerations in cascade order (learned models only).
        """
        if self._fast:
            x = self._P2 @ np.concatenate((qc, vc))
            plant, ctx = self._plant, self._ctx
            plant.SetPositionsAndVelocities(ctx, x)
            Dp = plant.CalcMassMatrix(ctx)
            Hp = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)
            if self._has_damping:
                Hp = Hp + self._damping * x[self.N:]
            return self._PcT @ Dp @ self._Pc, Hp @ self._Pc
        ip = self.inv_perm
        D, H = self.model.dynamics(qc[ip], vc[ip], None if acc is None else acc[ip])
        p = self.perm
        return D[p][:, p], H[p]

    def gamma(self, i: int, qc, vc, v_i, p, upper=None, gains=None):
        """``Γ_{i+1}(p)``: first rows of ``S^(i+1)`` under ``u_i^ext`` (module docstring).

        Parameters
        ----------
        i : int
            The level whose control ``u_i^ext`` is applied.
        qc, vc : (N,) ndarray
            Measured state in cascade order.
        v_i : ndarray
            Level ``i``'s designed acceleration.
        p : ndarray
            Candidate position of level ``i + 1``.
        upper : ndarray, optional
            Positions of the upper unactuated levels (``bem_reference="chained"``).
        gains : tuple, optional
            ``(a, b)`` of level ``i + 1`` (``bem_acceleration="designed"``).
        """
        s, e = self.bounds[i + 1]
        q = qc.copy()
        v = vc.copy()
        if upper is not None:
            s1 = self.bounds[1][0]
            q[s1:s] = upper
            v[s1:s] = 0.0
        q[s:e] = p
        v[s:e] = 0.0
        D, H = self.dynamics(q, v)
        lv = eliminate(D, H, self.B, self.bounds, i + 2)
        top, nxt = lv[i], lv[i + 1]
        rhs = top.Daa @ v_i + top.Ha
        acc = None
        if gains is not None:  # bem_acceleration = "designed"
            acc = -gains[0] * (qc[s:e] - p) - gains[1] * vc[s:e]
            rhs = rhs + top.Dau[:, :e - s] @ acc
        scale = max(abs(float(top.Daa.max())), 1e-12)
        u_ext, _, _ = damped_solve(top.Ba, rhs, self.singular_tolerance * scale)
        out = nxt.Ha - nxt.Ba @ u_ext
        return out if acc is None else out + nxt.Daa @ acc

    # -- flat variant --------------------------------------------------------------------
    def _setup_flat(self, eps: float = 1e-6):
        """Linearise at the upright and build the flat chain ``ψ_j = cᵀ A^j q`` (cascade order)."""
        N, m = self.N, self.m
        z = np.zeros(N)
        D0, H0 = self.dynamics(z, z)
        G0 = np.empty((N, N))
        for j in range(N):
            dq = np.zeros(N)
            dq[j] = eps
            G0[:, j] = -(self.dynamics(dq, z)[1] - self.dynamics(-dq, z)[1]) / (2 * eps)
        A = np.linalg.solve(D0, G0)
        b = np.linalg.solve(D0, self.B[:, 0])
        K = np.array([np.linalg.matrix_power(A, j) @ b for j in range(m)])
        _, sv, Vt = np.linalg.svd(K)
        c = Vt[-1]
        if abs(c[0]) < 1e-9:
            raise ModelError("flat CEIC: the linearised flat output has no actuated component")
        c = c / c[0]
        C = np.array([c @ np.linalg.matrix_power(A, j) for j in range(m + 1)])
        gain = float(C[m] @ b)
        if not np.isfinite(gain) or abs(gain) < 1e-9 * np.linalg.norm(C[m]) * np.linalg.norm(b) or \
                np.linalg.matrix_rank(C) < N:
            raise ModelError("flat CEIC: the model linearised at the upright is not controllable from the input")
        self.flat_C = C
        self.flat_gain0 = gain
        self.flat_t = np.linalg.inv(C)[0]  # x = Σ_r t_r ψ_r (linearised)
        self._Cu_inv = np.linalg.inv(C[1:, 1:]) if N > 1 else None

    def _flat_step(self, qc, vc, ref_c, gains, memory, D, H):
        """The flat cascade's step (cascade order); see the module docstring."""
        m, N = self.m, self.N
        a, b = gains[:N], gains[N:]
        C = self.flat_C
        T = self.period
        samples = memory[0]
        qd, qd1, qd2 = float(ref_c[0]), float(ref_c[1]), float(ref_c[2])
        if samples >= 1:
            qd3 = (qd2 - float(memory[self.mem["ref_acc"]][0])) / T
            qd4 = (qd3 - float(memory[self.mem["ref_jerk"]][0])) / T if samples >= 2 else 0.0
        else:
            qd3 = qd4 = 0.0
        memory[self.mem["ref_acc"]] = qd2
        memory[self.mem["ref_jerk"]] = qd3
        t1 = self.flat_t[1] / self.flat_t[0]
        psi = C @ qc
        psid = C @ vc
        R = 2 * m + 2
        d = np.zeros(R)
        d[:5] = (qd - t1 * qd2, qd1 - t1 * qd3, qd2 - t1 * qd4, qd3, qd4)
        E = np.empty(R)
        E[0::2] = psi - d[0::2]
        E[1::2] = psid - d[1::2]
        E0 = E.copy()
        e = np.empty(N)
        edot = np.empty(N)
        v_des = np.empty(N)
        ref_psi = np.empty(N)
        for j in range(m + 1):
            e[j], edot[j] = E[0], E[1]
            ref_psi[j] = psi[j] - E[0]
            if j < m:
                E = E[2:] + b[j] * E[1:-1] + a[j] * E[:-2]   # e_{j+1} = ë_j + b_j ė_j + a_j e_j
                v_des[j] = psi[j + 1] - E[0]                # = ψ_{j+1}^e, the next level's BEM
        # Deepest level: Π_j (D² + b_j D + a_j) e_0 = 0  ⇔  ψ̈_m = −Σ_r p_r e_0^(r).
        p = self._poly_tail(a, b)
        v_des[m] = -sum(p[r] * E0[r] for r in range(R))
        # D⁻¹ [b, H] by the same scalar elimination and back-substitution (one factorisation).
        A = self._eliminate_n1(D, H, m)
        xb = [0.0] * N
        xh = [0.0] * N
        for i in range(m, -1, -1):
            r = A[i]
            cb = sum(r[k] * xb[k] for k in range(i + 1, N))
            ch = sum(r[k] * xh[k] for k in range(i + 1, N))
            xb[i] = (r[N + 1] - cb) / r[i]
            xh[i] = (r[N] - ch) / r[i]
        X = np.array([xb, xh]).T
        gB, gH = float(C[m] @ X[:, 0]), float(C[m] @ X[:, 1])
        lv = A
        tol = self.singular_tolerance * abs(self.flat_gain0)
        damped = abs(gB) < tol
        denom = gB if not damped else math.copysign(tol, gB if gB != 0 else 1.0)
        tau = np.array([(v_des[m] + gH) / denom])
        v_int = X[:, 0] * tau[0] - X[:, 1]
        bem = self._Cu_inv @ (ref_psi[1:] - C[1:, 0] * qc[0])  # joint-space BEM: ψ_j(x, q_u^e) = ψ_j^e
        return tau, bem, e, edot, v_des, v_int, lv, damped, abs(gB)

    def _poly_tail(self, a, b):
        """Coefficients ``p_r`` (r = 0 … 2m+1) of ``Π_j (s² + b_j s + a_j)`` below the leading one."""
        p = [1.0]  # ascending powers
        for j in range(self.m + 1):
            aj, bj = float(a[j]), float(b[j])
            q = [0.0] * (len(p) + 2)
            for r, c in enumerate(p):
                q[r] += aj * c
                q[r + 1] += bj * c
                q[r + 2] += c
            p = q
        return p[:-1]

    # -- one step --------------------------------------------------------------------------
    def step(self, q, v, ref, gains: np.ndarray, memory: np.ndarray, acc=None) -> dict:
        """One control step.

        Parameters
        ----------
        q, v : (N,) array
            Controller-coordinate positions and velocities (model order).
        ref : (3n,) array
            ``[q_a^d; q̇_a^d; q̈_a^d]``, partition order.
        gains : (2N,) array
            ``[a; b]`` per coordinate, cascade order (:meth:`CascadeGains.vector`).
        memory : (memory_size,) array
            Warm starts and history (updated in place).
        acc : (N,) array, optional
            Estimated accelerations (model order; learned models only).

        Returns
        -------
        dict
            ``tau`` (actuated generalized force, partition order), and in cascade order
            ``bem`` (N − n), ``e``, ``edot``, ``v_des``, ``v_int`` (N); ``levels`` (BEM
            residual, converged, iterations per BEM level), ``conds`` (:func:`rank_report`
            per level), ``backward_residual``, ``converged``, ``damped``.
        """
        n, N, L = self.n, self.N, self.L
        p = self.perm
        qc, vc = q[p], v[p]
        acc_c = None if acc is None else acc[p]
        a, b = gains[:N], gains[N:]
        if self.variant == "flat":
            samples = memory[0]
            D, H = self.dynamics(qc, vc, acc_c)
            tau, bem, e, edot, v_des, v_int, lv, damped, gB = self._flat_step(qc, vc, ref, gains, memory, D, H)
            memory[0] = 2.0 if samples >= 1 else 1.0
            conds = [(float(abs(r[i]) > 1e-12), 1.0, float(abs(r[self.N + 1]) > 1e-12), abs(r[self.N + 1]))
                     for i, r in enumerate(lv)]
            conds[-1] = conds[-1][:3] + (gB,)
            return dict(tau=tau, bem=bem, e=e, edot=edot, v_des=v_des, v_int=v_int,
                        levels=[(0.0, True, 0)] * (L - 1), conds=conds, backward_residual=0.0,
                        converged=True, damped=damped)
        if n == 1 and not self.force_general:
            return self._step_n1(qc, vc, ref, gains, memory, acc_c)
        samples = memory[0]
        M = self.mem
        a_idx = p[:n]
        qd, qd_dot, qd_ddot = ref[:n][a_idx], ref[n:2 * n][a_idx], ref[2 * n:][a_idx]
        e = np.empty(N)
        edot = np.empty(N)
        v_des = np.empty(N)
        bem = np.empty(N - n)
        e[:n] = qc[:n] - qd
        edot[:n] = vc[:n] - qd_dot
        v_des[:n] = qd_ddot - a[:n] * e[:n] - b[:n] * edot[:n]
        v_bem = vc
        if self.bem_use_reference:
            v_bem = vc.copy()
            v_bem[:n] = qd_dot
        level_info = []
        converged_all = True
        for i in range(L - 1):
            s, e1 = self.bounds[i + 1]
            sl_prev, sl_prev2, sl_jac = M[("prev", i + 1)], M[("prev2", i + 1)], M[("jac", i + 1)]
            prev = memory[sl_prev].copy()
            if samples <= 0:
                guess, jac0 = (qc[s:e1].copy() if samples == 0 else prev), None
            elif samples == 1:
                guess, jac0 = prev, memory[sl_jac]
            else:
                guess, jac0 = 2.0 * prev - memory[sl_prev2], memory[sl_jac]
            s0, e0 = self.bounds[i]
            v_i = v_des[s0:e0].copy()
            upper = bem[: s - n].copy() if (self.chained and i >= 1) else None
            g = (a[s:e1], b[s:e1]) if self.designed_acceleration else None
            res = solve_level_bem(lambda x: self.gamma(i, qc, v_bem, v_i, x, upper, g), guess, jac0,
                                  step_tolerance=self.bem_step_tolerance)
            if not res.converged:
                converged_all = False
                if samples > 0:
                    res.q = prev
            jac = res.jacobian.ravel()
            if math.isfinite(float(jac.sum())):
                memory[sl_jac] = jac
            memory[sl_prev2] = prev if samples > 0 else res.q
            memory[sl_prev] = res.q
            bem[s - n:e1 - n] = res.q
            e[s:e1] = qc[s:e1] - res.q
            edot[s:e1] = vc[s:e1]
            v_des[s:e1] = -a[s:e1] * e[s:e1] - b[s:e1] * edot[s:e1]
            level_info.append((res.residual, res.converged, res.iterations))

        # Deepest level at the measured state.
        D, H = self.dynamics(qc, vc, acc_c)
        lv = eliminate(D, H, self.B, self.bounds)
        s, e1 = self.bounds[-1]
        deep = lv[-1]
        scale = max(abs(float(deep.Daa.max())), 1e-12)
        tau, _, damped = damped_solve(deep.Ba, deep.Daa @ v_des[s:e1] + deep.Ha, self.singular_tolerance * scale)

        # Backward pass (eqs. 14–16): back-substitution of D q̈ = B u − H through the factors.
        v_int = back_substitute(lv, self.bounds, lambda i, lev: lev.Ba @ tau - lev.Ha)
        back = 0.0
        for i in range(L - 1):
            s0, e0 = self.bounds[i]
            lev = lv[i]
            sc = max(abs(float(lev.Daa.max())), 1e-12)
            u_i, _, _ = damped_solve(lev.Ba, lev.Daa @ v_int[s0:e0] + lev.Dau @ v_int[e0:] + lev.Ha,
                                     self.singular_tolerance * sc)
            back = max(back, float(np.max(np.abs(u_i - tau))))
        conds = [rank_report(lev.Daa, lev.Ba) for lev in lv]
        memory[0] = 2.0 if samples >= 1 else 1.0
        return dict(tau=tau[np.argsort(p[:n])] if n > 1 else tau, bem=bem, e=e, edot=edot, v_des=v_des,
                    v_int=v_int, levels=level_info, conds=conds, backward_residual=back,
                    converged=converged_all, damped=damped)

    # -- n = 1: the same computation with scalar levels (the common case; ~3x faster) -----
    def _eliminate_n1(self, D, H, upto):
        """Scalar elimination of ``[D | H | b]`` through levels ``0 … upto−1`` (rows as lists)."""
        N = self.N
        Bc = self._Bcol_list
        Dl = D.tolist()
        Hl = H.tolist()
        rows = [Dl[r] + [Hl[r], Bc[r]] for r in range(N)]
        for j in range(upto):
            pj = rows[j]
            inv = 1.0 / pj[j]
            for r in range(j + 1, N):
                row = rows[r]
                f = row[j] * inv
                if f != 0.0:
                    for c in range(j + 1, N + 2):
                        row[c] -= f * pj[c]
        return rows

    def _gamma_n1(self, D, H, i, v_i, acc):
        """Scalar ``Γ_{i+1}`` from the candidate state's ``D, H`` (rows i, i+1 of ``S^(i)``)."""
        N = self.N
        Bc = self._Bcol_list
        Dl = D.tolist()
        Hl = H.tolist()
        rows = [Dl[r] + [Hl[r], Bc[r]] for r in range(i + 2)]
        for j in range(i):
            pj = rows[j]
            inv = 1.0 / pj[j]
            for r in range(j + 1, i + 2):
                row = rows[r]
                f = row[j] * inv
                if f != 0.0:
                    for c in range(j + 1, N + 2):
                        row[c] -= f * pj[c]
        r, r1 = rows[i], rows[i + 1]
        d, dau, h, bb = r[i], r[i + 1], r[N], r[N + 1]
        f = r1[i] / d
        d1, h1, b1 = r1[i + 1] - f * dau, r1[N] - f * h, r1[N + 1] - f * bb
        rhs = d * v_i + h + (dau * acc if acc is not None else 0.0)
        tol = self.singular_tolerance * abs(d)
        u_ext = rhs / bb if abs(bb) >= tol else rhs * bb / tol ** 2
        g = h1 - b1 * u_ext
        return g + d1 * acc if acc is not None else g

    def _step_n1(self, qc, vc, ref, gains, memory, acc_c):
        N, m = self.N, self.m
        gl = gains.tolist()
        a, b = gl[:N], gl[N:]
        mem = memory.tolist()
        samples = mem[0]
        tol = self.bem_step_tolerance
        ql, vl = qc.tolist(), vc.tolist()
        r0, r1, r2 = float(ref[0]), float(ref[1]), float(ref[2])
        e = [0.0] * N
        edot = [0.0] * N
        v_des = [0.0] * N
        bem = [0.0] * m
        e[0] = ql[0] - r0
        edot[0] = vl[0] - r1
        v_des[0] = r2 - a[0] * e[0] - b[0] * edot[0]
        qq = qc.copy()
        vv = vc.copy()
        if self.bem_use_reference:
            vv[0] = r1
        level_info = []
        converged_all = True
        dyn = self.dynamics
        gamma = self._gamma_n1
        designed = self.designed_acceleration
        for i in range(m):
            j = i + 1
            o_prev, o_prev2, o_jac = self._mem_offsets[i]
            prev = mem[o_prev]
            if samples <= 0:
                x = ql[j] if samples == 0 else prev
                slope = None
            elif samples == 1:
                x, slope = prev, mem[o_jac]
            else:
                x, slope = 2.0 * prev - mem[o_prev2], mem[o_jac]
            v_i = v_des[i]
            vv_j = vv[j]
            vv[j] = 0.0
            ka, kb, qm, vm = a[j], b[j], ql[j], vl[j]

            def G(p):
                qq[j] = p
                D, H = dyn(qq, vv)
                return gamma(D, H, i, v_i, (-ka * (qm - p) - kb * vm) if designed else None)

            x0 = x
            g = G(x)
            iters, ok = 0, False
            if slope is None or not math.isfinite(slope) or slope == 0.0:
                slope = (G(x + 1e-6) - g) / 1e-6
            for it in range(1, 11):
                iters = it
                if not (math.isfinite(g) and math.isfinite(slope)) or slope == 0.0:
                    break
                step = -g / slope
                if abs(step) > 0.5:
                    step = math.copysign(0.5, step)
                x_new = x + step
                if abs(step) < tol:
                    x, ok = x_new, True
                    break
                g_new = G(x_new)
                slope = (g_new - g) / step
                x, g = x_new, g_new
                if it == 5:
                    slope = (G(x + 1e-6) - g) / 1e-6
            if not ok:
                converged_all = False
                x = prev if samples > 0 else x0
            if math.isfinite(slope):
                mem[o_jac] = slope
            mem[o_prev2] = prev if samples > 0 else x
            mem[o_prev] = x
            level_info.append((abs(g) if math.isfinite(g) else math.inf, ok, iters))
            bem[i] = x
            e[j] = qm - x
            edot[j] = vm
            v_des[j] = -ka * e[j] - kb * vm
            if self.chained:
                qq[j] = x  # deeper levels see this level at its BEM, at rest
            else:
                qq[j] = qm
                vv[j] = vv_j
        memory[:] = mem

        # Deepest level at the measured state, then the backward pass (back-substitution).
        D, H = dyn(qc, vc, acc_c)
        A = self._eliminate_n1(D, H, m)
        dm, hm, bm = A[m][m], A[m][N], A[m][N + 1]
        tol_b = self.singular_tolerance * abs(dm)
        damped = abs(bm) < tol_b
        rhs = dm * v_des[m] + hm
        tau = rhs / bm if not damped else rhs * bm / tol_b ** 2
        vi = [0.0] * N
        vi[m] = (bm * tau - hm) / dm
        back = 0.0
        conds = [None] * N
        conds[m] = (float(abs(dm) > 1e-12), 1.0, float(abs(bm) > 1e-12), abs(bm))
        for i in range(m - 1, -1, -1):
            r = A[i]
            coupling = sum(r[k] * vi[k] for k in range(i + 1, N))
            vi[i] = (r[N + 1] * tau - coupling - r[N]) / r[i]
            u_i = (r[i] * vi[i] + coupling + r[N]) / r[N + 1]
            back = max(back, abs(u_i - tau))
            conds[i] = (float(abs(r[i]) > 1e-12), 1.0, float(abs(r[N + 1]) > 1e-12), abs(r[N + 1]))
        v_int = np.array(vi)
        memory[0] = 2.0 if samples >= 1 else 1.0
        return dict(tau=np.array([tau]), bem=np.array(bem), e=np.array(e), edot=np.array(edot),
                    v_des=np.array(v_des), v_int=v_int, levels=level_info,
                    conds=conds, backward_residual=back, converged=converged_all, damped=damped)


# ----------------------------------------------------------------------------- the system

class CeicController(LeafSystem):
    """CEIC controller as a Drake ``LeafSystem``, periodic at ``rate`` Hz (module docstring).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model, ``n < m`` (its own plant context, never the simulated one).
    gains : CascadeGains
        ``a_i, b_i`` per level (stored in a numeric parameter, cascade order).
    rate : float
        Control rate (Hz).
    order : sequence of str, optional
        Elimination order (:func:`resolve_order`; the paper's x → θ1 → θ2 → θ3 is the
        partition order of the triple cart).
    variant : {"published", "flat"}
        The paper's law or our flat cascade.
    bem_reference, bem_acceleration, bem_velocity, singular_tolerance, bem_step_tolerance
        See :class:`CascadeLaw`.

    Raises
    ------
    PartitionError
        For ``n ≥ m`` (the message points to the EIC family), or a bad ``order``.
    """

    def __init__(self, model: DynamicsModel, gains: CascadeGains, rate: float, order: Optional[Sequence[str]] = None,
                 variant: str = "published", bem_reference: str = "measured", bem_acceleration: str = "zero",
                 bem_velocity: str = "measured", singular_tolerance: float = 1e-6, bem_step_tolerance: float = 1e-4):
        super().__init__()
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        self.law = CascadeLaw(model, order, variant, bem_reference, bem_acceleration, bem_velocity,
                              1.0 / rate, singular_tolerance, bem_step_tolerance)
        law = self.law
        n, m, N, L = law.n, law.m, law.N, law.L
        self.model = model
        self.n, self.m, self.N = n, m, N
        self.period = 1.0 / rate
        self.variant = variant
        self._coords = model.coordinates
        self._input_order = self._coords.input_order
        self._gain_vector = gains.vector(law.sizes)
        names = list(model.coordinate_names)
        cascade_names = law.order_names
        if variant == "flat":
            level_labels = [f"psi{j}" for j in range(L)]
        else:
            level_labels = [",".join(cascade_names[s:e]) for s, e in law.bounds]
        self.level_labels = level_labels
        self._bem_model_index = np.argsort(law.perm[n:] - n)  # cascade → model order, unactuated
        self.diagnostics_names = (
            [f"q_bem[{nm}]" for nm in names[n:]]
            + [f"e[{lab}]" for lab in level_labels]
            + [f"edot[{lab}]" for lab in level_labels]
            + [f"v_des[{lab}]" for lab in level_labels]
            + [f"v_int[{nm}]" for nm in names]
            + [f"{key}[{i}]" for i in range(1, L) for key in ("bem_residual", "bem_converged", "bem_iterations")]
            + [f"{key}[{i}]" for i in range(L) for key in ("rank_Daa", "cond_Daa", "rank_Ba", "sigma_min_Ba")]
            + ["bem_residual", "bem_converged", "backward_residual", "input_damped", "step_time_us"])
        self._num_diag = len(self.diagnostics_names)
        self._level_sizes = [s for s in law.sizes]

        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * N)
        self._ref_port = self.DeclareVectorInputPort("reference", 3 * n)
        self._acc_port = self.DeclareVectorInputPort("estimated_acceleration", N)
        self._gain_index = self.DeclareNumericParameter(BasicVector(self._gain_vector))
        self._u_index = self.DeclareDiscreteState(n)
        self._diag_index = self.DeclareDiscreteState(self._num_diag)
        self._mem_index = self.DeclareDiscreteState(np.zeros(law.memory_size))
        self.DeclareStateOutputPort("u", self._u_index)
        self.DeclareStateOutputPort("diagnostics", self._diag_index)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    # The analysis (eic_drake.analysis.linearize) sets this to make the BEMs exact.
    @property
    def bem_step_tolerance(self) -> float:
        return self.law.bem_step_tolerance

    @bem_step_tolerance.setter
    def bem_step_tolerance(self, value: float):
        self.law.bem_step_tolerance = float(value)

    def gain_vector(self, context=None) -> np.ndarray:
        """``[a; b]`` (cascade order) of a context, or the default.

        Parameters
        ----------
        context : Context, optional
            This system's context (the gains are numeric parameters there).
        """
        if context is None:
            return self._gain_vector.copy()
        return context.get_numeric_parameter(self._gain_index).CopyToVector()

    def set_gains(self, context, gains: CascadeGains):
        """Write gains into this system's context (e.g. for a tuner).

        Parameters
        ----------
        context : Context
            This system's context.
        gains : CascadeGains
            The new gains.
        """
        context.get_mutable_numeric_parameter(self._gain_index).SetFromVector(gains.vector(self.law.sizes))

    def initial_bem_guess(self, context, q_u_guess):
        """Set the BEM warm starts (unactuated controller coordinates, model order).

        Parameters
        ----------
        context : Context
            This system's context.
        q_u_guess : (m,) array_like
            Warm starts of the levels' BEMs.
        """
        law = self.law
        guess = np.asarray(q_u_guess, float)[law.perm[self.n:] - self.n]
        mem = context.get_mutable_discrete_state(self._mem_index)
        value = mem.get_value().copy()
        for i in range(1, law.L):
            s, e = law.bounds[i]
            value[law.mem[("prev", i)]] = guess[s - self.n:e - self.n]
            value[law.mem[("prev2", i)]] = guess[s - self.n:e - self.n]
        value[0] = -1.0
        mem.SetFromVector(value)

    def _update(self, context, discrete_state):
        start = time.perf_counter()
        n, N, law = self.n, self.N, self.law
        c = self._coords
        x = self._state_port.Eval(context)
        q = c.to_model(x[:N])
        v = c.to_model(x[N:])
        ref = self._ref_port.Eval(context)
        acc = None
        if self.model.uses_acceleration and self._acc_port.HasValue(context):
            acc = c.to_model(self._acc_port.Eval(context))
        gains = context.get_numeric_parameter(self._gain_index).get_value()
        mem = context.get_discrete_state(self._mem_index).CopyToVector()
        out = law.step(q, v, ref, gains, mem, acc)
        u = self.model.input_from_force(out["tau"], v[:n])
        converged = out["converged"]
        if not math.isfinite(float(u @ u)):
            u = context.get_discrete_state(self._u_index).CopyToVector()
            converged = False
        ip = law.inv_perm
        bem_model = out["bem"][self._bem_model_index]
        levels = [x for lev in out["levels"] for x in (lev[0], float(lev[1]), float(lev[2]))]
        conds = [float(x) for cond in out["conds"] for x in cond]
        bem_res = max((lev[0] for lev in out["levels"]), default=0.0)
        diag = np.concatenate([bem_model, out["e"], out["edot"], out["v_des"], out["v_int"][ip],
                               levels, conds,
                               (bem_res, float(converged), out["backward_residual"], float(out["damped"]),
                                (time.perf_counter() - start) * 1e6)])
        diag[~np.isfinite(diag)] = 1e300
        discrete_state.get_mutable_vector(self._u_index).SetFromVector(self._input_order @ u)
        discrete_state.get_mutable_vector(self._diag_index).SetFromVector(diag)
        discrete_state.get_mutable_vector(self._mem_index).SetFromVector(mem)

    def analysis_excluded_states(self) -> dict:
        """Discrete states that are stored outputs, solver warm starts or reference history."""
        return {int(self._diag_index): list(range(self._num_diag)),
                int(self._mem_index): list(range(self.law.memory_size))}

    def diagnostic(self, name: str) -> int:
        """Index of a named diagnostic in the ``diagnostics`` output.

        Parameters
        ----------
        name : str
            One of :attr:`diagnostics_names`.
        """
        return self.diagnostics_names.index(name)
