"""The CEIC controller as a Drake ``LeafSystem`` (docs/controllers.md#ceic)."""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import BasicVector

from ...dynamics import DynamicsModel
from ...errors import ConfigurationError
from ..base import ControllerBase, DiagnosticsLayout
from .law import CascadeLaw
from .structure import CascadeGains


class CeicController(ControllerBase):
    """CEIC controller, periodic at ``rate`` Hz (docs/controllers.md#ceic).

    Parameters
    ----------
    model : DynamicsModel
        The controller's model, ``n < m`` (evaluated in the controller's own plant context).
    gains : CascadeGains
        ``a_i, b_i`` per level (stored in a numeric parameter, cascade order).
    rate : float
        Control rate (Hz).
    order : sequence of str, optional
        Elimination order (:func:`~.structure.resolve_order`; the paper's x → θ1 → θ2 → θ3 is
        the partition order of the triple cart).
    variant : {"published", "flat"}
        The paper's law (:class:`~.published.PublishedCascade`) or our flat cascade
        (:class:`~.flat.FlatCascade`).
    bem_reference, bem_acceleration, bem_velocity, singular_tolerance, bem_step_tolerance
        See :class:`~.core.CascadeCore`.

    Raises
    ------
    PartitionError
        For ``n ≥ m`` (the message points to the EIC family), or a bad ``order``.
    """

    def __init__(self, model: DynamicsModel, gains: CascadeGains, rate: float, order: Optional[Sequence[str]] = None,
                 variant: str = "published", bem_reference: str = "measured", bem_acceleration: str = "zero",
                 bem_velocity: str = "measured", singular_tolerance: float = 1e-6, bem_step_tolerance: float = 1e-4):
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigurationError(f"control rate must be positive, got {rate}")
        law = CascadeLaw(model, order, variant, bem_reference=bem_reference, bem_acceleration=bem_acceleration,
                         bem_velocity=bem_velocity, period=1.0 / rate, singular_tolerance=singular_tolerance,
                         bem_step_tolerance=bem_step_tolerance)
        n, L = law.n, law.L
        names = list(model.coordinate_names)
        if variant == "flat":
            level_labels = [f"psi{j}" for j in range(L)]
        else:
            level_labels = [",".join(law.order_names[s:e]) for s, e in law.bounds]
        levels = [str(i) for i in range(1, L)]
        fields = [("q_bem", names[n:]), ("e", level_labels), ("edot", level_labels), ("v_des", level_labels),
                  ("v_int", names)]
        # per BEM level (bem_residual[i], bem_converged[i], bem_iterations[i]) interleaved, then per level ranks
        level_names = [f"{key}[{i}]" for i in levels for key in ("bem_residual", "bem_converged", "bem_iterations")]
        rank_names = [f"{key}[{i}]" for i in range(L) for key in ("rank_Daa", "cond_Daa", "rank_Ba", "sigma_min_Ba")]
        layout = DiagnosticsLayout(fields + [(nm, None) for nm in level_names + rank_names]
                                   + [("bem_residual", None), ("bem_converged", None), ("backward_residual", None),
                                      ("input_damped", None)])
        super().__init__(model, rate, layout, memory_size=law.memory_size, acceleration_input=True)
        self.law = law
        self.variant = variant
        self.level_labels = level_labels
        self._coords = model.coordinates
        self._input_order = self._coords.input_order
        self._gain_vector = gains.vector(law.sizes)
        self._bem_model_index = np.argsort(law.perm[n:] - n)  # cascade → model order, unactuated
        self._gain_index = self.DeclareNumericParameter(BasicVector(self._gain_vector))
        self._fast_context = law._fast
        act = model.actuator
        self._scalar_input = (float(act.gain[0]), float(act.velocity_coefficient[0])) \
            if (n == 1 and np.array_equal(self._input_order, np.eye(1))
                and type(model).input_from_force is DynamicsModel.input_from_force) else None
        self._identity_orders = law._identity_perm and np.array_equal(self._bem_model_index, np.arange(model.m))
        # The flat cascade's lean step: floats end to end, diagnostics written once (docs/controllers.md#lean-ceic).
        self._lean_flat = variant == "flat" and self._identity_orders and self._scalar_input is not None
        self._converged_index = layout.index("bem_converged")

    @property
    def bem_step_tolerance(self) -> float:
        """The BEM acceptance tolerance of the law (rad)."""
        return self.law.bem_step_tolerance

    def use_exact_bem(self):
        """Solve the BEMs to 1e-11 rad (analysis)."""
        self.law.bem_step_tolerance = 1e-11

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
        value = self.memory(context)
        for i in range(1, law.L):
            s, e = law.bounds[i]
            value[law.mem[("prev", i)]] = guess[s - self.n:e - self.n]
            value[law.mem[("prev2", i)]] = guess[s - self.n:e - self.n]
        value[0] = -1.0
        self.set_memory(context, value)

    def step(self, context, x, ref, acc, var, u, diagnostics, memory):
        """The cascade's step (:meth:`~.core.CascadeCore.step`) and its diagnostics.

        Parameters
        ----------
        context : Context
            This system's context.
        x, ref, acc, var : ndarray or None
            The inputs (:meth:`ControllerBase.step`).
        u, diagnostics, memory : ndarray
            Written in place.
        """
        n, N, law = self.n, self.N, self.law
        c = self._coords
        q = c.to_model(x[:N])
        v = c.to_model(x[N:])
        if acc is not None:
            acc = c.to_model(acc)
        gains = context.get_numeric_parameter(self._gain_index).get_value()
        if self._lean_flat:
            self._step_flat(context, q, v, ref, acc, gains, u, diagnostics, memory)
            return
        out = law.step(q, v, ref, gains, memory, acc, self.plant_context(context) if self._fast_context else None)
        converged = out["converged"]
        if self._scalar_input:
            if not self._scalar_u(float(out["tau"][0]), float(v[0]), u):
                converged = False
        else:
            u_new = self.model.input_from_force(out["tau"], v[:n])
            if math.isfinite(float(u_new @ u_new)):
                u[:] = self._input_order @ u_new
            else:
                converged = False
        if self._identity_orders:
            values = (out["bem"].tolist() + out["e"].tolist() + out["edot"].tolist() + out["v_des"].tolist()
                      + out["v_int"].tolist())
        else:
            values = (out["bem"][self._bem_model_index].tolist() + out["e"].tolist() + out["edot"].tolist()
                      + out["v_des"].tolist() + out["v_int"][law.inv_perm].tolist())
        for lev in out["levels"]:
            values += (lev[0], float(lev[1]), float(lev[2]))
        for cond in out["conds"]:
            values += cond
        values += (max((lev[0] for lev in out["levels"]), default=0.0), float(converged),
                   out["backward_residual"], float(out["damped"]))
        _write_diagnostics(diagnostics, values)

    def _scalar_u(self, tau: float, v_a: float, u) -> bool:
        """n = 1: ``u = (τ + c q̇_a) / g`` in floats (the input map's operations).

        Returns ``False`` (``u`` held) when the input is not finite.
        """
        g, cv = self._scalar_input
        u0 = (tau + cv * v_a) / g
        if math.isfinite(u0):
            u[0] = u0
            return True
        return False

    def _step_flat(self, context, q, v, ref, acc, gains, u, diagnostics, memory):
        """:meth:`step` of the flat cascade in floats: the same numbers, no intermediate arrays or dicts.

        One plant state and one ``D``, ``H`` per step (:meth:`~.core.CascadeCore.dynamics_lists`),
        the law's straight-line program, one write of the diagnostics
        (docs/controllers.md#lean-ceic).

        Parameters
        ----------
        context : Context
            This system's context.
        q, v : (N,) ndarray
            Positions and velocities, controller coordinates.
        ref, acc : ndarray or None
            The reference and the accelerations (controller coordinates) or None.
        gains : (2N,) ndarray
            The context's gains.
        u, diagnostics, memory : ndarray
            Written in place.
        """
        law = self.law
        samples = memory[0]
        if law._plant_program is not None:
            tau, damped, values = law._flat_values(q, v, ref, gains, memory, plant_context=self.plant_context(context))
        else:
            D, H = law.dynamics_lists(q, v, acc, self.plant_context(context) if self._fast_context else None)
            tau, damped, values = law._flat_values(q, v, ref, gains, memory, D, H)
        memory[0] = 2.0 if samples >= 1 else 1.0
        if not self._scalar_u(tau, float(v[0]), u):
            values[self._converged_index] = 0.0
        _write_diagnostics(diagnostics, values)


def _write_diagnostics(diagnostics, values):
    """Write the diagnostics; a non-finite entry is logged as 1e300 (never NaN in the state)."""
    diagnostics[:] = values
    if not math.isfinite(float(diagnostics @ diagnostics)):
        diagnostics[~np.isfinite(diagnostics)] = 1e300
