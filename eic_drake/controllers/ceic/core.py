"""The cascade core shared by the published and the flat CEIC laws (docs/controllers.md#ceic)."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ...dynamics import DynamicsModel, MultibodyDynamics
from ...errors import ConfigurationError
from .signed import signed_maps
from .structure import cascade_sizes, resolve_order

#: Variants of the cascade: the published law and ours (docs/controllers.md#ceic).
VARIANTS = ("published", "flat")


class CascadeCore:
    """What both CEIC laws share: levels, cascade order, memory layout, model evaluations in cascade order.

    The law is independent of Drake's systems framework; a ``MultibodyPlant`` model is
    evaluated in a plant context passed to :meth:`step` (the controller's own, a cache
    entry) or, standalone, in one this object owns.

    Parameters
    ----------
    model : DynamicsModel
        Controller model with ``n < m``.
    order : sequence of str, optional
        Elimination order (:func:`~.structure.resolve_order`).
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

    #: ``"published"`` or ``"flat"`` (set by the subclass).
    variant = ""

    def __init__(self, model: DynamicsModel, order: Optional[Sequence[str]] = None, bem_reference: str = "measured",
                 bem_acceleration: str = "zero", bem_velocity: str = "measured", period: float = 0.005,
                 singular_tolerance: float = 1e-6, bem_step_tolerance: float = 1e-4):
        for key, value, allowed in (("bem_reference", bem_reference, ("measured", "chained")),
                                    ("bem_acceleration", bem_acceleration, ("zero", "designed")),
                                    ("bem_velocity", bem_velocity, ("measured", "reference"))):
            if value not in allowed:
                raise ConfigurationError(f"{key} must be one of {', '.join(allowed)}, got '{value}'")
        if not (np.isfinite(period) and period > 0):
            raise ConfigurationError(f"control period must be positive, got {period}")
        n, m = model.n, model.m
        self.sizes = cascade_sizes(n, m)
        self.model = model
        self.n, self.m, self.N = n, m, n + m
        self.perm = resolve_order(model, order)
        self.inv_perm = np.argsort(self.perm)
        self._identity_perm = bool(np.array_equal(self.perm, np.arange(self.N)))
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
        self._fast = isinstance(model, MultibodyDynamics) and model.plain
        self._ctx = None
        self._maps = None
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
            self._maps = signed_maps(self._Pc)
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

    # -- model evaluations in cascade order --------------------------------------------
    def dynamics(self, qc, vc, acc=None, plant_context=None):
        """``(D, H)`` in cascade order at cascade-order ``qc, vc``.

        Parameters
        ----------
        qc, vc : (N,) ndarray
            Positions and velocities in cascade order.
        acc : (N,) ndarray, optional
            Accelerations in cascade order (learned models only).
        plant_context : Context, optional
            The plant context to evaluate in (default: this law's own).
        """
        if self._fast:
            ctx = self._ctx if plant_context is None else plant_context
            x = self._P2 @ np.concatenate((qc, vc))
            self._plant.SetPositionsAndVelocities(ctx, x)
            return self._blocks(ctx, x[self.N:])
        ip = self.inv_perm
        D, H = self.model.dynamics(qc[ip], vc[ip], None if acc is None else acc[ip])
        p = self.perm
        return D[p][:, p], H[p]

    def positions_dynamics(self, ctx, qc, v_plant):
        """``(D, H)`` in cascade order after setting only the positions ``qc`` (velocities kept).

        Parameters
        ----------
        ctx : Context
            The plant context, its velocities already ``v_plant``.
        qc : (N,) ndarray
            Positions, cascade order.
        v_plant : (N,) ndarray
            The velocities in ``ctx`` (plant order, for the damping term).
        """
        self._plant.SetPositions(ctx, self._Pc @ qc)
        return self._blocks(ctx, v_plant)

    def _blocks(self, ctx, v_plant):
        plant = self._plant
        Dp = plant.CalcMassMatrix(ctx)
        Hp = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)
        if self._has_damping:
            Hp = Hp + self._damping * v_plant
        return self._PcT @ Dp @ self._Pc, Hp @ self._Pc

    def dynamics_lists(self, qc, vc, acc=None, plant_context=None):
        """``(D, H)`` of :meth:`dynamics` as Python lists (rows of ``D``), the same numbers.

        With a multibody model whose coordinate change only adds or subtracts joint angles
        (:func:`signed_maps`), the plant state and the change of coordinates of ``D`` and
        ``H`` are formed in floats (each entry a sum of at most two ``±`` terms, so exactly
        the value of the matrix products); otherwise :meth:`dynamics` converted.

        Parameters
        ----------
        qc, vc : (N,) ndarray
            Positions and velocities in cascade order.
        acc : (N,) ndarray, optional
            Accelerations in cascade order (learned models only).
        plant_context : Context, optional
            The plant context to evaluate in (default: this law's own).
        """
        maps = self._maps
        if maps is None:
            D, H = self.dynamics(qc, vc, acc, plant_context)
            return D.tolist(), H.tolist()
        ctx = self._ctx if plant_context is None else plant_context
        plant = self._plant
        x = np.array(maps.state(qc.tolist(), vc.tolist()))
        plant.SetPositionsAndVelocities(ctx, x)
        return self._block_lists(ctx, x[self.N:])

    def positions_dynamics_lists(self, ctx, ql, v_plant):
        """:meth:`positions_dynamics` as lists: set the positions ``ql`` (cascade order, a list), keep the velocities.

        Parameters
        ----------
        ctx : Context
            The plant context, its velocities already those of ``x``.
        ql : list of float
            Positions, cascade order.
        v_plant : (N,) ndarray
            The velocities in ``ctx`` (plant order, for the damping term).
        """
        self._plant.SetPositions(ctx, np.array(self._maps.positions(ql)))
        return self._block_lists(ctx, v_plant)

    def _block_lists(self, ctx, v_plant):
        plant = self._plant
        Dp = plant.CalcMassMatrix(ctx).tolist()
        Hp = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)
        if self._has_damping:
            Hp = Hp + self._damping * v_plant
        return self._maps.mass(Dp), self._maps.force(Hp.tolist())

    def _eliminate_n1(self, D, H, upto):
        """Scalar elimination of ``[D | H | b]`` through levels ``0 … upto−1``.

        ``D`` as rows (lists, extended in place by ``H`` and ``b``) and ``H`` a list
        (:meth:`dynamics_lists`); returns the rows.
        """
        N = self.N
        Bc = self._Bcol_list
        rows = D
        for r in range(N):
            row = rows[r]
            row.append(H[r])
            row.append(Bc[r])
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

    def step(self, q, v, ref, gains: np.ndarray, memory: np.ndarray, acc=None, plant_context=None) -> dict:
        """One control step.

        Parameters
        ----------
        q, v : (N,) array
            Controller-coordinate positions and velocities (model order).
        ref : (3n,) array
            ``[q_a^d; q̇_a^d; q̈_a^d]``, partition order.
        gains : (2N,) array
            ``[a; b]`` per coordinate, cascade order (:meth:`~.structure.CascadeGains.vector`).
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
            residual, converged, iterations per BEM level), ``conds``
            (:func:`~.structure.rank_report` per level), ``backward_residual``,
            ``converged``, ``damped``.
        """
        raise NotImplementedError
