"""Our flat CEIC cascade (``variant="flat"``, n = 1): levels ``ψ_j = cᵀ A^j q`` (docs/controllers.md#ceic-flat)."""

from __future__ import annotations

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

    def _flat_step(self, qc, vc, ref_c, gains, memory, D, H):
        """The flat cascade's step (cascade order), docs/controllers.md#ceic-flat."""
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
        t1 = self._t1
        psi = (C @ qc).tolist()
        psid = (C @ vc).tolist()
        al, bl = a.tolist(), b.tolist()
        R = 2 * m + 2
        d = [0.0] * R
        d[:5] = (qd - t1 * qd2, qd1 - t1 * qd3, qd2 - t1 * qd4, qd3, qd4)
        E = [0.0] * R
        E[0::2] = [psi[k] - d[2 * k] for k in range(m + 1)]
        E[1::2] = [psid[k] - d[2 * k + 1] for k in range(m + 1)]
        E0 = list(E)
        e = [0.0] * N
        edot = [0.0] * N
        v_des = [0.0] * N
        ref_psi = [0.0] * N
        for j in range(m + 1):
            e[j], edot[j] = E[0], E[1]
            ref_psi[j] = psi[j] - E[0]
            if j < m:
                bj, aj = bl[j], al[j]   # e_{j+1} = ë_j + b_j ė_j + a_j e_j
                E = [E[k + 2] + bj * E[k + 1] + aj * E[k] for k in range(len(E) - 2)]
                v_des[j] = psi[j + 1] - E[0]                # = ψ_{j+1}^e, the next level's BEM
        # Deepest level: Π_j (D² + b_j D + a_j) e_0 = 0  ⇔  ψ̈_m = −Σ_r p_r e_0^(r).
        p = self._poly_tail(al, bl)
        v_des[m] = -sum(p[r] * E0[r] for r in range(R))
        # D⁻¹ [b, H] by the same scalar elimination and back-substitution (one factorisation).
        A = self._eliminate_n1(D, H, m)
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
        lv = A
        tol = self.singular_tolerance * abs(self.flat_gain0)
        tau0, _, damped = damped_divide(gB, v_des[m] + gH, tol)
        tau = np.array([tau0])
        v_int = np.array([xb[k] * tau0 - xh[k] for k in range(N)])
        q0 = float(qc[0])
        c0 = self._C_col0
        bem = self._Cu_inv @ np.array([ref_psi[k] - c0[k] * q0 for k in range(1, N)])  # ψ_j(x, q_u^e) = ψ_j^e
        return tau, bem, np.array(e), np.array(edot), np.array(v_des), v_int, lv, damped, abs(gB)

    def _poly_tail(self, a, b):
        """Coefficients ``p_r`` (r = 0 … 2m+1) of ``Π_j (s² + b_j s + a_j)`` below the leading one (memoised on the gains)."""
        key = (tuple(a[:self.m + 1]), tuple(b[:self.m + 1]))
        if self._poly_cache[0] == key:
            return self._poly_cache[1]
        p = [1.0]  # ascending powers
        for j in range(self.m + 1):
            aj, bj = float(a[j]), float(b[j])
            q = [0.0] * (len(p) + 2)
            for r, c in enumerate(p):
                q[r] += aj * c
                q[r + 1] += bj * c
                q[r + 2] += c
            p = q
        self._poly_cache = (key, p[:-1])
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
        D, H = self.dynamics(qc, vc, acc_c, plant_context)
        tau, bem, e, edot, v_des, v_int, lv, damped, gB = self._flat_step(qc, vc, ref, gains, memory, D, H)
        memory[0] = 2.0 if samples >= 1 else 1.0
        conds = [(float(abs(r[i]) > 1e-12), 1.0, float(abs(r[self.N + 1]) > 1e-12), abs(r[self.N + 1]))
                 for i, r in enumerate(lv)]
        conds[-1] = conds[-1][:3] + (gB,)
        return dict(tau=tau, bem=bem, e=e, edot=edot, v_des=v_des, v_int=v_int,
                    levels=[(0.0, True, 0)] * (self.L - 1), conds=conds, backward_residual=0.0,
                    converged=True, damped=damped)
