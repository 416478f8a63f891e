"""Our flat CEIC cascade (``variant="flat"``, n = 1): levels ``ψ_j = cᵀ A^j q`` (docs/controllers.md#ceic-flat)."""

from __future__ import annotations

from operator import mul

import numpy as np

from ...errors import ConfigurationError, ModelError
from ...numerics import damped_divide
from .core import CascadeCore


class FlatCascade(CascadeCore):
    """The flat cascade: the error system (20) of paper 001 holds exactly for the linearised model.

    With ``q̈ ≈ A q + b u`` at the upright, ``c`` solves ``cᵀ A^j b = 0`` (``j < m``) and the
    levels are ``ψ_j = cᵀ A^j q``; each level's BEM is the previous level's designed
    acceleration, and the deepest level linearises ``ψ_m`` exactly with the full model
    (docs/controllers.md#ceic-flat). Parameters as :class:`~.core.CascadeCore` (the order
    has no effect here).

    Parameters
    ----------
    model : DynamicsModel
        Controller model, one input (n = 1), ``m > 1``.
    order : sequence of str, optional
        Accepted and checked, without effect (the chain ``ψ`` is unique).
    **options
        :class:`~.core.CascadeCore` options.
    """

    variant = "flat"

    def __init__(self, model, order=None, **options):
        super().__init__(model, order, **options)
        if self.n != 1:
            raise ConfigurationError(f"the flat CEIC variant is implemented for one input (n = 1), here n = {self.n}")
        self._setup_flat()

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
        self._t1 = float(self.flat_t[1] / self.flat_t[0])  # a Python float: the E recursion runs on floats
        self._Cu_inv = np.linalg.inv(C[1:, 1:]) if N > 1 else None
        self._C_rows = C.tolist()
        self._C_col0 = C[:, 0].tolist()
        self._poly_cache = (None, None)
        self._ref_slots = (self.mem["ref_acc"].start, self.mem["ref_jerk"].start)

    def _flat_lists(self, qc, vc, ref, gains, memory, D, H):
        """The flat cascade's step (cascade order) on Python floats, docs/controllers.md#ceic-flat.

        ``D`` (rows) and ``H`` are lists (:meth:`~.core.CascadeCore.dynamics_lists`; the rows
        are extended in place by the elimination). Returns ``(tau, bem, e, edot, v_des,
        v_int, rows, damped, |g_B|)``, ``tau`` a float and the vectors lists; ``memory``'s
        reference history is updated.
        """
        m, N = self.m, self.N
        gl = gains.tolist()
        al, bl = gl[:N], gl[N:]
        T = self.period
        ia, ij = self._ref_slots
        samples = memory[0]
        rl = ref.tolist()
        qd, qd1, qd2 = rl[0], rl[1], rl[2]
        if samples >= 1:
            qd3 = (qd2 - float(memory[ia])) / T
            qd4 = (qd3 - float(memory[ij])) / T if samples >= 2 else 0.0
        else:
            qd3 = qd4 = 0.0
        memory[ia] = qd2
        memory[ij] = qd3
        t1 = self._t1
        C = self.flat_C
        psi = (C @ qc).tolist()
        psid = (C @ vc).tolist()
        # E = [e_0, ė_0, ë_0, …] of ψ_0 − ψ_0^d (ψ_0^(2k) = ψ_k; the reference's terms up to x⁗^d)
        d = (qd - t1 * qd2, qd1 - t1 * qd3, qd2 - t1 * qd4, qd3, qd4)
        E = [psi[0] - d[0], psid[0] - d[1], psi[1] - d[2], psid[1] - d[3], psi[2] - d[4]]
        E.append(psid[2])
        for k in range(3, m + 1):
            E.append(psi[k])
            E.append(psid[k])
        E0 = E
        e, edot, v_des, ref_psi = [], [], [], []
        for j in range(m):
            e.append(E[0])
            edot.append(E[1])
            ref_psi.append(psi[j] - E[0])
            bj, aj = bl[j], al[j]   # e_{j+1} = ë_j + b_j ė_j + a_j e_j
            E = [E[k + 2] + bj * E[k + 1] + aj * E[k] for k in range(len(E) - 2)]
            v_des.append(psi[j + 1] - E[0])                # = ψ_{j+1}^e, the next level's BEM
        e.append(E[0])
        edot.append(E[1])
        ref_psi.append(psi[m] - E[0])
        # Deepest level: Π_j (D² + b_j D + a_j) e_0 = 0  ⇔  ψ̈_m = −Σ_r p_r e_0^(r).
        v_des.append(-sum(map(mul, self._poly_tail(gl), E0)))
        # D⁻¹ [b, H] by the same scalar elimination and back-substitution (one factorisation).
        A = self._eliminate_lists(D, H, m)
        xb = [0.0] * N
        xh = [0.0] * N
        for i in range(m, -1, -1):
            r = A[i]
            cb = ch = 0.0
            for k in range(i + 1, N):
                cb += r[k] * xb[k]
                ch += r[k] * xh[k]
            xb[i] = (r[N + 1] - cb) / r[i]
            xh[i] = (r[N] - ch) / r[i]
        cm = self._C_rows[m]
        gB = gH = 0.0
        for k in range(N):
            gB += cm[k] * xb[k]
            gH += cm[k] * xh[k]
        tau0, _, damped = damped_divide(gB, v_des[m] + gH, self.singular_tolerance * abs(self.flat_gain0))
        v_int = [xb[k] * tau0 - xh[k] for k in range(N)]
        q0 = float(qc[0])
        c0 = self._C_col0
        bem = (self._Cu_inv @ np.array([ref_psi[k] - c0[k] * q0 for k in range(1, N)])).tolist()  # ψ_j(x, q_u^e) = ψ_j^e
        return tau0, bem, e, edot, v_des, v_int, A, damped, abs(gB)

    def conditions(self, rows, gB):
        """Per level ``(rank D_aa, cond D_aa, rank B_a, σ_min B_a)`` flattened, from the elimination's rows.

        Parameters
        ----------
        rows : list
            The rows of :meth:`_flat_lists`.
        gB : float
            ``|c_m D⁻¹ b|``, the deepest level's input gain.
        """
        N = self.N
        out = []
        for i, r in enumerate(rows):
            bi = r[N + 1]
            out += (float(abs(r[i]) > 1e-12), 1.0, float(abs(bi) > 1e-12), abs(bi))
        out[-1] = gB
        return out

    def _poly_tail(self, gains):
        """Coefficients ``p_r`` (r = 0 … 2m+1) of ``Π_j (s² + b_j s + a_j)`` below the leading one (memoised on the gains).

        Parameters
        ----------
        gains : list of float
            ``[a; b]``, one per level (N each).
        """
        if self._poly_cache[0] == gains:
            return self._poly_cache[1]
        N = self.N
        p = [1.0]  # ascending powers
        for j in range(self.m + 1):
            aj, bj = float(gains[j]), float(gains[N + j])
            q = [0.0] * (len(p) + 2)
            for r, c in enumerate(p):
                q[r] += aj * c
                q[r + 1] += bj * c
                q[r + 2] += c
            p = q
        self._poly_cache = (list(gains), p[:-1])
        return p[:-1]

    def step(self, q, v, ref, gains: np.ndarray, memory: np.ndarray, acc=None, plant_context=None) -> dict:
        """One step of the flat cascade (:meth:`CascadeCore.step`).

        Parameters
        ----------
        q, v, ref, gains, memory, acc, plant_context
            As :meth:`CascadeCore.step`.
        """
        p = self.perm
        qc, vc = (q, v) if self._identity_perm else (q[p], v[p])
        acc_c = None if acc is None else acc[p]
        samples = memory[0]
        D, H = self.dynamics_lists(qc, vc, acc_c, plant_context)
        tau, bem, e, edot, v_des, v_int, lv, damped, gB = self._flat_lists(qc, vc, ref, gains, memory, D, H)
        memory[0] = 2.0 if samples >= 1 else 1.0
        c = self.conditions(lv, gB)
        conds = [tuple(c[k:k + 4]) for k in range(0, len(c), 4)]
        return dict(tau=np.array([tau]), bem=np.array(bem), e=np.array(e), edot=np.array(edot),
                    v_des=np.array(v_des), v_int=np.array(v_int), levels=[(0.0, True, 0)] * (self.L - 1),
                    conds=conds, backward_residual=0.0, converged=True, damped=damped)
