"""Encoder sensor: quantised, noisy, optionally delayed joint positions, from Drake primitives.

``y_k = δ ⊙ round(q(t_k) / δ) + σ w_k``, delayed by ``d`` control periods
(docs/simulation.md#sensors). The block is a sub-diagram of Drake's own systems. When
every joint is quantised (every shipped robot)::

    plant_state ─► AffineSystem a = [diag(1/δ) 0] x + ½ ─┬─► WrapToSystem w ─► Gain(−1) ─┐
                                                          └──────────────────► Adder ◄────┘ ⌊a⌋
    ⌊a⌋, w_k ─► Multiplexer ─► MatrixGain [diag(δ) σI] ─► delay ─► measured_positions

(``w_k``: the ``TrajectorySource`` of a :class:`NoiseSequence`, or a ``RandomSource``)

(without noise the last gain is ``Gain(δ)``): ``y = δ floor(q / δ + ½)`` as in
:class:`PrimitiveQuantizer`, with the noise added in the same rounding. Otherwise::

    plant_state ─► Demultiplexer ─q─► Quantizer (Python, some δ = 0) ─► Adder ◄─ Gain σ ◄─ w_k
                                                                          └─► delay ─► measured_positions

- the quantiser ``y = δ floor(q / δ + ½)``: Drake has no quantiser block;
  :class:`PrimitiveQuantizer` is the five-primitive form, :class:`Quantizer` the small
  Python block used when some joints are passed through (``δ = 0``);
- ``w_k`` comes from a ``RandomSource`` sampled every period; its stream is seeded by
  :meth:`EncoderSensor.seed_noise` (``SetRandomContext`` with a ``RandomGenerator(seed)``),
  so a run is repeatable. By default the same samples are drawn before the run
  (:func:`gaussian_samples`) and played by a ``TrajectorySource`` (:class:`NoiseSequence`):
  no per-period unrestricted update, the same numbers for every discrete consumer
  (docs/simulation.md#the-pre-drawn-noise);
- the delay is a ``ZeroOrderHold`` (``d = 1``) or a ``DiscreteTimeDelay`` of ``d − 1``
  steps (a discrete consumer updating at ``t_k`` reads the held value, i.e. the sample
  of ``t_{k−d}``); without delay the output feeds through, so a controller updating at
  ``t_k`` sees ``y_k``.

Absent parts (no quantisation, no noise, no delay) are left out of the sub-diagram.
"""

from __future__ import annotations

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (Adder, AffineSystem, Demultiplexer, DiscreteTimeDelay, Gain, MatrixGain,
                                        Multiplexer, PassThrough, RandomSource, TrajectorySource, WrapToSystem,
                                        ZeroOrderHold)
from pydrake.trajectories import PiecewisePolynomial

from .errors import ConfigurationError


#: Seconds of noise a noisy encoder draws when it is built; runs ask for more
#: (:meth:`EncoderSensor.cover_noise`, called by :func:`~eic_drake.simulation.simulate`).
NOISE_HORIZON = 30.0


def gaussian_samples(num_samples: int, size: int, seed: int) -> np.ndarray:
    """The samples of a seeded Gaussian ``RandomSource`` of ``size`` outputs, drawn at once.

    Row 0 is what ``RandomSource(kGaussian, size, T)`` holds after
    ``SetRandomContext(context, RandomGenerator(seed))``, row ``k`` what it holds after its
    ``k``-th periodic update. Drake's source draws its outputs one after another from one
    generator and one ``std::normal_distribution`` kept in its state, so the first
    ``num_samples · size`` draws of one source of that many outputs, seeded the same way,
    are these rows (docs/simulation.md#sensors). Like any ``RandomSource``, the one built
    here takes a number from Drake's counter of default seeds; that matters only for a
    source never seeded by ``SetRandomContext``.

    Parameters
    ----------
    num_samples : int
        Rows (>= 1).
    size : int
        Outputs of the source (>= 1).
    seed : int
        Seed of the ``RandomGenerator`` given to ``SetRandomContext``.

    Returns
    -------
    (num_samples, size) ndarray
    """
    num_samples, size = int(num_samples), int(size)
    if num_samples < 1 or size < 1:
        raise ConfigurationError(f"gaussian_samples needs num_samples, size >= 1, got {num_samples}, {size}")
    source = RandomSource(RandomDistribution.kGaussian, num_samples * size, 1.0)
    context = source.CreateDefaultContext()
    source.SetRandomContext(context, RandomGenerator(int(seed)))
    return context.get_discrete_state_vector().CopyToVector().reshape(num_samples, size)


