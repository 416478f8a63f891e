"""The URDF's inertial parameters identified by instrumental variables (docs/gp.md#inertial-basis).

``gp_formulation: inertial-iv`` replaces the per-channel basis of ``structured-iv``
(:mod:`eic_drake.gp.instrumental`: one scale of the URDF's gravity, a constant ``A_iv``) by the
rigid-body model itself. Every body ``b`` of the URDF gets three factors, its mass, its
rotational inertia about its centre of mass and its centre-of-mass offset,

    m_b → (1 + β_b,m) m_b,   I_b → (1 + β_b,I) I_b,   c_b → (1 + β_b,c) c_b,

and the corrected model is the URDF with those parameters (a second plant context):
``D̂ = D_β(q)``, ``Ĥ = H_β(q, q̇) + w_v,c q̇_c + w_C,c tanh(q̇_c / v_s) + w_0,c`` per channel ``c``.
Inverse dynamics is linear in a body's mass, first moment and inertia, so the derivative of
``D(q) q̈ + H(q, q̇)`` along each factor (central differences, exact for this quadratic
dependence) is a regressor column. One coefficient vector is shared by every channel (the
same bodies move every joint); the friction and constant columns are per channel. The
columns of a body that only turns about a vertical axis are collinear on any data, so the fit
is a ridge-regularised 2SLS: a Gaussian prior ``β ~ N(0, σ_β²)``, ``σ_β = INERTIAL_PRIOR``
(URDF parameters known to about ±50 %), on the instrument-projected regression,

    β = (Φ̂ᵀ Φ̂ + (σ² / σ_β²) Λ)⁻¹ Φ̂ᵀ ŷ,   Φ̂ = P_Z Φ,  ŷ = P_Z y,

``Λ`` the identity on the body factors and 0 on the friction and constant columns, ``σ²`` the
projected residual variance of the unregularised fit. Unlike a single gravity scale plus a
constant, this basis holds the gravity and inertia errors of the bodies separately, so it
extrapolates beyond the data (leg, hardware gap: link 2 and link 3 with mass errors of
opposite sign, seeds 2 and 3).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import BodyIndex, RotationalInertia, SpatialInertia

from ..errors import ModelError
from .instrumental import COULOMB_VELOCITY, instruments
from .memo import QueryMemo

#: Prior standard deviation of every body factor ``β`` (relative error of the URDF's mass,
#: inertia and centre-of-mass offset).
INERTIAL_PRIOR = 0.5

#: Step of the central differences along a factor (exact: the dependence is at most quadratic).
FACTOR_STEP = 0.05

#: Per-body factors, in this order.
FACTORS = ("mass", "inertia", "com")

#: Per-channel columns after the body factors, in this order.
FEATURES = ("velocity", "coulomb", "constant")


def _bodies(plant):
    return [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())
            if plant.get_body(BodyIndex(i)).default_mass() > 0]


def set_body_factors(plant, context, bodies, factors):
    """Give ``bodies`` the scaled parameters ``(1 + β)`` of the URDF's in ``context``.

    Parameters
    ----------
    plant : MultibodyPlant
        The robot's plant.
    context : Context
        A context of ``plant`` (its spatial inertias are parameters there).
    bodies : list of RigidBody
        The bodies with mass.
    factors : (B, 3) array_like
        Per body ``(1 + β_m, 1 + β_I, 1 + β_c)`` (:data:`FACTORS`).
    """
    for body, (fm, fi, fc) in zip(bodies, np.asarray(factors, float)):
        M = body.default_spatial_inertia()
        I = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3() * fi
        rot = RotationalInertia(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
        body.SetSpatialInertiaInBodyFrame(context, SpatialInertia.MakeFromCentralInertia(M.get_mass() * fm,
                                                                                        M.get_com() * fc, rot))


class InertialBasis:
    """The body-factor regressors of a shipped robot (module docstring).

    Parameters
    ----------
    robot : str
        Shipped robot (``make_plant``).
    """

    def __init__(self, robot: str):
        from ..robots import make_plant

        self.robot = robot
        self.plant = make_plant(robot)
        self.bodies = _bodies(self.plant)
        self.N = self.plant.num_positions()
        self.K = 3 * len(self.bodies)
        self._pairs = []
        for b in range(len(self.bodies)):
            for k in range(3):
                pair = []
                for sign in (1.0, -1.0):
                    ctx = self.plant.CreateDefaultContext()
                    f = np.ones((len(self.bodies), 3))
                    f[b, k] += sign * FACTOR_STEP
                    set_body_factors(self.plant, ctx, self.bodies, f)
                    pair.append(ctx)
                self._pairs.append(pair)

    def _inverse_dynamics(self, ctx, q, v, a):
        p = self.plant
        p.SetPositions(ctx, q)
        p.SetVelocities(ctx, v)
        return p.CalcMassMatrix(ctx) @ a + p.CalcBiasTerm(ctx) - p.CalcGravityGeneralizedForces(ctx)

    def regressors(self, q, v, a) -> np.ndarray:
        """``∂(D q̈ + H)/∂β`` at ``β = 0`` (N × K), one column per body factor.

        Parameters
        ----------
        q, v, a : (N,) array_like
            Plant positions, velocities, accelerations.
        """
        q, v, a = (np.asarray(x, float) for x in (q, v, a))
        cols = [(self._inverse_dynamics(cp, q, v, a) - self._inverse_dynamics(cm, q, v, a)) / (2 * FACTOR_STEP)
                for cp, cm in self._pairs]
        return np.column_stack(cols)


class InertialPart:
    """The identified rigid-body model's difference from the URDF: ``terms(q, q̇) = (A(q), h(q, q̇))``.

    ``A = D_β(q) − D(q)``, ``h = H_β − H + w_v q̇ + w_C tanh(q̇ / v_s) + w_0`` (per channel), so
    that ``D̄ + A = D_β`` and ``H̄ + h`` for the URDF nominal (``nominal: physical``).

    Parameters
    ----------
    robot : str
        Shipped robot.
    beta : (B, 3) array_like
        Body factors ``β`` (:data:`FACTORS`).
    w : (N, 3) array_like
        Per-channel friction and constant coefficients (:data:`FEATURES`).

    Raises
    ------
    ModelError
        Non-finite coefficients, or a factor ``1 + β ≤ 0`` (not a physical body).
    """

    kind = "inertial"

    def __init__(self, robot: str, beta, w):
        from ..robots import make_plant

        self.robot = robot
        self.plant = make_plant(robot)
        self.bodies = _bodies(self.plant)
        self.N = self.plant.num_positions()
        self.beta = np.asarray(beta, float).reshape(len(self.bodies), 3)
        self.w = np.asarray(w, float).reshape(self.N, len(FEATURES))
        if not (np.all(np.isfinite(self.beta)) and np.all(np.isfinite(self.w))):
            raise ModelError("inertial part: coefficients are not finite")
        if np.any(1.0 + self.beta <= 0):
            raise ModelError(f"inertial part: identified factors 1 + β = {np.round(1 + self.beta, 3).tolist()} "
                             f"are not all positive (not a physical body)")
        self._ctx0 = self.plant.CreateDefaultContext()
        self._ctx = self.plant.CreateDefaultContext()
        set_body_factors(self.plant, self._ctx, self.bodies, 1.0 + self.beta)
        self._memo = QueryMemo()

    def terms(self, q, v):
        """``(A(q), h(q, q̇))`` (N × N, N): the corrections of ``D`` and ``H``.

        The last :data:`~eic_drake.gp.memo.MEMO_QUERIES` queries are remembered (a
        pure function of ``(q, q̇)``).

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        q = np.asarray(q, float)
        v = np.asarray(v, float)
        key = QueryMemo.key(q, v)
        hit = self._memo.get(key)
        if hit is not None:
            return hit[0].copy(), hit[1].copy()
        p = self.plant
        out = []
        for ctx in (self._ctx, self._ctx0):
            p.SetPositions(ctx, q)
            p.SetVelocities(ctx, v)
            out.append((p.CalcMassMatrix(ctx), p.CalcBiasTerm(ctx) - p.CalcGravityGeneralizedForces(ctx)))
        A = out[0][0] - out[1][0]
        h = out[0][1] - out[1][1] + self.w[:, 0] * v + self.w[:, 1] * np.tanh(v / COULOMB_VELOCITY) + self.w[:, 2]
        self._memo.put(key, (A, h))
        return A.copy(), h.copy()

    def predict(self, Q, V, Aq) -> np.ndarray:
        """``A(q) q̈ + h(q, q̇)`` on many samples (T × N).

        Parameters
        ----------
        Q, V, Aq : (T, N) array_like
            Positions, velocities, accelerations (plant order).
        """
        out = []
        for q, v, a in zip(np.asarray(Q, float), np.asarray(V, float), np.asarray(Aq, float)):
            A, h = self.terms(q, v)
            out.append(A @ a + h)
        return np.array(out)

    def without_coulomb(self) -> "InertialPart":
        """A copy with the Coulomb coefficients 0 (``analyze``, docs/gp.md#analysis)."""
        w = self.w.copy()
        w[:, FEATURES.index("coulomb")] = 0.0
        return InertialPart(self.robot, self.beta, w)

    def to_json(self) -> dict:
        """The part as JSON-able metadata (``kind``, robot, factors, coefficients)."""
        return {"kind": self.kind, "robot": self.robot, "beta": self.beta.tolist(), "w": self.w.tolist(),
                "bodies": [b.name() for b in self.bodies]}

    @classmethod
    def from_json(cls, d: dict) -> "InertialPart":
        """Rebuild from :meth:`to_json`.

        Parameters
        ----------
        d : dict
            The metadata.
        """
        return cls(d["robot"], d["beta"], d["w"])


