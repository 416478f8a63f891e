"""Consistent identification of the acceleration terms: instrumental variables (docs/gp.md#instrumental-variables).

The ``structured`` GP learns ``A(q)`` by least squares on closed-loop data, whose regressor
``q̂̈`` (differentiated, quantised, noisy encoder data) carries the same noise ``n`` as the
target ``H^e = F u − D̄ q̂̈ − H̄``: the classic errors-in-variables attenuation, the Furuta's
``D̂_aa`` comes out 0.011–0.017 V s² against the robot's 0.046–0.065. The data run's
excitation, however, is *known*: the reference, the unactuated target and the input dither
are sums of sinusoids of time (:class:`~eic_drake.gp.data.DataSettings`), independent of
the noise. They are the instruments ``Z`` (``sin ω t, cos ω t`` of every excitation frequency
of each data run, and a constant per run) of a two-stage least squares (2SLS) fit,

    β_c = argmin ‖P_Z (y_c − Φ_c β)‖²,   P_Z = Z (ZᵀZ)⁻¹ Zᵀ,

of a physical basis per channel ``c``,

    Φ_c = [q̈_j (the channel's acceleration columns), h_c(q, q̇), q̇_c, tanh(q̇_c / v_s), 1],

``h_c = H_URDF,c`` with ``H_URDF = C(q, q̇) q̇ − τ_g(q)`` the URDF's Coriolis, centrifugal and gravity terms
(``MultibodyPlant.CalcBiasTerm`` minus ``CalcGravityGeneralizedForces``, the nominal plant
without the reality gap: its shape, the scale is ``β``) in the unactuated rows: after a
push the arm's centrifugal term on the pendulum is as large as gravity and a basis without
it puts the balance equilibrium far off. The actuated rows take the gravity ``g_c(q) = −τ_g``
alone: there the 2SLS coefficient of the Coriolis feature is not physical (Furuta: −42
against the motor's 1/a = 7.8 V / N m; squared noisy velocities are errors-in-variables a
linear IV does not remove) and the GP takes that part. ``q̇_c`` the
viscous / back-EMF term and ``tanh`` a smooth Coulomb term. The columns of ``β`` on the
accelerations are a constant correction ``A_iv`` of ``D̄``; the rest is a parametric part of
``H̄``. A GP with no acceleration terms is then fitted to the remainder ``y − Φ β`` (it
decays to 0 away from the data, leaving the physical basis; Rasmussen & Williams §2.7's
explicit basis functions with ``β`` from 2SLS instead of generalised least squares).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigurationError, ModelError
from .memo import MEMO_QUERIES, QueryMemo  # noqa: F401  (MEMO_QUERIES: the documented name)

#: Velocity scale of the smooth Coulomb feature ``tanh(q̇ / v_s)`` (rad/s).
COULOMB_VELOCITY = 0.05


def excitation_frequencies(settings, variation) -> list:
    """Angular frequencies (rad/s) of the known excitation of one data run.

    Parameters
    ----------
    settings : DataSettings
        The data settings (``reference``, ``unactuated_target``, ``dither``).
    variation : sequence of float
        The run's ``[amplitude, frequency, phase]`` factors of the reference.
    """
    w = float((list(variation) + [1.0, 1.0])[1])
    freqs = [float(t[1]) * w for terms in settings.reference for t in terms]
    freqs += [float(t[1]) for group in (settings.unactuated_target, settings.dither) for terms in group for t in terms]
    out = []
    for f in freqs:
        if f > 0 and not any(abs(f - g) < 1e-9 for g in out):
            out.append(f)
    return out


def run_index(t) -> np.ndarray:
    """Index of the data run of every sample (the logs restart their time at 0).

    Parameters
    ----------
    t : (T,) array_like
        Times within each run, concatenated.
    """
    t = np.asarray(t, float)
    return np.concatenate([[0], np.cumsum(np.diff(t) < 0)]).astype(int)


def instruments(t, settings) -> np.ndarray:
    """``Z`` (T × K): per data run, ``sin ω t, cos ω t`` of its excitation frequencies and 1.

    Each run's columns are zero outside it (block-diagonal), so runs with different
    frequency factors keep their own instruments.

    Parameters
    ----------
    t : (T,) array_like
        Times within each run (:class:`~eic_drake.gp.data.DataLog`'s ``t``).
    settings : DataSettings
        The data settings (``runs`` and the excitation terms).
    """
    t = np.asarray(t, float)
    runs = list(settings.runs or [[1.0, 1.0, 0.0]])
    idx = run_index(t)
    if idx.max() >= len(runs):
        raise ConfigurationError(f"the data log has {idx.max() + 1} runs, the settings {len(runs)}")
    blocks = []
    for r, variation in enumerate(runs):
        mask = (idx == r).astype(float)
        cols = [mask]
        for w in excitation_frequencies(settings, variation):
            cols += [mask * np.sin(w * t), mask * np.cos(w * t)]
        blocks.append(np.column_stack(cols))
    return np.hstack(blocks)


class PhysicalBasis:
    """The basis ``Φ_c(q, q̇, q̈)`` of every channel (see the module docstring).

    Parameters
    ----------
    robot : str
        Shipped robot whose URDF gives the gravity shape ``g(q)``.
    acceleration_columns : sequence of sequence of int
        Per channel, the accelerations in its basis (plant order).
    """

    def __init__(self, robot: str, acceleration_columns):
        from ..robots import make_plant

        self.robot = robot
        self.columns = [list(map(int, c)) for c in acceleration_columns]
        self._plant = make_plant(robot)
        self._context = self._plant.CreateDefaultContext()
        self.N = self._plant.num_positions()
        if len(self.columns) != self.N:
            raise ModelError(f"{len(self.columns)} channels of acceleration columns for {self.N} coordinates")
        #: A channel is actuated when its own acceleration is in its basis.
        self.actuated = np.array([c in cols for c, cols in enumerate(self.columns)])

    #: Names of the non-acceleration features (in this order after the accelerations).
    FEATURES = ("bias", "velocity", "coulomb", "constant")

    def gravity(self, q) -> np.ndarray:
        """``g(q) = −τ_g(q)`` of the URDF (N,): the gravity term of ``H`` at ``q``.

        Parameters
        ----------
        q : (N,) array_like
            Plant positions.
        """
        self._plant.SetPositions(self._context, np.asarray(q, float))
        return -self._plant.CalcGravityGeneralizedForces(self._context)

    def bias(self, q, v) -> np.ndarray:
        """``H_URDF(q, q̇) = C(q, q̇) q̇ − τ_g(q)`` (N,): the URDF's Coriolis, centrifugal and
        gravity terms (``MultibodyPlant.CalcBiasTerm`` minus the gravity forces).

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        self._plant.SetPositions(self._context, np.asarray(q, float))
        self._plant.SetVelocities(self._context, np.asarray(v, float))
        return self._plant.CalcBiasTerm(self._context) - self._plant.CalcGravityGeneralizedForces(self._context)

    def rest(self, q, v) -> np.ndarray:
        """The non-acceleration features (N × 4): ``[h_c, q̇_c, tanh(q̇_c / v_s), 1]`` per channel,
        ``h_c = H_URDF,c(q, q̇)`` for an unactuated channel, ``g_c(q)`` for an actuated one.

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        v = np.asarray(v, float)
        h = np.where(self.actuated, self.gravity(q), self.bias(q, v))
        return np.column_stack([h, v, np.tanh(v / COULOMB_VELOCITY), np.ones(self.N)])

    def rest_batch(self, Q, V) -> np.ndarray:
        """:meth:`rest` on many samples (T × N × 4).

        Parameters
        ----------
        Q, V : (T, N) array_like
            Positions and velocities (plant order).
        """
        return np.array([self.rest(q, v) for q, v in zip(np.asarray(Q, float), np.asarray(V, float))])

    def design(self, c: int, rest, Aq) -> np.ndarray:
        """``Φ_c`` on many samples (T × (k_c + 4)).

        Parameters
        ----------
        c : int
            Channel.
        rest : (T, N, 4) array_like
            :meth:`rest_batch` of the samples.
        Aq : (T, N) array_like
            Accelerations (plant order).
        """
        return np.hstack([np.asarray(Aq, float)[:, self.columns[c]], np.asarray(rest)[:, c, :]])


def two_stage_least_squares(Phi, Z, y) -> np.ndarray:
    """``β = argmin ‖P_Z (y − Φ β)‖²`` (2SLS; ``P_Z`` the projection on the instruments' span).

    Consistent when ``Z`` is uncorrelated with the noise of ``y`` and of ``Φ`` and
    correlated with ``Φ`` (rank ``Z ≥`` rank ``Φ``).

    Parameters
    ----------
    Phi : (T, p) array_like
        Regressors.
    Z : (T, K) array_like
        Instruments, ``K ≥ p``.
    y : (T,) array_like
        Targets.

    Raises
    ------
    ModelError
        Fewer instruments than regressors, or non-finite data.
    """
    Phi, Z, y = np.asarray(Phi, float), np.asarray(Z, float), np.asarray(y, float)
    if Z.shape[1] < Phi.shape[1]:
        raise ModelError(f"2SLS needs at least as many instruments ({Z.shape[1]}) as regressors ({Phi.shape[1]})")
    if not (np.all(np.isfinite(Phi)) and np.all(np.isfinite(Z)) and np.all(np.isfinite(y))):
        raise ModelError("2SLS data contain non-finite values")
    Phi_hat = Z @ np.linalg.lstsq(Z, Phi, rcond=None)[0]
    return np.linalg.lstsq(Phi_hat, y, rcond=None)[0]


def acceleration_columns(actuated) -> list:
    """Per channel, the accelerations of its basis: every one for an actuated row, the
    actuated ones for an unactuated row (docs/gp.md#formulations: with its own ``q̈_u`` the
    unactuated row would vanish).

    Parameters
    ----------
    actuated : sequence of bool
        Actuated flags (plant order).
    """
    act = np.asarray(actuated, bool)
    N = len(act)
    return [list(range(N)) if act[c] else [j for j in range(N) if act[j]] for c in range(N)]


class ParametricPart:
    """``A_iv`` (N × N constant) and ``h(q, q̇) = Σ β_rest Φ_rest``: the 2SLS part of the model.

    Parameters
    ----------
    basis : PhysicalBasis
        The basis.
    beta : list of array_like
        Per channel ``β_c`` (the accelerations' coefficients first).
    """

    def __init__(self, basis: PhysicalBasis, beta):
        self.basis = basis
        self.beta = [np.asarray(b, float) for b in beta]
        N = basis.N
        self.A = np.zeros((N, N))
        self.w = np.zeros((N, len(PhysicalBasis.FEATURES)))
        for c, b in enumerate(self.beta):
            k = len(basis.columns[c])
            if b.shape != (k + len(PhysicalBasis.FEATURES),) or not np.all(np.isfinite(b)):
                raise ModelError(f"parametric part: channel {c} needs {k + 4} finite coefficients, got {b.shape}")
            self.A[c, basis.columns[c]] = b[:k]
            self.w[c] = b[k:]
        self._memo = QueryMemo()
        # the feature matrix of :meth:`terms`, its constant column set once (einsum reads it only)
        self._rest = np.empty((N, len(PhysicalBasis.FEATURES)))
        self._rest[:, 3] = 1.0
        self._actuated = basis.actuated.tolist()

    def terms(self, q, v):
        """``(A_iv, h(q, q̇))``, ``h_c = Σ_f w_cf Φ_rest,cf`` (:meth:`PhysicalBasis.rest`; docs/gp-speed.md#parametric-part).

        The same values as ``einsum(basis.rest(q, q̇), w)`` bit for bit, with three plant calls
        (positions, velocities set once; one gravity evaluation shared by the actuated and
        unactuated rows). The last :data:`MEMO_QUERIES` queries are remembered: a control
        period asks at the measured state twice (the estimator, then the law's model after
        its BEM candidates), and the second answer is the first (a pure function of
        ``(q, q̇)``: no simulation state).

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        q = np.asarray(q, float)
        v = np.asarray(v, float)
        key = QueryMemo.key(q, v)
        token = self.w.tobytes()  # coefficients changed in place: the answers are forgotten
        hit = self._memo.get(key, token)
        if hit is not None:
            return self.A, hit.copy()
        basis = self.basis
        plant, ctx = basis._plant, basis._context
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        g = plant.CalcGravityGeneralizedForces(ctx).tolist()
        bias = plant.CalcBiasTerm(ctx).tolist()
        rest = self._rest
        rest[:, 0] = [-gc if act else bc - gc for act, gc, bc in zip(self._actuated, g, bias)]
        rest[:, 1] = v
        rest[:, 2] = np.tanh(v / COULOMB_VELOCITY)
        h = np.einsum("cf,cf->c", rest, self.w)
        self._memo.put(key, h, token)
        return self.A, h.copy()

    def to_json(self) -> dict:
        """The part as JSON-able metadata (robot, columns, coefficients)."""
        return {"robot": self.basis.robot, "columns": self.basis.columns, "beta": [b.tolist() for b in self.beta]}

    @classmethod
    def from_json(cls, d: dict) -> "ParametricPart":
        """Rebuild from :meth:`to_json`.

        Parameters
        ----------
        d : dict
            The metadata.
        """
        return cls(PhysicalBasis(d["robot"], d["columns"]), d["beta"])


def fit_parametric(data, Y, robot: str, settings, usable=None) -> ParametricPart:
    """2SLS of every channel's basis on a data log with the excitation as instruments.

    Parameters
    ----------
    data : DataLog
        The data runs (``t``, ``q``, ``v``, ``a``, ``partition``).
    Y : (T, N) array_like
        Targets ``H^e``.
    robot : str
        The robot (gravity shape).
    settings : DataSettings
        The data settings (instruments).
    usable : array_like of int, optional
        Sample indices to use (default: all after ``settings.skip``).
    """
    idx = np.flatnonzero(np.asarray(data.t) >= settings.skip) if usable is None else np.asarray(usable, int)
    basis = PhysicalBasis(robot, acceleration_columns(data.partition.actuated))
    Z = instruments(data.t, settings)[idx]
    Z = Z[:, np.any(Z != 0, axis=0)]
    Y = np.asarray(Y, float)
    rest = basis.rest_batch(data.q[idx], data.v[idx])
    beta = [two_stage_least_squares(basis.design(c, rest, data.a[idx]), Z, Y[idx, c]) for c in range(basis.N)]
    return ParametricPart(basis, beta)


def parametric_prediction(part: ParametricPart, Q, V, Aq) -> np.ndarray:
    """``A_iv q̈ + h(q, q̇)`` on many samples (T × N).

    Parameters
    ----------
    part : ParametricPart or InertialPart
        The fitted part (an :class:`~eic_drake.gp.inertial.InertialPart` predicts itself).
    Q, V, Aq : (T, N) array_like
        Positions, velocities, accelerations (plant order).
    """
    if hasattr(part, "predict"):
        return part.predict(Q, V, Aq)
    rest = part.basis.rest_batch(Q, V)
    return np.asarray(Aq, float) @ part.A.T + np.einsum("tcf,cf->tc", rest, part.w)


def cyclic_coordinates(robot: str, samples: int = 20, seed: int = 0, tol: float = 1e-9) -> list:
    """Positions the URDF's dynamics do not depend on (cyclic coordinates, plant order).

    ``q_j`` is cyclic when ``D(q)``, ``C(q, q̇) q̇`` and ``τ_g(q)`` (``CalcMassMatrix``,
    ``CalcBiasTerm``, ``CalcGravityGeneralizedForces``) are unchanged by a shift of ``q_j``
    at seeded random states. The residual ``(D − D̄) q̈ + H − H̄`` is then a function of the
    other coordinates (the nominal models share the symmetry), so a distance along ``q_j``
    says nothing about the model's error: the coverage variance leaves it out
    (Furuta: the arm angle ``θ1``, whose axis is vertical; docs/gp.md#variance).

    Parameters
    ----------
    robot : str
        Shipped robot (``make_plant``).
    samples : int
        Random states tested.
    seed : int
        Seed of the states and shifts.
    tol : float
        Relative tolerance of "unchanged".
    """
    from ..robots import make_plant

    plant = make_plant(robot)
    ctx = plant.CreateDefaultContext()
    N = plant.num_positions()
    rng = np.random.default_rng([int(seed), 4111])

    def terms(q, v):
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        return np.concatenate([plant.CalcMassMatrix(ctx).ravel(), plant.CalcBiasTerm(ctx),
                               plant.CalcGravityGeneralizedForces(ctx)])

    out = []
    for j in range(N):
        cyclic = True
        for _ in range(int(samples)):
            q, v = rng.uniform(-np.pi, np.pi, N), rng.normal(0.0, 2.0, N)
            base = terms(q, v)
            q2 = q.copy()
            q2[j] += rng.uniform(0.5, 3.0)
            if np.max(np.abs(terms(q2, v) - base)) > tol * max(1.0, np.max(np.abs(base))):
                cyclic = False
                break
        if cyclic:
            out.append(j)
    return out
