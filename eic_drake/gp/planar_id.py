"""Inertial-parameter identification of a planar robot from data runs (docs/gp.md#triple-cart-reproduce-ceic-gp).

The rigid-body dynamics are linear in each body's inertial parameters (Atkeson, An &
Hollerbach 1986): for a robot whose revolute joints all turn about ``±y`` and whose
prismatic joints move in the ``x–z`` plane (the triple cart),

    D(q) q̈ + H(q, q̇) = Y(q, q̇, q̈) π,   π_b = [m_b, m_b c_x,b, m_b c_z,b, J_yy,b],

``c_b`` the body's centre of mass in its frame and ``J_yy,b`` its moment about the frame's
``y`` axis at the frame origin (``I_yy,cm + m (c_x² + c_z²)``). Column ``k`` of ``Y`` is
Drake's inverse dynamics minus gravity (``CalcInverseDynamics − CalcGravityGeneralizedForces``)
with every body's spatial inertia set to zero but parameter ``k`` set to one (exact, the
dynamics being linear in ``π``; :func:`regressor`). Joint friction adds the features
``q̇_j`` (viscous) and ``tanh(q̇_j / v_s)`` (Coulomb) on row ``j``.

The fit (:func:`fit_inertial`) avoids the noisy measured acceleration: with the momentum
``p = D(q) q̇ = Y_p(q, q̇) π`` (:func:`momentum_regressor`),
``D q̈ + C q̇ + g = d/dt(Y_p π) + Y_r(q, q̇) π`` (:func:`rest_regressor`), and both sides go
through the same zero-phase low-pass ``F`` (the "parallel filtering" of robot
identification, Gautier 1997): ``d/dt F[Y_p] π + F[Y_r] π + F[friction] = F[B u]``, with
``q̇`` the derivative of the lightly smoothed position estimate. It is a maximum a
posteriori least squares with the prior ``π ~ N(π_0, (prior · |π_0|)²)`` around the URDF's
``π_0``: the parameters the data cannot separate (the base-parameter groupings of a chain)
stay near the URDF's values. The unactuated rows (``B u = 0``) fix the ratios, the actuated
row the scale. ``u`` is paired with the position estimate one period later (the sensor's
delay).

:func:`identified_urdf` writes the identified robot as a URDF (mass, centre of mass and
``I_yy`` of every body), so the controller's model is again a plain ``MultibodyPlant``.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from pydrake.multibody.tree import BodyIndex, JointIndex, MultibodyForces, SpatialInertia, UnitInertia

from ..errors import ConfigurationError, ModelError

#: Per-body parameters (see the module docstring).
PARAMETERS = ("m", "hx", "hz", "Jyy")
#: Smooth Coulomb feature velocity scale (m/s or rad/s).
COULOMB_VELOCITY = 0.05
#: Relative prior standard deviation of the inertial parameters (fraction of the URDF's).
PRIOR = 0.25
#: Prior standard deviation of the friction coefficients (N s/m, N; N m s/rad, N m).
FRICTION_PRIOR = 10.0


def bodies_of(plant) -> list:
    """Bodies with mass (the identified ones), plant order.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    """
    return [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())
            if plant.get_body(BodyIndex(i)).default_mass() > 0]


def check_planar(plant) -> None:
    """Raise :class:`ConfigurationError` unless every joint turns about ``±y`` or slides in ``x–z``.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    """
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        kind = joint.type_name()
        if kind == "weld":
            continue
        if kind == "revolute":
            axis = np.asarray(joint.revolute_axis())
            if not np.allclose(np.abs(axis), [0, 1, 0]):
                raise ConfigurationError(f"planar identification: joint '{joint.name()}' turns about {axis}, not ±y")
        elif kind == "prismatic":
            axis = np.asarray(joint.translation_axis())
            if abs(axis[1]) > 1e-12:
                raise ConfigurationError(f"planar identification: joint '{joint.name()}' slides along {axis}, "
                                         "out of the x–z plane")
        else:
            raise ConfigurationError(f"planar identification: joint '{joint.name()}' is {kind}")


def nominal_parameters(plant) -> np.ndarray:
    """``π_0`` of the plant's default inertias (4 per body, :data:`PARAMETERS`).

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    """
    out = []
    for body in bodies_of(plant):
        M = body.default_spatial_inertia()
        m, c = M.get_mass(), np.asarray(M.get_com())
        J = M.CalcRotationalInertia().CopyToFullMatrix3()[1, 1]  # about the body origin
        out += [m, m * c[0], m * c[2], J]
    return np.array(out)


def _unit_inertia(k: int) -> SpatialInertia:
    com = np.zeros(3)
    G = np.zeros(3)
    if k == 1:
        com[0] = 1.0
    elif k == 2:
        com[2] = 1.0
    elif k == 3:
        G[1] = 1.0
    return SpatialInertia(1.0, com, UnitInertia(G[0], G[1], G[2]), skip_validity_check=True)


def regressor(plant, Q, V, A) -> np.ndarray:
    """``Y`` on many samples, (T, N, 4 B) with ``Y[t] π = D(q_t) q̈_t + H(q_t, q̇_t)`` (no damping).

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized planar plant (:func:`check_planar`).
    Q, V, A : (T, N) array_like
        Positions, velocities, accelerations (plant order).
    """
    Q, V, A = (np.atleast_2d(np.asarray(x, float)) for x in (Q, V, A))
    bodies = bodies_of(plant)
    ctx = plant.CreateDefaultContext()
    forces = MultibodyForces(plant)
    zero = SpatialInertia(0.0, np.zeros(3), UnitInertia(0.0, 0.0, 0.0), skip_validity_check=True)
    T, N = Q.shape
    Y = np.empty((T, N, 4 * len(bodies)))

    def evaluate():
        out = np.empty((T, N))
        for t in range(T):
            plant.SetPositions(ctx, Q[t])
            plant.SetVelocities(ctx, V[t])
            out[t] = plant.CalcInverseDynamics(ctx, A[t], forces) - plant.CalcGravityGeneralizedForces(ctx)
        return out

    for b, body in enumerate(bodies):
        for other in bodies:
            other.SetSpatialInertiaInBodyFrame(ctx, zero)
        mass_col = None
        for k in range(4):
            body.SetSpatialInertiaInBodyFrame(ctx, _unit_inertia(k))
            col = evaluate()
            if k == 0:
                mass_col = col
                Y[:, :, 4 * b] = col
            else:
                Y[:, :, 4 * b + k] = col - mass_col
    return Y


def friction_features(V, velocity_scale: float = COULOMB_VELOCITY) -> np.ndarray:
    """``F`` (T, N, 2N): row ``j`` has ``q̇_j`` (column ``j``) and ``tanh(q̇_j / v_s)`` (column ``N + j``).

    Parameters
    ----------
    V : (T, N) array_like
        Velocities (plant order).
    velocity_scale : float
        ``v_s``.
    """
    V = np.atleast_2d(np.asarray(V, float))
    T, N = V.shape
    F = np.zeros((T, N, 2 * N))
    idx = np.arange(N)
    F[:, idx, idx] = V
    F[:, idx, N + idx] = np.tanh(V / velocity_scale)
    return F


def smooth(x, period: float, cutoff: float) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass (``scipy.signal.filtfilt``) along time.

    Parameters
    ----------
    x : (T, k) array_like
        Signals.
    period : float
        Sample period (s).
    cutoff : float
        Cut-off frequency (Hz).
    """
    from scipy.signal import butter, filtfilt

    b, a = butter(4, cutoff * 2.0 * period)
    x = np.asarray(x, float)
    return filtfilt(b, a, x, axis=0, padlen=min(len(x) - 1, int(np.ceil(1.0 / (cutoff * period)))))


