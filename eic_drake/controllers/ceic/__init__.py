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
    (q̇^e = q̈^e = 0 as for the EIC family)

and the deepest level ``u = (B^(k+1))⁺ (D^(k+1) v_{k+1} + H^(k+1))``. The BEMs are found by
a warm-started secant/Broyden iteration (as
:func:`eic_drake.numerics.broyden_solve`).

Backward pass (eqs. 14–16): ``v_i^int = (D_aa^(i))⁻¹ (B_a^(i) u − D_au^(i) q̈_u^(i) − H_a^(i))``
with the deeper levels' accelerations under that input, and ``u_i^int = (B_a^(i))⁻¹
(D_aa^(i) v_i^int + D_au^(i) q̈_u^(i) + H_a^(i))``. It is the back-substitution of
``D q̈ = B u − H`` through the same factors: ``v_i^int`` is the acceleration the applied
input gives level ``i``, and whenever ``B_a^(i)`` is square and invertible (always for
n = 1) ``u_i^int = u_{i+1}^int`` — the backward pass is the identity (checked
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


Modules: :mod:`.structure` (levels, elimination, gains), :mod:`.core` (the shared cascade
core), :mod:`.published` (the paper's law), :mod:`.flat` (ours), :mod:`.program` (the flat
step as straight-line float code), :mod:`.signed` (exact float forms of the coordinate
change), :mod:`.system` (the ``LeafSystem``). The lean paths are bit-identical to the loop
forms (docs/controllers.md#lean-ceic).
"""

from ...numerics import damped_solve
from .core import VARIANTS, CascadeCore
from .flat import FlatCascade
from .law import CascadeLaw
from .published import PublishedCascade
from .structure import CascadeGains, Level, back_substitute, cascade_sizes, eliminate, rank_report, resolve_order
from .system import CeicController


__all__ = ["VARIANTS", "CascadeCore", "CascadeGains", "CascadeLaw", "CeicController", "FlatCascade", "Level",
           "PublishedCascade", "back_substitute", "cascade_sizes", "damped_solve", "eliminate", "rank_report",
           "resolve_order"]