class NoiseSequence:
    """A seeded Gaussian noise drawn before the run and played by a ``TrajectorySource``.

    For a consumer that reads it in a discrete update at ``t_k = k T``, it is the
    ``RandomSource`` of the same size and period seeded with ``RandomGenerator(seed)``: the
    source's unrestricted update at ``t_k`` runs before the discrete updates at ``t_k``, so
    they read row ``k + 1`` of :func:`gaussian_samples`. The trajectory is a zero-order hold
    with that row on ``[t_k − T/2, t_k + T/2)``, and ``NaN`` after the drawn horizon.

    What differs: a publish at ``t_k`` (a logger) reads row ``k`` from the ``RandomSource``
    (it runs before the updates at ``t_k``) but row ``k + 1`` here, the sample the discrete
    consumers read. Without a delay line the logged estimate is therefore the one the law
    read (docs/simulation.md#the-pre-drawn-noise).

    Parameters
    ----------
    size : int
        Outputs.
    period : float
        Sampling period ``T`` (s).
    seed : int
        Seed of the stream.
    horizon : float, optional
        Seconds drawn at construction (default :data:`NOISE_HORIZON`; :meth:`cover` draws
        more).
    """

    def __init__(self, size: int, period: float, seed: int, horizon: float | None = None):
        self.size, self.period, self.seed = int(size), float(period), int(seed)
        if not (np.isfinite(self.period) and self.period > 0):
            raise ConfigurationError(f"noise period must be positive, got {period}")
        self.samples = 0
        self.source = TrajectorySource(self._trajectory(self._count(NOISE_HORIZON if horizon is None else horizon)))

    def _count(self, t_end: float) -> int:
        # Updates at t_0 .. t_K with K = floor(t_end / T), and one more.
        return int(np.floor(float(t_end) / self.period + 1e-9)) + 2

    def _trajectory(self, count: int):
        rows = gaussian_samples(count + 1, self.size, self.seed)
        values = np.hstack([rows[1:].T, np.full((self.size, 2), np.nan)])
        breaks = (np.arange(count + 2) - 0.5) * self.period
        self.samples = count
        return PiecewisePolynomial.ZeroOrderHold(breaks, values)

    def covered_until(self) -> float:
        """The last update time ``t_k`` the drawn samples cover (s)."""
        return (self.samples - 1) * self.period

    def cover(self, t_end: float) -> None:
        """Draw the samples of every update up to ``t_end`` if they are not drawn yet.

        The stream is drawn again from its seed, longer: the samples already drawn keep
        their values, so a context in use reads the same numbers.

        Parameters
        ----------
        t_end : float
            Last time a run reaches (s).
        """
        if not np.isfinite(t_end):
            raise ConfigurationError(f"the noise can only be drawn up to a finite time, got {t_end}")
        count = self._count(t_end)
        if count > self.samples:
            self.source.UpdateTrajectory(self._trajectory(count))


