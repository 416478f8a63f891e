"""A minimal controller on the contract: linear state feedback (docs/controllers.md#an-example-controller).

It is the template for a new controller: one class, ``super().__init__`` with the model, the
rate and the diagnostics fields, and a :meth:`step` that writes ``u`` and the diagnostics.
"""

from __future__ import annotations

import numpy as np

from ..dynamics import DynamicsModel
from .base import ControllerBase, DiagnosticsLayout
from .lqr import design_lqr


class StateFeedback(ControllerBase):
    """``u = u* − K (x − x^d)``, ``x^d = [q_a^d; 0; q̇_a^d; 0]``, ``K`` by Drake's discrete LQR.

    Parameters
    ----------
    model : DynamicsModel
        The design model (controller coordinates).
    rate : float
        Control rate (Hz).
    Q_diag, R_diag : sequence of float
        LQR weights for ``[q; q̇]`` and ``u``.
    """

    def __init__(self, model: DynamicsModel, rate: float, Q_diag, R_diag):
        super().__init__(model, rate, DiagnosticsLayout([("e", model.coordinate_names)]), acceleration_input=False)
        self.K, self.u_star, _, _ = design_lqr(model, self.period, Q_diag, R_diag)

    def step(self, context, x, ref, acc, var, u, diagnostics, memory):
        """``u = u* − K (x − x^d)`` (plant actuation order); diagnostics ``e = q − q^d``.

        Parameters
        ----------
        context : Context
            This system's context.
        x, ref, acc, var : ndarray or None
            The inputs.
        u, diagnostics, memory : ndarray
            Written in place.
        """
        n, N, c = self.n, self.N, self.model.coordinates
        e = np.concatenate((c.to_model(x[:N]), c.to_model(x[N:])))
        e[:n] -= ref[:n]
        e[N:N + n] -= ref[n:2 * n]
        u[:] = c.input_order @ (self.u_star - self.K @ e)
        diagnostics[:] = e[:N]
