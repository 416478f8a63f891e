"""The CEIC controller as a Drake ``LeafSystem`` (docs/controllers.md#ceic)."""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import BasicVector

from eic_drake.dynamics import DynamicsModel
from eic_drake.errors import ConfigurationError
from eic_drake.controllers.base import ControllerBase, DiagnosticsLayout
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
        out = law.step(q, v, ref, gains, memory, acc, self.plant_context(context) if self._fast_context else None)
        u_new = self.model.input_from_force(out["tau"], v[:n])
        converged = out["converged"]
        if math.isfinite(float(u_new @ u_new)):
            u[:] = self._input_order @ u_new
        else:
            converged = False
        values = (out["bem"][self._bem_model_index].tolist() + out["e"].tolist() + out["edot"].tolist()
                  + out["v_des"].tolist() + out["v_int"][law.inv_perm].tolist())
        for lev in out["levels"]:
            values += (lev[0], float(lev[1]), float(lev[2]))
        for cond in out["conds"]:
            values += cond
        values += (max((lev[0] for lev in out["levels"]), default=0.0), float(converged),
                   out["backward_residual"], float(out["damped"]))
        diagnostics[:] = values
        if not math.isfinite(float(diagnostics @ diagnostics)):
            diagnostics[~np.isfinite(diagnostics)] = 1e300