def ridge_two_stage_least_squares(Phi, Z, y, prior_sd, regularised):
    """2SLS with a Gaussian prior on some coefficients (module docstring).

    Parameters
    ----------
    Phi : (T, p) array_like
        Regressors.
    Z : (T, K) array_like
        Instruments, ``K > p``.
    y : (T,) array_like
        Targets.
    prior_sd : float
        Prior standard deviation of the regularised coefficients.
    regularised : (p,) array_like of bool
        Which coefficients carry the prior.

    Returns
    -------
    beta : (p,) ndarray
    noise_variance : float
        ``σ²``, the projected residual variance of the unregularised fit.

    Raises
    ------
    ModelError
        Too few instruments, or non-finite data.
    """
    Phi, Z, y = np.asarray(Phi, float), np.asarray(Z, float), np.asarray(y, float)
    if Z.shape[1] <= Phi.shape[1]:
        raise ModelError(f"2SLS needs more instruments ({Z.shape[1]}) than regressors ({Phi.shape[1]})")
    if not (np.all(np.isfinite(Phi)) and np.all(np.isfinite(Z)) and np.all(np.isfinite(y))):
        raise ModelError("2SLS data contain non-finite values")
    Phi_hat = Z @ np.linalg.lstsq(Z, Phi, rcond=None)[0]
    y_hat = Z @ np.linalg.lstsq(Z, y, rcond=None)[0]
    b0 = np.linalg.lstsq(Phi_hat, y_hat, rcond=None)[0]
    r = y_hat - Phi_hat @ b0
    s2 = float(r @ r) / (Z.shape[1] - Phi.shape[1])
    # The prior as extra rows ``(σ / σ_β) β_k = 0``; least squares on the stacked system gives
    # the minimum-norm solution along directions that neither the data nor the prior fix
    # (noise-free data: σ = 0, and a body that only turns about a vertical axis).
    P = np.diag(np.where(np.asarray(regularised, bool), np.sqrt(s2) / prior_sd, 0.0))
    M = np.vstack([Phi_hat, P])
    rhs = np.concatenate([y_hat, np.zeros(P.shape[0])])
    return np.linalg.lstsq(M, rhs, rcond=1e-10)[0], s2


