"""Encoder sensor: quantised, noisy, optionally delayed joint positions (SPEC.md 5).

``y_k = δ ⊙ round(q(t_k) / δ) + σ w_k`` with ``w_k`` standard normal, sampled at the control
rate. The noise sequence is a constant table drawn from ``seed`` when the system is built
and indexed by the sample number ``k = round(t / T)``, so a run is repeatable and no
Python attribute changes during simulation. With ``delay_steps = d > 0`` the output is
the measurement taken ``d`` periods earlier (a shift register in the discrete state);
with ``d = 0`` the output is computed from the current plant state (direct feedthrough),
so a controller updating at ``t_k`` sees ``y_k``.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

_TABLE_LENGTH = 1 << 16


class EncoderSensor(LeafSystem):
    """Joint encoders. Input ``plant_state`` ([q; q̇], plant order); output ``measured_positions``.

    Parameters
    ----------
    num_positions : int
        Plant positions N (the input has 2N entries, the output N).
    period : float
        Sampling period (s), the control period.
    quantization : (N,) array_like
        Step per position (0 = none).
    noise_std : float
        Standard deviation of the additive Gaussian noise.
    delay_steps : int
        Periods of delay (0 = none).
    seed : int
        Seed of the noise table.
    initial_positions : (N,) array_like, optional
        Value held in the delay line before the first samples.
    """

    def __init__(self, num_positions: int, period: float, quantization, noise_std: float = 0.0,
                 delay_steps: int = 0, seed: int = 0, initial_positions=None):
        super().__init__()
        self._n = num_positions
        self._period = float(period)
        self._step = np.asarray(quantization, float).reshape(num_positions)
        self._quantize = bool(np.any(self._step > 0))
        self._safe_step = np.where(self._step > 0, self._step, 1.0)
        self._quantized = self._step > 0
        self._all_quantized = bool(np.all(self._quantized))
        self._noise = (noise_std * np.random.default_rng([seed, 104729]).standard_normal((_TABLE_LENGTH, num_positions))
                       if noise_std > 0 else None)
        self._delay = int(delay_steps)
        self.DeclareVectorInputPort("plant_state", 2 * num_positions)
        if self._delay == 0:
            self.DeclareVectorOutputPort("measured_positions", num_positions, self._calc_now,
                                         prerequisites_of_calc={self.all_input_ports_ticket(), self.time_ticket()})
        else:
            init = np.zeros(num_positions) if initial_positions is None else np.asarray(initial_positions, float)
            self._buffer = self.DeclareDiscreteState(np.tile(init, self._delay))
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._shift)
            self.DeclareVectorOutputPort("measured_positions", num_positions, self._calc_delayed,
                                         prerequisites_of_calc={self.xd_ticket()})

    def measure(self, q, t):
        """The measurement of positions ``q`` at time ``t`` (quantisation and noise).

        Parameters
        ----------
        q : (N,) array_like
            True positions (plant order).
        t : float
            Sample time (s): selects the noise-table row ``round(t / period)``.

        Returns
        -------
        (N,) ndarray
        """
        y = np.asarray(q, float)
        if self._quantize:
            y = np.where(self._quantized, np.round(y / self._safe_step) * self._safe_step, y) \
                if not self._all_quantized else np.round(y / self._safe_step) * self._safe_step
        if self._noise is not None:
            y = y + self._noise[int(round(t / self._period)) % _TABLE_LENGTH]
        return y

    def _calc_now(self, context, output: BasicVector):
        x = self.get_input_port(0).Eval(context)
        output.SetFromVector(self.measure(x[: self._n], context.get_time()))

    def _shift(self, context, discrete_state):
        x = self.get_input_port(0).Eval(context)
        buf = context.get_discrete_state(self._buffer).get_value()
        y = self.measure(x[: self._n], context.get_time())
        new = np.concatenate([buf[self._n:], y]) if self._delay > 1 else y
        discrete_state.get_mutable_vector(self._buffer).SetFromVector(new)

    def _calc_delayed(self, context, output: BasicVector):
        buf = context.get_discrete_state(self._buffer).get_value()
        output.SetFromVector(buf[: self._n])

    def set_initial_positions(self, context, q0):
        """Fill the delay line with ``q0`` (no effect without delay).

        Parameters
        ----------
        context : Context
            This system's context.
        q0 : (N,) array_like
            Initial positions (plant order).
        """
        if self._delay:
            context.get_mutable_discrete_state(self._buffer).SetFromVector(np.tile(np.asarray(q0, float), self._delay))