class Quantizer(LeafSystem):
    """Stateless quantiser ``y_i = δ_i floor(q_i / δ_i + ½)`` (``δ_i = 0``: ``y_i = q_i``).

    Input ``u`` (N), output ``y`` (N), direct feedthrough. Drake has no quantiser block,
    and a state-less ``SymbolicVectorSystem`` aborts inside a continuous diagram
    (``DoCalcTimeDerivatives``), so this one is a small ``LeafSystem``.

    Parameters
    ----------
    step : (N,) array_like
        Quantisation step per position (0 = none).
    """

    def __init__(self, step):
        super().__init__()
        self._step = np.asarray(step, float).ravel()
        self._on = self._step > 0
        self._all = bool(np.all(self._on))
        self._safe = np.where(self._on, self._step, 1.0)
        n = len(self._step)
        self.DeclareVectorInputPort("u", n)
        self.DeclareVectorOutputPort("y", n, self._calc, prerequisites_of_calc={self.all_input_ports_ticket()})

    def quantize(self, q) -> np.ndarray:
        """``δ floor(q / δ + ½)`` per entry (entries with ``δ = 0`` unchanged).

        Parameters
        ----------
        q : (N,) array_like
            Values to quantise.
        """
        q = np.asarray(q, float)
        y = self._safe * np.floor(q / self._safe + 0.5)
        return y if self._all else np.where(self._on, y, q)

    def _calc(self, context, output):
        output.SetFromVector(self.quantize(self.get_input_port(0).Eval(context)))


class PrimitiveQuantizer(Diagram):
    """``y = δ floor(q / δ + ½)`` per entry from C++ primitives (every ``δ_i > 0``).

    ``a = q / δ + ½`` (an ``AffineSystem`` without state, ``D = diag(1/δ)``), its
    fractional part ``w = a − floor(a)`` (a ``WrapToSystem`` to ``[0, 1)``), then
    ``y = δ (a − w)`` (``Gain(−1)``, ``Adder``, ``Gain(δ)``). ``a − w`` is ``floor(a)``
    exactly, so ``y`` equals :meth:`Quantizer.quantize` bit for bit except where
    ``q / δ + ½`` is within one rounding of an integer (an exact tie, where
    ``q · (1/δ)`` and ``q / δ`` may round to the two neighbours). Input ``u``, output
    ``y``, direct feedthrough, no state (docs/simulation.md#sensors).

    Parameters
    ----------
    step : (N,) array_like
        Quantisation step per entry (all > 0).
    """

    def __init__(self, step):
        super().__init__()
        step = np.asarray(step, float).ravel()
        if not np.all(step > 0) or not np.all(np.isfinite(step)):
            raise ConfigurationError("PrimitiveQuantizer needs every quantisation step finite and > 0 "
                                     "(use Quantizer to pass some entries through)")
        n = step.size
        b = DiagramBuilder()
        scale = b.AddNamedSystem("scale", AffineSystem(np.zeros((0, 0)), np.zeros((0, n)), np.zeros(0),
                                                       np.zeros((n, 0)), np.diag(1.0 / step), np.full(n, 0.5)))
        frac = b.AddNamedSystem("fraction", WrapToSystem(n))
        for i in range(n):
            frac.set_interval(i, 0.0, 1.0)
        neg = b.AddNamedSystem("negate", Gain(-1.0, n))
        floor = b.AddNamedSystem("floor", Adder(2, n))
        out = b.AddNamedSystem("step", Gain(step))
        b.Connect(scale.get_output_port(), frac.get_input_port())
        b.Connect(frac.get_output_port(), neg.get_input_port())
        b.Connect(scale.get_output_port(), floor.get_input_port(0))
        b.Connect(neg.get_output_port(), floor.get_input_port(1))
        b.Connect(floor.get_output_port(), out.get_input_port())
        b.ExportInput(scale.get_input_port(), "u")
        b.ExportOutput(out.get_output_port(), "y")
        b.BuildInto(self)
        self._step = step


