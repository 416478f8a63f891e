"""The flat cascade's step as one straight-line float program for its size m (docs/controllers.md#lean-ceic).

:class:`~.flat.FlatCascade` runs its step (docs/controllers.md#ceic-flat) through a Python
function generated once per law from the cascade's size and constants: every loop over
levels, rows and columns unrolled, every intermediate a local float. The program performs
the same floating-point operations, in the same order, as the step written with loops
(``tests/reference/ceic_f7be8a3/flat.py``), so its outputs are equal bit for bit;
only the interpreter's work changes. The three dense products (``C q``, ``C q̇`` and
``C_u⁻¹ r``) stay numpy products: their summation order is the BLAS kernel's.

The program is ``program(qc, vc, d, gains, poly, D, H, tol) -> (tau, damped, values)``:

- ``qc, vc`` the state (cascade order, arrays); ``d`` the five reference terms
  ``(ψ_0^d, ψ̇_0^d, ψ̈_0^d, x⃛^d, x⁗^d)``; ``gains`` ``[a; b]`` (list); ``poly`` the
  coefficients of ``Π_j (s² + b_j s + a_j)`` below the leading one; ``D`` (rows) and ``H``
  the model in cascade order (lists); ``tol`` the damping threshold of the input;
- ``values`` the :class:`~.system.CeicController` diagnostics in cascade order:
  ``bem (m), e, edot, v_des, v_int (N each)``, per BEM level ``(0, 1, 0)``, per level
  ``(rank D_aa, cond D_aa, rank B_a, σ_min B_a)`` and ``(0, 1, 0, damped)``.
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

import numpy as np

from .signed import _combine, _terms


def _lit(x: float) -> str:
    """A float literal that reads back as the same double."""
    return repr(float(x))


def _plant_front(N: int, P: np.ndarray, damping) -> list:
    """Source lines that evaluate the plant at the cascade state and form ``A = [D | H]`` in cascade order.

    The signed-map forms of ``q_p = P q_c``, ``(Pᵀ D_p) P`` and ``Pᵀ H_p`` (:mod:`.signed`),
    with ``H_p = (bias − gravity) [+ damping ∘ v_p]`` as :meth:`~.core.CascadeCore.dynamics` forms it.
    """
    rows, cols = _terms(P), _terms(P.T)
    lines = [f"    {', '.join(f'q{k}' for k in range(N))}, = qc.tolist()",
             f"    {', '.join(f'v{k}' for k in range(N))}, = vc.tolist()"]
    for k in range(N):
        lines.append(f"    x{k} = {_combine(rows[k], lambda j: f'q{j}')}")
        lines.append(f"    x{N + k} = {_combine(rows[k], lambda j: f'v{j}')}")
    lines.append(f"    plant.SetPositionsAndVelocities(ctx, array([{', '.join(f'x{k}' for k in range(2 * N))}]))")
    lines.append(f"    {', '.join(f'M{k}_{l}' for k in range(N) for l in range(N))}, = "
                 "plant.CalcMassMatrix(ctx).ravel().tolist()")
    lines.append(f"    {', '.join(f'hb{k}' for k in range(N))}, = plant.CalcBiasTerm(ctx).tolist()")
    lines.append(f"    {', '.join(f'hg{k}' for k in range(N))}, = plant.CalcGravityGeneralizedForces(ctx).tolist()")
    for k in range(N):
        lines.append(f"    h{k} = hb{k} - hg{k}" + ("" if damping is None else f" + {_lit(damping[k])} * x{N + k}"))
    for i in range(N):
        for j in range(N):
            lines.append(f"    A{i}_{j} = " + _combine(cols[j], lambda l, i=i: _combine(cols[i], lambda k, l=l: f"M{k}_{l}")))
    for r in range(N):
        lines.append(f"    A{r}_{N} = {_combine(cols[r], lambda k: f'h{k}')}")
    return lines


def flat_program_source(m: int, b_col: Sequence[float], c_col0: Sequence[float], c_last: Sequence[float],
                        plant_map: Optional[np.ndarray] = None, damping=None) -> str:
    """Source of the flat cascade's step for ``m`` unactuated levels (module docstring).

    Parameters
    ----------
    m : int
        Unactuated coordinates (``N = m + 1`` levels).
    b_col : sequence of float
        The input column ``B`` in cascade order.
    c_col0 : sequence of float
        ``C[:, 0]`` (the actuated coordinate's weight in each ``ψ_j``).
    c_last : sequence of float
        ``C[m]``, the row of ``ψ_m``.
    plant_map : (N, N) ndarray, optional
        ``P`` in ``q_plant = P q_cascade`` with a signed-map form (:func:`~.signed.signed_maps`):
        the program then evaluates the ``MultibodyPlant`` itself (``program(qc, vc, ctx, d,
        gains, poly, tol)``) instead of taking ``D, H``.
    damping : sequence of float, optional
        Viscous coefficients (plant order) of the model, with ``plant_map``; None if all zero.
    """
    N, R = m + 1, 2 * m + 2
    L = []
    put = L.append
    if plant_map is None:
        put("def program(qc, vc, d, gains, poly, D, H, tol):")
    else:
        put("def program(qc, vc, ctx, d, gains, poly, tol):")
    put(f"    {', '.join(f'psi{k}' for k in range(N))}, = (C @ qc).tolist()")
    put(f"    {', '.join(f'w{k}' for k in range(N))}, = (C @ vc).tolist()")
    put("    d0, d1, d2, d3, d4 = d")
    put(f"    {', '.join(f'a{k}' for k in range(N))}, {', '.join(f'b{k}' for k in range(N))} = gains")
    if plant_map is None:
        for r in range(N):
            put(f"    {', '.join(f'A{r}_{c}' for c in range(N))}, = D[{r}]")
        put(f"    {', '.join(f'A{r}_{N}' for r in range(N))}, = H")
    else:
        L.extend(_plant_front(N, np.asarray(plant_map, float), damping))
    for r in range(N):
        put(f"    A{r}_{N + 1} = {_lit(b_col[r])}")
    # E = [e_0, ė_0, ë_0, …]: ψ_0^(2k) = ψ_k minus the reference's terms (zero beyond x⁗^d).
    E = [f"psi{k}" if r == 0 else f"w{k}" for k in range(N) for r in (0, 1)]
    for i in range(5):
        E[i] = f"{E[i]} - d{i}"
    for i in range(R):
        put(f"    E0_{i} = {E[i]}")
    # e_{j+1} = ë_j + b_j ė_j + a_j e_j; the next level's BEM is ψ_{j+1} − e_{j+1}.
    for j in range(N):
        put(f"    e{j} = E{j}_0")
        put(f"    ed{j} = E{j}_1")
        put(f"    rp{j} = psi{j} - E{j}_0")
        if j < m:
            for k in range(R - 2 * (j + 1)):
                put(f"    E{j + 1}_{k} = E{j}_{k + 2} + b{j} * E{j}_{k + 1} + a{j} * E{j}_{k}")
            put(f"    vd{j} = psi{j + 1} - E{j + 1}_0")
    # Deepest level: ψ̈_m = −Σ_r p_r e_0^(r) (a sum() as the loop form has it).
    put(f"    {', '.join(f'p{r}' for r in range(R))}, = poly")
    put(f"    vd{m} = -sum(({', '.join(f'p{r} * E0_{r}' for r in range(R))},))")
    # Scalar elimination of [D | H | b] through levels 0 … m−1.
    for j in range(m):
        put(f"    inv = 1.0 / A{j}_{j}")
        for r in range(j + 1, N):
            put(f"    f = A{r}_{j} * inv")
            put("    if f != 0.0:")
            for c in range(j + 1, N + 2):
                put(f"        A{r}_{c} -= f * A{j}_{c}")
    # Back-substitution: x_b = D⁻¹ b, x_h = D⁻¹ H.
    for i in range(m, -1, -1):
        cb = "".join(f" + A{i}_{k} * xb{k}" for k in range(i + 1, N))
        ch = "".join(f" + A{i}_{k} * xh{k}" for k in range(i + 1, N))
        put(f"    xb{i} = (A{i}_{N + 1} - (0.0{cb})) / A{i}_{i}")
        put(f"    xh{i} = (A{i}_{N} - (0.0{ch})) / A{i}_{i}")
    put(f"    gB = 0.0{''.join(f' + {_lit(c_last[k])} * xb{k}' for k in range(N))}")
    put(f"    gH = 0.0{''.join(f' + {_lit(c_last[k])} * xh{k}' for k in range(N))}")
    # u solves c_m D⁻¹ (b u − H) = v_m (damped_divide's operations).
    put(f"    rhs = vd{m} + gH")
    put("    sB = abs(gB)")
    put("    if sB >= tol:")
    put("        tau = rhs / gB")
    put("        damped = False")
    put("    else:")
    put("        tau = rhs * gB / (tol * tol)")
    put("        damped = True")
    put("    q0 = float(qc[0])")
    rhs = ", ".join(f"rp{k} - {_lit(c_col0[k])} * q0" for k in range(1, N))
    put(f"    bem = (Cu_inv @ np.array([{rhs}])).tolist()")
    conds = []
    for i in range(N):
        last = "sB" if i == N - 1 else f"abs(A{i}_{N + 1})"
        conds.append(f"1.0 if abs(A{i}_{i}) > 1e-12 else 0.0, 1.0, 1.0 if abs(A{i}_{N + 1}) > 1e-12 else 0.0, {last}")
    put("    return tau, damped, bem + [" + ", ".join(
        [f"e{k}" for k in range(N)] + [f"ed{k}" for k in range(N)] + [f"vd{k}" for k in range(N)]
        + [f"xb{k} * tau - xh{k}" for k in range(N)] + ["0.0, 1.0, 0.0"] * m + conds
        + ["0.0, 1.0, 0.0, 1.0 if damped else 0.0"]) + "]")
    return "\n".join(L) + "\n"


def flat_program(m: int, C: np.ndarray, Cu_inv: np.ndarray, b_col: Sequence[float], plant=None,
                 plant_map: Optional[np.ndarray] = None, damping=None) -> Callable:
    """The compiled :func:`flat_program_source` of a flat cascade.

    Parameters
    ----------
    m : int
        Unactuated coordinates.
    C : (N, N) ndarray
        The flat chain's rows ``ψ_j = C[j] q``.
    Cu_inv : (m, m) ndarray
        ``C[1:, 1:]⁻¹`` (the joint-space BEM).
    b_col : sequence of float
        The input column in cascade order.
    plant : MultibodyPlant, optional
        The model's plant, with ``plant_map``: the program evaluates it.
    plant_map : (N, N) ndarray, optional
        ``q_plant = P q_cascade`` (a signed-map form).
    damping : sequence of float, optional
        The model's viscous coefficients (plant order), None if all zero.
    """
    source = flat_program_source(m, b_col, C[:, 0].tolist(), C[m].tolist(), plant_map, damping)
    scope = {"C": C, "Cu_inv": Cu_inv, "np": np, "array": np.array, "plant": plant, "sum": sum, "abs": abs,
             "float": float}
    exec(compile(source, f"<flat CEIC program, m = {m}>", "exec"), scope)  # noqa: S102 (source built above)
    return scope["program"]