@dataclasses.dataclass
class Segment:
    """One data run's samples: ``t`` (T,), estimated positions ``q`` (T, N), applied input ``u`` (T, n).

    Attributes
    ----------
    t : ndarray
        Times (s), uniform at the control period.
    q : ndarray
        Position estimates (plant order).
    u : ndarray
        Applied inputs.
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray


@dataclasses.dataclass
class InertialFit:
    """Result of :func:`fit_inertial`.

    Attributes
    ----------
    pi : ndarray
        Identified parameters (4 per body, :data:`PARAMETERS`).
    pi0 : ndarray
        The URDF's.
    friction : ndarray
        ``[viscous (N), Coulomb (N)]`` per joint.
    body_names : list of str
        Identified bodies.
    shift : int
        Periods by which ``u`` leads the position estimates.
    rmse : ndarray
        Per joint residual RMSE of the fit (filtered data).
    rmse_urdf : ndarray
        The URDF's (``π_0``, no friction) on the same data.
    samples : int
        Samples used.
    """

    pi: np.ndarray
    pi0: np.ndarray
    friction: np.ndarray
    body_names: list
    shift: int
    rmse: np.ndarray
    rmse_urdf: np.ndarray
    samples: int

    def body_parameters(self) -> dict:
        """``{body: (mass, com x, com z, I_yy about the CoM)}`` of the identified robot."""
        out = {}
        for b, name in enumerate(self.body_names):
            m, hx, hz, J = self.pi[4 * b:4 * b + 4]
            cx, cz = (hx / m, hz / m) if m > 0 else (0.0, 0.0)
            out[name] = (float(m), float(cx), float(cz), float(J - m * (cx * cx + cz * cz)))
        return out


def momentum_regressor(plant, Q, V) -> np.ndarray:
    """``Y_p`` (T, N, 4 B) with ``Y_p π = D(q) q̇`` (the generalized momentum).

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized planar plant.
    Q, V : (T, N) array_like
        Positions and velocities (plant order).
    """
    Q = np.atleast_2d(np.asarray(Q, float))
    zero = np.zeros_like(Q)
    return regressor(plant, Q, zero, V) - regressor(plant, Q, zero, zero)


def rest_regressor(plant, Q, V, eps: float = 1e-6) -> np.ndarray:
    """``Y_r`` (T, N, 4 B) with ``Y_r π = C(q, q̇) q̇ + g(q) − Ḋ(q, q̇) q̇``, so that
    ``D q̈ + C q̇ + g = d/dt(Y_p π) + Y_r π`` (no acceleration needed).

    ``Ḋ q̇ = Σ_k ∂D/∂q_k q̇_k q̇`` by a central difference of :func:`momentum_regressor` along ``q̇``.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized planar plant.
    Q, V : (T, N) array_like
        Positions and velocities (plant order).
    eps : float
        Step of the central difference (s).
    """
    Q, V = (np.atleast_2d(np.asarray(x, float)) for x in (Q, V))
    Ddot = (momentum_regressor(plant, Q + eps * V, V) - momentum_regressor(plant, Q - eps * V, V)) / (2 * eps)
    return regressor(plant, Q, V, np.zeros_like(Q)) - Ddot


def _prepare(plant, segments, period, cutoff, trim, shifts, smooth_cutoff, decimate=1):
    """Filtered regressor rows (once) and, per candidate shift, the filtered targets.

    ``F[d/dt(Y_p π) + Y_r π] = d/dt F[Y_p] π + F[Y_r] π = F[B u] − F[friction]``, ``F`` the
    zero-phase low-pass of :func:`smooth` at ``cutoff``; ``q̇`` is the derivative of ``q``
    smoothed at ``smooth_cutoff`` (a light smoothing of the measurement noise). Sample ``k``
    of the positions is paired with ``u[k − shift]``. After the ``smooth_cutoff`` smoothing
    (which also smooths ``u``) every ``decimate``-th sample is kept: the regressor, the
    costly part, is evaluated at ``1 / (decimate · period)`` Hz.
    """
    from ..robots import partition_of

    B = partition_of(plant).actuation_matrix()
    shifts = [int(s) for s in shifts]
    lead = max(shifts)
    d = max(1, int(decimate))
    h = period * d
    rows_Y, rows_F, rows_t = [], [], {s: [] for s in shifts}
    flat = lambda X: X.reshape(len(X), -1)
    for seg in segments:
        T = len(seg.t)
        if T <= lead + d * (2 * trim + 2):
            continue
        q = smooth(seg.q, period, smooth_cutoff)[lead::d]
        v = np.gradient(q, h, axis=0)
        Yp = momentum_regressor(plant, q, v)
        Yr = rest_regressor(plant, q, v)
        Fv = friction_features(v)
        Phi = np.gradient(smooth(flat(Yp), h, cutoff), h, axis=0) + smooth(flat(Yr), h, cutoff)
        Ff = smooth(flat(Fv), h, cutoff)
        sl = slice(trim, len(q) - trim)
        rows_Y.append(Phi[sl].reshape(-1, *Yp.shape[1:]))
        rows_F.append(Ff[sl].reshape(-1, *Fv.shape[1:]))
        u = smooth(np.asarray(seg.u, float) @ B.T, period, smooth_cutoff)
        for s in shifts:
            rows_t[s].append(smooth(u[lead - s::d][:len(q)], h, cutoff)[sl])
    if not rows_Y:
        raise ModelError("planar identification: no segment is longer than its trimmed edges")
    return np.concatenate(rows_Y), np.concatenate(rows_F), {s: np.concatenate(v) for s, v in rows_t.items()}


def _weighted_fit(Y, F, tau, w, pi0, prior, friction_prior, samples_per_dof):
    """MAP estimate: ``Σ ‖w ⊙ ([Y F] θ − τ)‖² / samples_per_dof + ‖(π − π_0) / (prior s)‖² + ‖φ / friction_prior‖²``."""
    T, N, P = Y.shape
    Phi = (np.concatenate([Y, F], axis=2) * w[None, :, None]).reshape(T * N, -1) / np.sqrt(samples_per_dof)
    y = (tau * w[None, :]).reshape(T * N) / np.sqrt(samples_per_dof)
    sp = prior * np.maximum(np.abs(pi0), 1e-3)
    R = np.zeros((P + 2 * N, P + 2 * N))
    R[np.arange(P), np.arange(P)] = 1.0 / sp
    R[P + np.arange(2 * N), P + np.arange(2 * N)] = 1.0 / friction_prior
    r = np.zeros(P + 2 * N)
    r[:P] = pi0 / sp
    theta = np.linalg.lstsq(np.vstack([Phi, R]), np.concatenate([y, r]), rcond=None)[0]
    res = np.einsum("tnp,p->tn", np.concatenate([Y, F], axis=2), theta) - tau
    return theta, np.sqrt(np.mean(res ** 2, axis=0))


def fit_inertial(plant, segments, period: float, cutoff: float = 4.0, trim: int = 30, shifts=(1,),
                 prior: float = PRIOR, smooth_cutoff: float = 20.0, iterations: int = 0,
                 decimate: int = 5) -> InertialFit:
    """Inertial parameters and joint friction by weighted, regularised least squares (module docstring).

    A maximum a posteriori estimate: the prior is ``π ~ N(π_0, (prior · |π_0|)²)`` (the
    URDF's values with the tolerance of the robot's data sheet; the parameters the data
    cannot separate stay near the URDF's), friction ``N(0, 10²)``. The rows are weighted by
    the inverse RMS of their own residual (feasible generalised least squares: a first pass
    with unit weights, in which the actuated row (N, large) fixes the scale, then
    ``iterations`` reweightings that let the unactuated rows (N m, small) fix the ratios),
    and the data term counts ``2 cutoff · period`` independent samples per sample (the
    low-pass leaves about that many degrees of freedom). The shift with the smallest
    weighted residual is kept.

    Parameters
    ----------
    plant : MultibodyPlant
        The URDF's plant (the prior ``π_0`` and the regressor).
    segments : list of Segment
        Data runs.
    period : float
        Sample period (s).
    cutoff : float
        Low-pass cut-off (Hz) of :func:`smooth` on the regressor and the input.
    trim : int
        Samples (after decimation) dropped at each end of a segment (filter edges).
    shifts : iterable of int
        Candidate input leads (periods).
    prior : float
        Relative prior standard deviation of the inertial parameters.
    smooth_cutoff : float
        Cut-off (Hz) of the light smoothing of ``q`` before differentiating.
    iterations : int
        Reweighting passes.
    decimate : int
        Keep every ``decimate``-th sample after the light smoothing.

    Raises
    ------
    ModelError
        No usable samples, or non-finite data.
    """
    check_planar(plant)
    if not (prior > 0 and cutoff > 0 and period > 0):
        raise ConfigurationError(f"planar identification: prior, cutoff and period must be > 0, got "
                                 f"{prior}, {cutoff}, {period}")
    pi0 = nominal_parameters(plant)
    names = [b.name() for b in bodies_of(plant)]
    Y, F, taus = _prepare(plant, segments, period, cutoff, trim, shifts, smooth_cutoff, decimate)
    if not (np.all(np.isfinite(Y)) and all(np.all(np.isfinite(t)) for t in taus.values())):
        raise ModelError("planar identification: non-finite data")
    N = Y.shape[1]
    per_dof = 1.0 / min(1.0, 2.0 * cutoff * period * max(1, int(decimate)))
    best = None
    for s, tau in taus.items():
        w = np.ones(N)
        theta, rmse = _weighted_fit(Y, F, tau, w, pi0, prior, FRICTION_PRIOR, per_dof)
        for _ in range(int(iterations)):
            w = 1.0 / np.maximum(rmse, 1e-6 * max(1.0, float(np.max(rmse))))
            theta, rmse = _weighted_fit(Y, F, tau, w, pi0, prior, FRICTION_PRIOR, per_dof)
        cost = float(np.sum((rmse * w) ** 2))
        if best is None or cost < best[0]:
            rmse0 = np.sqrt(np.mean((Y @ pi0 - tau) ** 2, axis=0))
            best = (cost, theta, s, rmse, rmse0)
    _, theta, s, rmse, rmse0 = best
    P = len(pi0)
    return InertialFit(theta[:P], pi0, theta[P:], names, s, rmse, rmse0, len(Y))


def identified_urdf(source_urdf, fit: InertialFit, path) -> Path:
    """Write ``source_urdf`` with every identified body's mass, centre of mass and ``I_yy`` replaced.

    ``I_xx`` is set to the identified ``I_yy`` (it does not enter planar dynamics; equal moments
    keep the inertia physically valid) and ``I_zz`` is kept.

    Parameters
    ----------
    source_urdf : path
        The robot's URDF.
    fit : InertialFit
        The identification.
    path : path
        Output file.

    Raises
    ------
    ModelError
        An identified mass or moment that is not positive.
    """
    tree = ET.parse(str(source_urdf))
    root = tree.getroot()
    params = fit.body_parameters()
    for link in root.findall("link"):
        name = link.get("name")
        if name not in params:
            continue
        m, cx, cz, Iyy = params[name]
        inertial = link.find("inertial")
        inertia = inertial.find("inertia")
        if m <= 0:
            raise ModelError(f"identified mass of '{name}' is {m:.4g} kg (not positive)")
        origin = inertial.find("origin")
        if origin is None:
            origin = ET.SubElement(inertial, "origin")
        xyz = [float(x) for x in origin.get("xyz", "0 0 0").split()]
        origin.set("xyz", f"{cx:.10g} {xyz[1]:.10g} {cz:.10g}")
        inertial.find("mass").set("value", f"{m:.10g}")
        if Iyy <= 0:
            # A body whose rotation the data do not see (the cart) keeps the URDF's moment.
            Iyy = float(inertia.get("iyy"))
        inertia.set("iyy", f"{Iyy:.10g}")
        inertia.set("ixx", f"{Iyy:.10g}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tree.write(str(path), xml_declaration=True, encoding="utf-8")
    return path
