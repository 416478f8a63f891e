"""Region-of-attraction certificate of the continuous-time Furuta EIC loop (issue 6, part 4).

Beyond the papers. The loop analysed is the *continuous-time* EIC closed loop around the
upright: the URDF plant, the exact model in the controller (no reality gap), zero
reference, no BEM feed-forward, the DC motor's voltage map (docs/controllers.md, docs/platforms.md#rotary-pendulum, docs/findings.md).

Closed loop
-----------
With ``x = (q_a, q_u, q̇_a, q̇_u)`` (controller coordinates; for the Furuta
``(θ1, θ2, θ̇1, θ̇2)``, the arm angle a free coordinate with zero reference), the EIC law
of docs/controllers.md for ``n = m = 1`` is

    v_ext  = −k_p1 q_a − k_d1 q̇_a,
    Γ0(q_u^e) = D_ua(q_a, q_u^e) v_ext + H_u(q_a, q_u^e, q̇_a, q̇_u = 0) = 0     (BEM),
    v_u    = −k_p2 (q_u − q_u^e) − k_d2 q̇_u,
    q̈_a*  = −(H_u + D_uu v_u) / D_ua,
    τ_a    = D_aa q̈_a* + D_au v_u + H_a,      u = (τ_a + c q̇_a) / g   (volts),

and the plant is ``D q̈ + H = [g u − c q̇_a; 0]`` (``H = C q̇ − τ_g + b q̇`` from Drake,
docs/drake-notes.md). ``D`` and ``H`` come from ``plant.ToSymbolic()`` of the URDF plant.

Polynomial approximation
------------------------
``TaylorExpand`` of the whole closed-loop expression is far too slow (minutes), so the
Taylor polynomial of degree ``d`` (default 3) is built by truncated power-series
arithmetic: every entry of ``D`` and ``H`` is Taylor-expanded at the upright (each a small
expression), products are truncated at degree ``d``, and divisions use the series
``1/(a0 + r) = Σ_k (−r)^k / a0^{k+1}``, ``k ≤ d``. The BEM is eliminated implicitly: with
``Γ0`` expanded in ``(q_a, q̇_a, q_u^e)`` the chord iteration

    φ ← φ − Γ0(φ) / ∂Γ0/∂q_u(0),   truncated at degree d, d times,

gives the degree-``d`` Taylor polynomial of ``q_u^e(q_a, q̇_a)`` exactly (each pass fixes
one more order). The products are exact Taylor coefficients, so the result is the
degree-``d`` Taylor polynomial of the true closed loop. Its validity is limited by the
BEM: ``∂Γ0/∂q_u ≈ −(c + b θ̇1²)`` (gravity and centrifugal terms, docs/findings.md) vanishes at
``θ̇1 = ±6.7 i rad/s``, so the series in ``θ̇1`` converges only for ``|θ̇1| < 6.7 rad/s``
whatever the degree (the acceleration error along ``θ̇1`` is 1 % at 2 rad/s, 5 % at 3,
15 % at 4). The fixed point is an exact
zero: constant terms are checked to vanish and dropped (docs/drake-notes.md).

Certificate
-----------
``V(x) = xᵀ P x`` and a level ``ρ`` with, for the polynomial vector field ``f``, the
S-procedure certificate (sums of squares, Putinar form)

    −V̇(x) − λ(x) (ρ − V(x)) − ε V(x)   SOS,   λ SOS, λ(0) = 0,                 (L)
    u_max ∓ u(x) − σ±(x) (ρ − V(x))      SOS,   σ± SOS,                          (U)

so ``V̇ < 0`` on ``{0 < V ≤ ρ}`` (the sublevel set is invariant and every solution in it
converges to 0), and ``|u| ≤ u_max`` on it (the amplifier never saturates there, so the
certificate also holds for the saturated loop). Optionally the set is kept inside a
*validity box* ``|x_i| ≤ b_i`` where the polynomial matches the true loop
(:func:`validity_box`; for fixed ``P``: ``ρ ≤ b_i² / (P⁻¹)_ii``). ``ρ`` is maximised by
bisection for a fixed ``P`` (the *λ-step*; feasibility is monotone in ``ρ``); ``P`` is then
improved with the multipliers fixed (the *V-step*, linear in ``P``: minimise ``tr P`` in
the previous balanced coordinates, which grows the short axes first; the box enters as an
LMI), alternating as in Tedrake's *Underactuated Robotics* (Lyapunov chapter). The first
candidate is Drake's default: ``AᵀP + PA = −I`` on the linearisation.

Every program is written in *balanced* coordinates ``z = Lᵀ x`` (``P = L Lᵀ``, so
``V = zᵀz``). Without balancing the problem is badly scaled (angles against rates,
``k_p2 = 1000``): Drake's ``RegionOfAttraction`` on the raw coordinates, for the default
candidate, took 60–350 s and returned levels *above* what is possible (Clarabel 0.0204,
CSDP 0.0223, SCS "solved inaccurate" 0.104), while sampling finds states with
``V = 0.0152`` and ``V̇ ≥ 0``; balanced, the same candidate certifies 0.0100. Solver
success is not enough, so every certificate is checked a posteriori by sampling
(:func:`a_posteriori_check`, :func:`sampled_level_bound`), and
:func:`drake_region_of_attraction` runs Drake's own ``RegionOfAttraction`` on the
balanced system as a cross-check (it agrees with the λ-step's Lyapunov level to 0.2 %).

What the certificate does not cover: it is exact for the polynomial, not for the true
closed loop (the Taylor remainder is measured by :func:`approximation_report`, not
bounded), and the sampled-data loop (400 Hz, state estimator) is checked by simulation
(:func:`boundary_check`), not certified.
"""

from .series import SOLVERS, _Series, _clean, _compile, _evaluate, _linear, _quadratic  # noqa: F401
from .loop import ExactLoop, LoopSpecification, PolynomialLoop, loop_specification, polynomial_closed_loop  # noqa: F401
from .certificate import Certificate, _Balanced, _Search, _multiplier, _scaled_multiplier, certify  # noqa: F401
from .checks import VALIDITY_CAPS, a_posteriori_check, acceleration_error, approximation_report, sampled_level_bound, validity_box  # noqa: F401
from .simulation import LoopSimulator, boundary_check, default_rays, drake_region_of_attraction, polynomial_ray_basin, ray_basin  # noqa: F401
from .driver import analyze_roa  # noqa: F401