class EncoderSensor(Diagram):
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
        Seed of the noise stream (:meth:`seed_noise`). The pre-drawn stream is drawn here for
        this seed (:class:`NoiseSequence`).
    initial_positions : (N,) array_like, optional
        Value held in the delay line before the first samples when
        :meth:`set_initial_positions` is called without positions (default zeros).
    predraw_noise : bool
        Play the noise from a :class:`NoiseSequence` (default: the same numbers for every
        discrete consumer, no per-period update); ``False``: the ``RandomSource``.
    """

    def __init__(self, num_positions: int, period: float, quantization, noise_std: float = 0.0,
                 delay_steps: int = 0, seed: int = 0, initial_positions=None, predraw_noise: bool = True):
        super().__init__()
        N = int(num_positions)
        step = np.asarray(quantization, float).reshape(N)
        if not (period > 0 and np.isfinite(period)):
            raise ConfigurationError(f"encoder period must be positive, got {period}")
        if np.any(~np.isfinite(step)) or np.any(step < 0) or not (np.isfinite(noise_std) and noise_std >= 0) \
                or int(delay_steps) < 0:
            raise ConfigurationError("encoder quantisation, noise and delay must be finite and >= 0")
        self._n = N
        self._period = float(period)
        self._step = step
        self._noise_std = float(noise_std)
        self._delay = int(delay_steps)
        self._seed = int(seed)
        self._predraw = bool(predraw_noise)
        builder = DiagramBuilder()
        self._noise = None  # the RandomSource (predraw_noise=False)
        self.noise_sequence = None  # the NoiseSequence (when pre-drawn)
        if np.all(step > 0):
            signal = self._fused_quantizer(builder, N, step)
        else:
            split = builder.AddNamedSystem("positions", Demultiplexer([N, N]))
            builder.ExportInput(split.get_input_port(), "plant_state")
            signal = split.get_output_port(0)
            if np.any(step > 0):
                quant = builder.AddNamedSystem("quantizer", Quantizer(step))
                builder.Connect(signal, quant.get_input_port(0))
                signal = quant.get_output_port(0)
            if self._noise_std > 0:
                noise = self._noise_source(builder, N)
                gain = builder.AddNamedSystem("noise_std", Gain(self._noise_std, N))
                add = builder.AddNamedSystem("add_noise", Adder(2, N))
                builder.Connect(noise, gain.get_input_port())
                builder.Connect(signal, add.get_input_port(0))
                builder.Connect(gain.get_output_port(), add.get_input_port(1))
                signal = add.get_output_port()
            if signal is split.get_output_port(0):
                through = builder.AddNamedSystem("exact", PassThrough(N))
                builder.Connect(signal, through.get_input_port())
                signal = through.get_output_port()
        self._hold = None
        if self._delay == 1:
            self._hold = builder.AddNamedSystem("delay", ZeroOrderHold(self._period, N))
        elif self._delay > 1:
            self._hold = builder.AddNamedSystem("delay", DiscreteTimeDelay(self._period, self._delay - 1, N))
        if self._hold is not None:
            builder.Connect(signal, self._hold.get_input_port())
            signal = self._hold.get_output_port()
        builder.ExportOutput(signal, "measured_positions")
        builder.BuildInto(self)
        self._initial = None if initial_positions is None else np.asarray(initial_positions, float).reshape(N)

    def _fused_quantizer(self, builder, N, step):
        """Quantiser and noise from 5–6 C++ primitives reading the plant state (every ``δ_i > 0``).

        :class:`PrimitiveQuantizer`'s arithmetic with two blocks fewer: the scale
        ``a = [diag(1/δ) 0] x + ½`` reads ``[q; q̇]`` itself (no ``Demultiplexer``), and with
        noise the last step is one ``MatrixGain`` ``[diag(δ) σI]`` on ``[⌊a⌋; w]``, which
        rounds as ``Gain(δ)``, ``Gain(σ)`` and ``Adder`` did (two products, one sum,
        docs/simulation.md#sensors).
        """
        scale = builder.AddNamedSystem("scale", AffineSystem(
            np.zeros((0, 0)), np.zeros((0, 2 * N)), np.zeros(0), np.zeros((N, 0)),
            np.hstack([np.diag(1.0 / step), np.zeros((N, N))]), np.full(N, 0.5)))
        builder.ExportInput(scale.get_input_port(), "plant_state")
        frac = builder.AddNamedSystem("fraction", WrapToSystem(N))
        for i in range(N):
            frac.set_interval(i, 0.0, 1.0)
        neg = builder.AddNamedSystem("negate", Gain(-1.0, N))
        floor = builder.AddNamedSystem("floor", Adder(2, N))
        builder.Connect(scale.get_output_port(), frac.get_input_port())
        builder.Connect(frac.get_output_port(), neg.get_input_port())
        builder.Connect(scale.get_output_port(), floor.get_input_port(0))
        builder.Connect(neg.get_output_port(), floor.get_input_port(1))
        if self._noise_std > 0:
            noise = self._noise_source(builder, N)
            stack = builder.AddNamedSystem("floor_and_noise", Multiplexer([N, N]))
            out = builder.AddNamedSystem("step_and_noise", MatrixGain(
                np.hstack([np.diag(step), self._noise_std * np.eye(N)])))
            builder.Connect(floor.get_output_port(), stack.get_input_port(0))
            builder.Connect(noise, stack.get_input_port(1))
            builder.Connect(stack.get_output_port(0), out.get_input_port())
        else:
            out = builder.AddNamedSystem("step", Gain(step))
            builder.Connect(floor.get_output_port(), out.get_input_port())
        return out.get_output_port()

    def _noise_source(self, builder, N):
        """The output port of ``w_k``: the pre-drawn samples (:class:`NoiseSequence`), or a ``RandomSource``.

        Every consumer at ``t_k`` then reads the same sample: the delay line's or the
        estimator's discrete update and, without delay, the loggers' publish through the
        estimator's feedthrough. (A ``RandomSource`` shows that publish the sample before its
        update, so its logged estimate is not the one the law read: docs/simulation.md#the-pre-drawn-noise.)
        ``predraw_noise=False`` keeps the ``RandomSource``.
        """
        if self._predraw:
            self.noise_sequence = NoiseSequence(N, self._period, self._seed)
            return builder.AddNamedSystem("noise", self.noise_sequence.source).get_output_port()
        self._noise = builder.AddNamedSystem("noise", RandomSource(RandomDistribution.kGaussian, N, self._period))
        return self._noise.get_output_port()

    def cover_noise(self, t_end: float) -> None:
        """Make the pre-drawn noise reach ``t_end`` (s); no effect without it.

        Parameters
        ----------
        t_end : float
            Last time a run of this sensor reaches.
        """
        if self.noise_sequence is not None:
            self.noise_sequence.cover(t_end)

    def measure(self, q, w=None):
        """The measurement of positions ``q`` before the delay: ``δ round(q / δ) + σ w``.

        Parameters
        ----------
        q : (N,) array_like
            True positions (plant order).
        w : (N,) array_like, optional
            Standard-normal noise sample (default: none).

        Returns
        -------
        (N,) ndarray
        """
        y = Quantizer(self._step).quantize(q)
        if w is not None and self._noise_std > 0:
            y = y + self._noise_std * np.asarray(w, float)
        return y

    def seed_noise(self, context, seed=None):
        """Seed the noise stream: check the pre-drawn noise's seed, or ``SetRandomContext`` of the ``RandomSource``.

        Parameters
        ----------
        context : Context
            This system's context.
        seed : int, optional
            Seed (default: the one given at construction). The pre-drawn noise is drawn for
            the construction seed: another seed is an error. No effect without noise.
        """
        if self.noise_sequence is not None:
            if seed is not None and int(seed) != self.noise_sequence.seed:
                raise ConfigurationError(
                    f"this encoder's noise was drawn for seed {self.noise_sequence.seed}, not {int(seed)}: "
                    "build the sensor (the loop) with the seed")
            return
        if self._noise is not None:
            sub = self.GetMutableSubsystemContext(self._noise, context)
            self._noise.SetRandomContext(sub, RandomGenerator(self._seed if seed is None else int(seed)))

    def set_initial_positions(self, context, q0=None):
        """Fill the delay line with ``q0`` (no effect without delay).

        Parameters
        ----------
        context : Context
            This system's context.
        q0 : (N,) array_like, optional
            Initial positions (plant order); default ``initial_positions`` or zeros.
        """
        if self._hold is None:
            return
        sub = self.GetMutableSubsystemContext(self._hold, context)
        if q0 is None:
            q0 = self._initial if self._initial is not None else np.zeros(self._n)
        q0 = np.asarray(q0, float).reshape(self._n)
        state = sub.get_mutable_discrete_state_vector()
        state.SetFromVector(np.tile(q0, state.size() // self._n))