def fit_inertial(data, Y, robot: str, settings, usable=None, channels=None) -> InertialPart:
    """Body factors shared by the channels and per-channel friction, by ridge 2SLS.

    Parameters
    ----------
    data : DataLog
        The data runs (``t``, ``q``, ``v``, ``a``).
    Y : (T, N) array_like
        Targets ``H^e`` for the URDF nominal.
    robot : str
        The robot.
    settings : DataSettings
        The data settings (instruments).
    usable : array_like of int, optional
        Sample indices to use (default: all after ``settings.skip``).
    channels : sequence of int, optional
        Channels whose targets identify the factors (default: all); the others get zero
        friction and constant coefficients.
    """
    idx = np.flatnonzero(np.asarray(data.t) >= settings.skip) if usable is None else np.asarray(usable, int)
    basis = InertialBasis(robot)
    N, K, T = basis.N, basis.K, len(idx)
    R = np.array([basis.regressors(data.q[k], data.v[k], data.a[k]) for k in idx])   # (T, N, K)
    Z = instruments(data.t, settings)[idx]
    Z = Z[:, np.any(Z != 0, axis=0)]
    F = len(FEATURES)
    chans = list(range(N)) if channels is None else [int(c) for c in channels]
    rows = []
    for j, c in enumerate(chans):
        E = np.zeros((T, F * len(chans)))
        E[:, F * j] = data.v[idx, c]
        E[:, F * j + 1] = np.tanh(data.v[idx, c] / COULOMB_VELOCITY)
        E[:, F * j + 2] = 1.0
        rows.append(np.hstack([R[:, c, :], E]))
    Phi = np.vstack(rows)
    y = np.concatenate([np.asarray(Y, float)[idx, c] for c in chans])
    Zs = np.kron(np.eye(len(chans)), Z)   # each channel its own copy of the instruments
    regularised = np.r_[np.ones(K, bool), np.zeros(F * len(chans), bool)]
    coef, _ = ridge_two_stage_least_squares(Phi, Zs, y, INERTIAL_PRIOR, regularised)
    w = np.zeros((N, F))
    w[chans] = coef[K:].reshape(len(chans), F)
    return InertialPart(robot, coef[:K].reshape(-1, 3), w)
