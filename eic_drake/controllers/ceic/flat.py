"""Our flat CEIC cascade (``variant="flat"``, n = 1): levels ``ψ_j = cᵀ A^j q`` (docs/controllers.md#ceic-flat)."""

from __future__ import annotations

import numpy as np

from ...errors import ConfigurationError, ModelError
from .core import CascadeCore
from .program import flat_program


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
        self._program = flat_program(m, C, self._Cu_inv, self._Bcol_list)
        # With a plain multibody model and a signed coordinate change the program also evaluates the plant.
        self._plant_program = None if self._maps is None else flat_program(
            m, C, self._Cu_inv, self._Bcol_list, self._plant, self._Pc,
            self._damping.tolist() if self._has_damping else None)

    def _flat_values(self, qc, vc, ref, gains, memory, D=None, H=None, plant_context=None):
        """The flat cascade's step (cascade order), docs/controllers.md#ceic-flat: ``(tau, damped, values)``.

        Runs the law's straight-line program (:mod:`.program`): on the model ``D`` (rows),
        ``H`` (lists, :meth:`~.core.CascadeCore.dynamics_lists`) when given, else the
        program that evaluates the plant in ``plant_context`` itself (a plain multibody
        model with a signed coordinate change). ``values`` are the controller's diagnostics
        in cascade order (:mod:`.program`). The reference history in ``memory`` is updated.
        """
        T = self.period
        ia, ij = self._ref_slots
        samples = memory[0]
        qd, qd1, qd2 = ref.tolist()
        if samples >= 1:
            qd3 = (qd2 - float(memory[ia])) / T
            qd4 = (qd3 - float(memory[ij])) / T if samples >= 2 else 0.0
        else:
            qd3 = qd4 = 0.0
        memory[ia] = qd2
        memory[ij] = qd3
        t1 = self._t1
        gl = gains.tolist()
        d = (qd - t1 * qd2, qd1 - t1 * qd3, qd2 - t1 * qd4, qd3, qd4)
        tol = self.singular_tolerance * abs(self.flat_gain0)
        if D is None:
            return self._plant_program(qc, vc, self._ctx if plant_context is None else plant_context, d, gl,
                                       self._poly_tail(gl), tol)
        return self._program(qc, vc, d, gl, self._poly_tail(gl), D, H, tol)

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
        if self._plant_program is not None:
            tau, damped, values = self._flat_values(qc, vc, ref, gains, memory, plant_context=plant_context)
        else:
            D, H = self.dynamics_lists(qc, vc, acc_c, plant_context)
            tau, damped, values = self._flat_values(qc, vc, ref, gains, memory, D, H)
        memory[0] = 2.0 if samples >= 1 else 1.0
        m, N, L = self.m, self.N, self.L
        blocks = [np.array(values[s:s + N]) for s in range(m, m + 4 * N, N)]
        c = values[m + 4 * N + 3 * (L - 1):m + 4 * N + 3 * (L - 1) + 4 * L]
        return dict(tau=np.array([tau]), bem=np.array(values[:m]), e=blocks[0], edot=blocks[1], v_des=blocks[2],
                    v_int=blocks[3], levels=[(0.0, True, 0)] * (L - 1),
                    conds=[tuple(c[k:k + 4]) for k in range(0, 4 * L, 4)], backward_residual=0.0, converged=True,
                    damped=damped)
