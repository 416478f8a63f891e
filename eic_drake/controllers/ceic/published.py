"""The published CEIC cascade of paper 001 (``variant="published"``, docs/controllers.md#ceic-published)."""

from __future__ import annotations

import math

import numpy as np

from ...numerics import broyden_solve, damped_divide, damped_solve
from .core import CascadeCore
from .structure import back_substitute, eliminate, rank_report


class PublishedCascade(CascadeCore):
    """Paper 001's cascade: nested BEMs forward, the deepest level's input, the backward pass.

    Parameters as :class:`~.core.CascadeCore` (docs/controllers.md#ceic-published).

    Parameters
    ----------
    model : DynamicsModel
        Controller model with ``n < m``.
    order : sequence of str, optional
        Elimination order.
    **options
        :class:`~.core.CascadeCore` options.
    """

    variant = "published"

    def __init__(self, model, order=None, **options):
        super().__init__(model, order, **options)

    def gamma(self, i: int, qc, vc, v_i, p, upper=None, gains=None, plant_context=None):
        """``Γ_{i+1}(p)``: first rows of ``S^(i+1)`` under ``u_i^ext`` (docs/controllers.md#ceic-published).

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
        plant_context : Context, optional
            The plant context to evaluate in.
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
        D, H = self.dynamics(q, v, None, plant_context)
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

    def step(self, q, v, ref, gains: np.ndarray, memory: np.ndarray, acc=None, plant_context=None) -> dict:
        """One step of the published cascade (:meth:`CascadeCore.step`).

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
        plant_context : Context, optional
            The plant context to evaluate a multibody model in (default: this law's own).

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
        if n == 1 and not self.force_general:
            return self._step_n1(qc, vc, ref, gains, memory, acc_c, plant_context)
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
            res = broyden_solve(lambda x: self.gamma(i, qc, v_bem, v_i, x, upper, g, plant_context),
                                np.array(guess, float), jac0, step_tolerance=self.bem_step_tolerance)
            res_q = res.x
            if not res.converged:
                converged_all = False
                if samples > 0:
                    res_q = prev
            jac = res.jacobian.ravel()
            if math.isfinite(float(jac.sum())):
                memory[sl_jac] = jac
            memory[sl_prev2] = prev if samples > 0 else res_q
            memory[sl_prev] = res_q
            bem[s - n:e1 - n] = res_q
            e[s:e1] = qc[s:e1] - res_q
            edot[s:e1] = vc[s:e1]
            v_des[s:e1] = -a[s:e1] * e[s:e1] - b[s:e1] * edot[s:e1]
            level_info.append((res.residual, res.converged, res.iterations))

        # Deepest level at the measured state.
        D, H = self.dynamics(qc, vc, acc_c, plant_context)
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

    def _gamma_n1(self, D, H, i, v_i, acc):
        """Scalar ``Γ_{i+1}`` from the candidate state's ``D`` (rows) and ``H`` (lists; rows i, i+1 of ``S^(i)``)."""
        N = self.N
        Bc = self._Bcol_list
        rows = [D[r] + [H[r], Bc[r]] for r in range(i + 2)]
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
        u_ext = damped_divide(bb, rhs, self.singular_tolerance * abs(d))[0]
        g = h1 - b1 * u_ext
        return g + d1 * acc if acc is not None else g

    def _step_n1(self, qc, vc, ref, gains, memory, acc_c, plant_context=None):
        """The published step for one input in floats (the same operations as :meth:`step`)."""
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
        fast = self._fast
        ctx = self._ctx if plant_context is None else plant_context
        lists = self._maps is not None
        if fast:
            Pc, dyn_v = self._Pc, self._plant.SetVelocities
            dyn_q = self.positions_dynamics_lists if lists else self.positions_dynamics
            qq = qc.tolist() if lists else qq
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

            if fast:
                v_plant = Pc @ vv
                dyn_v(ctx, v_plant)  # velocities once per level; a candidate sets only positions

                def G(p):
                    qq[j] = p
                    D, H = dyn_q(ctx, qq, v_plant)
                    if not lists:
                        D, H = D.tolist(), H.tolist()
                    return gamma(D, H, i, v_i, (-ka * (qm - p) - kb * vm) if designed else None)
            else:
                def G(p):
                    qq[j] = p
                    D, H = dyn(qq, vv)
                    return gamma(D.tolist(), H.tolist(), i, v_i, (-ka * (qm - p) - kb * vm) if designed else None)

            x0 = x
            res = broyden_solve(G, x, slope, step_tolerance=tol)
            ok, iters, g, slope = res.converged, res.iterations, res.residual, res.jacobian
            x = res.x
            if not ok:
                converged_all = False
                x = prev if samples > 0 else x0
            if math.isfinite(slope):
                mem[o_jac] = slope
            mem[o_prev2] = prev if samples > 0 else x
            mem[o_prev] = x
            level_info.append((g, ok, iters))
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
        D, H = self.dynamics_lists(qc, vc, acc_c, plant_context)
        A = self._eliminate_n1(D, H, m)
        dm, hm, bm = A[m][m], A[m][N], A[m][N + 1]
        tau, _, damped = damped_divide(bm, dm * v_des[m] + hm, self.singular_tolerance * abs(dm))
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
