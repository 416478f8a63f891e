"""The m = 1 float path of ``EicFamilyController`` as of commit f7be8a3, kept verbatim.

``tests/test_controllers.py`` checks that the present lean path gives bit-identical ``u``,
diagnostics and memory (the README runs then stay bit-identical). Used as a subclass that
overrides only ``_step_scalar``; the attributes it reads are the controller's.
"""

import math

import numpy as np

from eic_drake.controllers.eic import EicFamilyController
from eic_drake.numerics import broyden_solve


class ScalarF7be8a3(EicFamilyController):
    """``EicFamilyController`` with the f7be8a3 float path."""

    def _step_scalar(self, context, x, ref, u, diagnostics, memory):
        """:meth:`step` for m = 1 in floats (the same operations, docs/controllers.md#lean-control-laws)."""
        n, N = self.n, self.N
        plant, pc = self.model.plant, self.plant_context(context)
        xm = x if self._identity else self._T2 @ x
        ql = xm.tolist()
        q_a, q_u, v_a, v_u = ql[:n], ql[n], ql[N:N + n], ql[N + n]
        kp1, kd1, (kp2,), (kd2,) = self._gain_lists
        rl = ref.tolist()
        r_q, r_v, r_a = rl[:n], rl[n:2 * n], rl[2 * n:]
        e_a = [q_a[i] - r_q[i] for i in range(n)]
        v_ext = [r_a[i] - kp1[i] * e_a[i] - kd1[i] * (v_a[i] - r_v[i]) for i in range(n)]

        # BEM Γ0(p) = rows · (ID(q_p(p), v_p, vdot_p) − τ_g + b v_p): velocities set once.
        v_bem = r_v if self.bem_use_reference else v_a
        if self._identity:
            v_p = np.array(v_bem + [0.0])
            vdot_p = np.array(v_ext + [0.0])
            q_p0 = np.array(q_a + [0.0])
        else:
            Ti_a = self._Ti_a
            v_p = Ti_a @ v_bem
            vdot_p = Ti_a @ v_ext
            q_p0 = Ti_a @ q_a
        damping = self._damping
        dv = [b * w for b, w in zip(damping, v_p.tolist())]
        plant.SetVelocities(pc, v_p)
        row = self._Tu0_list
        forces = self._forces
        ID, G = plant.CalcInverseDynamics, plant.CalcGravityGeneralizedForces

        q_list = q_p0.tolist()
        q_buf = q_p0.copy()
        moved = [(k, q_list[k], c) for k, c in enumerate(self._Tu0_list) if c != 0.0]

        def gamma(p):
            for k, q0, c in moved:  # q_p = q_p0 + T⁻¹[:, n] p, only the entries p moves
                q_buf[k] = q0 + c * p
            plant.SetPositions(pc, q_buf)
            tau = (ID(pc, vdot_p, forces) - G(pc)).tolist()
            return sum(r * (t + d) for r, t, d in zip(row, tau, dv))

        samples = memory[0]
        init, prev, prev2, jac = memory[:4].tolist()
        if samples <= 0:
            guess, jac0 = (q_u if samples == 0 else prev), None
        elif samples == 1:
            guess, jac0 = prev, jac
        else:
            guess, jac0 = 2.0 * prev - prev2, jac
        r = broyden_solve(gamma, guess, jac0, step_tolerance=self.bem_step_tolerance)
        converged = r.converged
        q_e = r.x if converged else (prev if samples > 0 else guess)
        if math.isfinite(r.jacobian):
            jac = r.jacobian

        e_u = q_u - q_e
        if self.bem_feedforward and samples > 0:
            T = self.period
            beta = T / (self.bem_filter_time + T)
            d1_old, d2_old = float(memory[4]), float(memory[5])
            d1 = d1_old + beta * ((q_e - prev) / T - d1_old)
            d2 = d2_old + beta * ((d1 - d1_old) / T - d2_old)
            memory[4], memory[5] = d1, d2
            v_u_int = d2 - kp2 * e_u - kd2 * (v_u - d1)
        else:
            v_u_int = -kp2 * e_u - kd2 * v_u
        memory[1:4] = (q_e, prev if samples > 0 else q_e, jac)

        plant.SetPositionsAndVelocities(pc, x)
        D = plant.CalcMassMatrix(pc)
        H = plant.CalcBiasTerm(pc) - G(pc)
        if self._identity:
            Dl = D.tolist()
            Hl = [h + b * w for h, b, w in zip(H.tolist(), damping, ql[N:])]
        else:
            D, H = self._coords.transform(D, H + self._damping_np * x[N:])
            Dl, Hl = D.tolist(), H.tolist()
        dua, duu, hu = Dl[n][:n], Dl[n][n], Hl[n]
        stol = self.singular_tolerance * abs(duu)

        vn = None
        null = ()
        if n == 2:  # ker D_ua spanned by [d1, −d0]/‖·‖, orientation kept continuous
            norm = math.hypot(dua[0], dua[1])
            vn = [dua[1] / norm, -dua[0] / norm] if norm > 0 else [1.0, 0.0]
            old = memory[6:8].tolist()
            if old[0] * vn[0] + old[1] * vn[1] < 0:
                vn = [-vn[0], -vn[1]]
            memory[6:8] = vn
            null = (vn[0] * e_a[0] + vn[1] * e_a[1],)
        qdd, sigma, damped = self.choice.choose_row(dua, duu, hu, v_u_int, v_ext, vn, stol)
        gain, cv = self._act
        u_new = []
        for i in range(n):
            Di = Dl[i]
            tau = sum(Di[j] * qdd[j] for j in range(n)) + Di[n] * v_u_int + Hl[i]
            u_new.append((tau + cv[i] * v_a[i]) / gain[i])
        if all(math.isfinite(val) for val in u_new):
            for i, k in enumerate(self._input_perm):
                u[i] = u_new[k]
        else:
            converged = False
        memory[0] = 2.0 if samples >= 1 else 1.0
        diagnostics[:] = ([q_e] + e_a + [e_u] + list(null) + [r.residual, converged, r.iterations, sigma, damped]
                          + kp1 + kd1 + [kp2, kd2])
