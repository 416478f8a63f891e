"""Certified ultimate bound of the sampled closed loop (see docs/bounds.md#certified-bound).

The run's tracking error ``e_q = [q_a − q_a^d; q_u − q_u^e]`` (controller coordinates,
as ``metrics.json`` measures it) is split into

    e_q(k) = e_nom(k) + δe(k),

``e_nom`` the error of the *deterministic* closed loop of the same plant (same seed, so the
same parameter errors, viscous friction, delay, reference and impact; Coulomb friction,
quantisation and noise off), and ``δe`` the response to the disturbances the deterministic
loop leaves out. ``δe`` obeys the one-period map of the whole sampled loop linearised at the
upright (:class:`~eic_drake.analysis.linearize.PeriodMap`) with disturbance channels
found by central differences of that map:

    δx_{k+1} = A δx_k + B w_k,   δe_{k+1} = E_x δx_k + E_w w_k,

- a generalised force on each joint (Coulomb friction, ``|w| ≤ F_c``), applied through the
  plant's ``applied_spatial_force`` port as an internal couple between the joint's bodies;
- an error on each encoder (``|w| ≤ step / 2 + κ σ``: quantisation and noise).

The exact ℓ1 (peak-to-peak) bound of this system,
``|δe_j(k)| ≤ b_j = Σ_i Σ_c |h_{jc}(i)| W_c`` (``h`` its impulse response), holds for every
disturbance sequence within the bounds, so every sample satisfies
``|e_j(k)| ≤ |e_nom,j(k)| + b_j`` and

    ‖e_q(k)‖₂ ≤ r(k) = ‖ |e_nom(k)| + b ‖₂,   radius = max over the steady window of r(k).

Assumptions (listed in each report): the deviation from the deterministic loop stays in the
region where the linearisation at the upright describes it (first order in ``δx``); noise
samples stay within ``κ σ``; the deterministic part ``e_nom`` is computed (simulated), not
bounded.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from ..errors import ConfigurationError, EicError
from .scenario_copies import analysis_copy, deterministic_copy  # noqa: F401 (public here)


# ----------------------------------------------------------------------------- channels

def joint_couple(plant, plant_context, joint_name: str, w: float) -> list:
    """Spatial forces whose generalised force is ``w`` on one joint and zero on all others.

    A revolute joint gets a pure moment ``w a`` on its child body and ``−w a`` on its
    parent (``a`` the joint axis in world); a prismatic joint a force ``w a`` at one point
    of both bodies, with opposite signs. The couple is internal, so joints above the
    parent see nothing.

    Parameters
    ----------
    plant : MultibodyPlant
        The plant.
    plant_context : Context
        Its context (for the axis in world).
    joint_name : str
        The joint.
    w : float
        Generalised force (N m or N).

    Returns
    -------
    list of ExternallyAppliedSpatialForce
    """
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ExternallyAppliedSpatialForce

    joint = plant.GetJointByName(joint_name)
    R_WF = joint.frame_on_parent().CalcRotationMatrixInWorld(plant_context)
    kind = joint.type_name()
    if kind == "revolute":
        axis = R_WF @ np.asarray(joint.revolute_axis(), float)
    elif kind == "prismatic":
        axis = R_WF @ np.asarray(joint.translation_axis(), float)
    else:
        raise ConfigurationError(f"joint '{joint_name}' is {kind}: disturbance channels need revolute or prismatic")
    p_WQ = plant.EvalBodyPoseInWorld(plant_context, joint.child_body()).translation()
    forces = []
    for body, sign in ((joint.child_body(), 1.0), (joint.parent_body(), -1.0)):
        if body.index() == plant.world_body().index():
            continue
        f = ExternallyAppliedSpatialForce()
        f.body_index = body.index()
        X_WB = plant.EvalBodyPoseInWorld(plant_context, body)
        f.p_BoBq_B = X_WB.inverse().multiply(p_WQ)
        if kind == "revolute":
            f.F_Bq_W = SpatialForce(sign * w * axis, np.zeros(3))
        else:
            f.F_Bq_W = SpatialForce(np.zeros(3), sign * w * axis)
        forces.append(f)
    return forces


def _group_offsets(layout) -> dict:
    """``(system name, kind, group) -> (offset, size)`` in the whole-state vector."""
    out, offset = {}, 0
    for system, kind, group, size in layout.entries:
        out[(system.get_name(), kind, group)] = (offset, size)
        offset += size
    return out


def _diag_group(controller) -> int:
    for attr in ("_diag_index", "_diag"):
        if hasattr(controller, attr):
            return int(getattr(controller, attr))
    raise EicError(f"controller {type(controller).__name__} has no diagnostics state group")


@dataclasses.dataclass
class LoopChannels:
    """The linearised sampled loop with disturbance inputs and the error output.

    Attributes
    ----------
    A : (k, k) ndarray
        ``∂Φ/∂x`` over the dynamic states.
    B : (k, c) ndarray
        Disturbance channels (columns: :attr:`channel_names`).
    E_x : (p, k) ndarray
        Error one period later per unit state (``p = N`` error components).
    E_w : (p, c) ndarray
        Error one period later per unit disturbance.
    channel_names : list of str
        ``torque[joint]`` then ``encoder[joint]`` (plant order).
    error_names : list of str
        Controller coordinates of ``e_q``.
    period : float
        Control period (s).
    fixed_point_residual : float
        ``‖Φ(x*) − x*‖`` at the operating point.
    x_star : ndarray, optional
        The operating point (whole state, :class:`~eic_drake.analysis.linearize.StateLayout` order).
    included : ndarray, optional
        Indices of the dynamic states (the rows and columns of ``A``).
    error_of : callable, optional
        ``error_of(x)``: ``e_q`` of a whole state (plant positions and the stored BEM point).
    """

    A: np.ndarray
    B: np.ndarray
    E_x: np.ndarray
    E_w: np.ndarray
    channel_names: list
    error_names: list
    period: float
    fixed_point_residual: float
    x_star: Optional[np.ndarray] = None
    included: Optional[np.ndarray] = None
    error_of: Optional[object] = None

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))


def loop_channels(setup, eps: float = 1e-6) -> LoopChannels:
    """Linearise a built loop (zero reference, upright) with torque and encoder channels.

    Parameters
    ----------
    setup : Setup
        Built from an analysis scenario (zero reference, no noise, no quantisation, no
        Coulomb friction; :func:`analysis_copy`).
    eps : float
        Relative central-difference step.

    Returns
    -------
    LoopChannels
    """
    from .linearize import PeriodMap, linearize, refine_fixed_point

    loop = setup.loop
    part = loop.partition
    names = list(part.joint_names)
    N, n = len(names), part.n
    pm = PeriodMap(loop, np.zeros(N), np.zeros(N))
    x_star = pm.settle(6)
    x_star = refine_fixed_point(pm, x_star, linearize(pm, x_star, eps))
    layout = pm.layout
    idx = layout.included
    residual = float(np.linalg.norm((pm(x_star) - x_star)[idx]))
    offsets = _group_offsets(layout)
    plant, ctrl = loop.plant, loop.controller
    q_off, _ = offsets[(plant.get_name(), "continuous", None)]
    d_off, _ = offsets[(ctrl.get_name(), "discrete", _diag_group(ctrl))]
    diag_names = list(ctrl.diagnostics_names)
    bem_rows = [d_off + i for i, nm in enumerate(diag_names) if nm.startswith("q_bem[")]
    coords = ctrl.model.coordinates
    T = np.asarray(coords.T, float)

    def error_of(x):
        qc = T @ x[q_off:q_off + N]
        e = qc.copy()
        e[n:] = qc[n:] - x[bem_rows] if len(bem_rows) == N - n else qc[n:]
        return e

    def central(fun, size, step):
        cols_x, cols_e = [], []
        for j in range(size):
            xp, xm = fun(j, step[j]), fun(j, -step[j])
            cols_x.append((xp[idx] - xm[idx]) / (2 * step[j]))
            cols_e.append((error_of(xp) - error_of(xm)) / (2 * step[j]))
        return np.array(cols_x).T.reshape(idx.size, size), np.array(cols_e).T.reshape(N, size)

    def perturb_state(j, h):
        x = x_star.copy()
        x[idx[j]] += h
        return pm(x)

    h_x = eps * (1.0 + np.abs(x_star[idx]))
    A, E_x = central(perturb_state, idx.size, h_x)

    force_port = plant.get_applied_spatial_force_input_port()
    plant_context = plant.GetMyMutableContextFromRoot(pm.context)

    def perturb_torque(j, h):
        pm.layout.set(pm.context, x_star)
        force_port.FixValue(plant_context, joint_couple(plant, plant_context, names[j], h))
        try:
            return pm(x_star)
        finally:
            force_port.FixValue(plant_context, [])

    B_tau, E_tau = central(perturb_torque, N, np.full(N, 1e-4))
    B_enc, E_enc = _encoder_channels(loop, layout, offsets, A, E_x, idx)
    return LoopChannels(A, np.hstack([B_tau, B_enc]), E_x, np.hstack([E_tau, E_enc]),
                        [f"torque[{nm}]" for nm in names] + [f"encoder[{nm}]" for nm in names],
                        list(coords.names), loop.period, residual, x_star, idx, error_of)


def _encoder_channels(loop, layout, offsets, A, E_x, idx):
    """Encoder-error columns: exact from the estimator's linear filter (or the delay line).

    Without delay the filter ``s⁺ = F s + G y`` and its output ``C s + D y`` have
    ``C, D`` = rows of ``F, G`` (:func:`~eic_drake.estimator.observer_matrices`), so a
    measurement error ``w`` acts exactly as the state change ``δs = F⁻¹ G w``. With a
    delay the error enters the newest slot of the delay line one period later.
    """
    N = len(loop.partition.joint_names)
    pos = {int(j): k for k, j in enumerate(idx)}
    sensor_key = (loop.sensor.get_name(), "discrete", 0)
    if sensor_key in offsets:
        off, size = offsets[sensor_key]
        B = np.zeros((idx.size, N))
        for j in range(N):
            B[pos[off + size - N + j], j] = 1.0
        return B, np.zeros((E_x.shape[0], N))
    filt = loop.estimator._filter
    F, G = np.asarray(filt.A()), np.asarray(filt.B())
    off, size = offsets[(loop.estimator.get_name(), "discrete", 0)]
    cols = [pos[off + i] for i in range(size)]
    S = np.linalg.solve(F, G)
    return A[:, cols] @ S, E_x[:, cols] @ S


# ----------------------------------------------------------------------------- ℓ1 bound

def l1_bound(ch: LoopChannels, W: np.ndarray, tol: float = 1e-6, max_steps: int = 200000) -> dict:
    """Per-component ℓ1 (peak-to-peak) bound ``b_j = Σ_i Σ_c |h_{jc}(i)| W_c``.

    ``h(0) = E_w``, ``h(i) = E_x A^{i−1} B``. Summed until a period's terms are below
    ``tol`` of the sum for 50 periods in a row; the remaining tail is bounded by a
    geometric series with the observed decay.

    Parameters
    ----------
    ch : LoopChannels
        The linearised loop.
    W : (c,) array_like
        Bound of each disturbance channel.
    tol : float
        Relative size of the terms at which the sum stops.
    max_steps : int
        Longest impulse response summed.

    Returns
    -------
    dict
        ``b`` (per error component), ``per_channel`` (p × c), ``steps``.

    Raises
    ------
    EicError
        If the linearised loop is not stable (no finite bound).
    """
    W = np.asarray(W, float)
    rho = ch.spectral_radius
    if not rho < 1.0:
        raise EicError(f"linearised sampled loop is not stable (spectral radius {rho:.6f}): no ultimate bound")
    per = np.abs(ch.E_w) * W
    sq = ch.E_w ** 2
    G = ch.B * W
    H = ch.B.copy()
    quiet, last, steps = 0, None, 0
    for steps in range(1, max_steps + 1):
        term = np.abs(ch.E_x @ G)
        per += term
        sq += (ch.E_x @ H) ** 2
        G = ch.A @ G
        H = ch.A @ H
        s = term.sum()
        quiet = quiet + 1 if s <= tol * max(per.sum(), 1e-300) else 0
        if quiet >= 50:
            last = s
            break
    tail = 0.0 if last is None else last * rho / max(1.0 - rho, 1e-12)
    b = per.sum(axis=1) + tail
    return {"b": b, "per_channel": per, "steps": steps, "tail": float(tail),
            "l2_per_channel": np.sqrt(sq)}


def channel_bounds(loop, gap, kappa: float = 4.0) -> tuple:
    """Bounds ``W`` of the channels from a reality gap, and what each assumes.

    Parameters
    ----------
    loop : ClosedLoop
        For the joints and their quantisation steps.
    gap : RealityGap
        The scenario's gap (Coulomb friction, encoder counts, noise).
    kappa : float
        Noise bound in standard deviations.

    Returns
    -------
    W : ndarray
        ``[F_c per joint; step/2 + κ σ per joint]``.
    notes : list of str
    """
    from ..gap import quantization_steps

    part = loop.partition
    fc = np.array([gap.coulomb_actuated if a else gap.coulomb_unactuated for a in part.actuated])
    steps = quantization_steps(part, loop.plant, gap)
    enc = steps / 2 + kappa * gap.noise_std
    notes = ["|Coulomb friction| <= F_c on every joint (exact: sat(.) <= 1)",
             "|quantisation error| <= step/2 (exact)",
             f"|noise| <= {kappa:g} sigma (per sample probability {_two_sided_tail(kappa):.1e} of exceeding)"]
    return np.concatenate([fc, enc]), notes


def noise_bound(l1: dict, n_joints: int, sigma: float, kappa: float = 4.0) -> np.ndarray:
    """``κ σ ‖h_j‖₂``: bound of each error component's response to white Gaussian encoder noise.

    The response ``Σ_i h(i) n(k − i)`` to independent ``N(0, σ²)`` samples is Gaussian with
    standard deviation ``σ (Σ_i Σ_c h_jc(i)²)^½``, so it exceeds ``κ`` of those with
    probability ``erfc(κ/√2)`` per sample and component.

    Parameters
    ----------
    l1 : dict
        :func:`l1_bound`'s result (its ``l2_per_channel``; encoder channels last).
    n_joints : int
        Joints N (the last N channels are the encoders).
    sigma : float
        Noise standard deviation.
    kappa : float
        Bound in standard deviations.
    """
    l2 = l1["l2_per_channel"][:, -n_joints:]
    return kappa * sigma * np.sqrt(np.sum(l2 ** 2, axis=1))


def _two_sided_tail(kappa: float) -> float:
    from math import erfc, sqrt

    return erfc(kappa / sqrt(2))


# ----------------------------------------------------------------------------- runs



def error_of_arrays(arrays: dict) -> np.ndarray:
    """``e_q`` per sample (T × N), as ``metrics.json``'s ``error_norm`` measures it.

    Parameters
    ----------
    arrays : dict
        A run's ``log.npz`` arrays.
    """
    n = int(np.sum(arrays["actuated"]))
    return np.hstack([arrays["q_ctrl"][:, :n] - arrays["q_ref"], arrays["q_ctrl"][:, n:] - arrays["q_bem"]])


def _deterministic_errors(name: str, scenario) -> tuple:
    from ..experiment import get_experiment, log_arrays
    from ..simulation import simulate

    s = deterministic_copy(scenario)
    setup = get_experiment(name).build(s)
    log = simulate(setup.loop, s.duration, setup.q0, setup.v0, impact=setup.impact,
                   unactuated_bound=setup.unactuated_bound, actuated_bound=setup.actuated_bound,
                   bem_guess=setup.bem_guess, label=f"{name} (deterministic)")
    arrays = log_arrays(setup.loop, log)
    return arrays["t"], error_of_arrays(arrays), log.status


def certified_bound(result, kappa: float = 4.0, channels: Optional[LoopChannels] = None,
                    resimulate: Optional[bool] = None) -> dict:
    """The certified ultimate bound of a run (the ``bound`` section of ``metrics.json``).

    Parameters
    ----------
    result : RunResult
        A finished run.
    kappa : float
        Noise bound in standard deviations.
    channels : LoopChannels, optional
        A linearisation already computed for this scenario.
    resimulate : bool, optional
        ``True``: simulate the deterministic loop over the whole run. Default: with a
        periodic reference, no push and a run longer than the steady window plus 1.25
        reference periods, simulate it only to there and take later samples from its
        periodic orbit (:func:`~eic_drake.analysis.orbit.deterministic_errors_from_orbit`,
        docs/bounds.md#orbit-bound); the re-simulation otherwise.

    Returns
    -------
    dict
        ``radius`` (bound of ``‖e_q‖₂`` over the steady window), ``norm``, ``assumptions``,
        ``ratio`` (radius / observed max steady ``‖e_q‖``), ``b`` (ℓ1 bound per
        component), ``contained_fraction`` (samples with every ``|e_j| ≤ |e_nom,j| + b_j``),
        ``inside_fraction`` (samples with ``‖e_q‖ ≤ radius``), ...
    """
    from ..experiment import get_experiment
    from ..metrics import steady_mask

    scenario = result.scenario
    if getattr(result.setup.loop.controller, "feedforward", None) == "trajectory":
        raise EicError("time-varying controller (TVLQR): the one-period map at the upright is not its "
                       "linearisation; no certified bound")
    if not np.any(np.asarray(result.arrays["t"]) >= scenario.steady_window - 1e-12):
        raise EicError(f"no samples after the steady window ({scenario.steady_window:g} s): no bound")
    if channels is None:
        setup = get_experiment(result.name).build(analysis_copy(scenario))
        channels = loop_channels(setup)
    gap = scenario.reality_gap()
    N = len(channels.error_names)
    W_worst, notes = channel_bounds(result.setup.loop, gap, kappa)
    W = W_worst.copy()
    W[N:] -= kappa * gap.noise_std  # quantisation worst case; the noise is Gaussian (noise_bound)
    l1 = l1_bound(channels, W)
    b_noise = noise_bound(l1, N, gap.noise_std, kappa)
    b = l1["b"] + b_noise
    b_worst = l1_bound(channels, W_worst)["b"]
    notes[-1] = (f"encoder noise white Gaussian: its filtered response within {kappa:g} of its standard "
                 f"deviation per component (probability {_two_sided_tail(kappa):.1e} per sample of exceeding)")
    from .orbit import deterministic_errors_from_orbit

    t = result.arrays["t"]
    from_orbit = None
    if channels.x_star is not None and channels.error_of is not None and resimulate is not True:
        try:
            from_orbit = deterministic_errors_from_orbit(result, channels)
        except EicError:  # no orbit (e.g. it does not settle): the whole re-simulation decides
            from_orbit = None
    if from_orbit is not None:  # the run's own samples on the deterministic loop's orbit (no whole re-simulation)
        t_nom, e_nom, status, eps_nom = t, from_orbit["e"], "ok", from_orbit["eps"]
        source = (f"orbit: simulated to {from_orbit['orbit']['k'][-1] * channels.period:g} s, later samples at "
                  "their phase of the reference period")
    else:
        t_nom, e_nom, status = _deterministic_errors(result.name, scenario)
        eps_nom, source = np.zeros(N), "simulated: the whole run length"
    e = error_of_arrays(result.arrays)
    k = min(len(t), len(t_nom))
    mask = steady_mask(t[:k], scenario.steady_window)
    if status != "ok" or not mask.any():
        raise EicError(f"deterministic loop {status} or no steady samples: no bound")
    env = np.abs(e_nom[:k]) + eps_nom + b
    r_k = np.linalg.norm(env, axis=1)
    radius = float(r_k[mask].max())
    e_norm = np.linalg.norm(e[:k], axis=1)
    observed = float(e_norm[mask].max())
    contained = np.all(np.abs(e[:k]) <= env * (1 + 1e-9), axis=1)
    radius_worst = float(np.linalg.norm(np.abs(e_nom[:k]) + eps_nom + b_worst, axis=1)[mask].max())
    assumptions = notes + [
        "deviation from the deterministic loop is first order: the one-period map linearised at the upright "
        f"(spectral radius {channels.spectral_radius:.5f}) describes it",
        "the deterministic loop (same plant, parameter errors, viscous friction, delay, reference, impact) "
        "is simulated, not bounded",
    ]
    if from_orbit is not None:
        assumptions.append("the deterministic loop is simulated to the end of the steady window's first reference "
                           "period; later samples take its periodic orbit's value at their phase, with the orbit's "
                           f"closure and interpolation error (max {float(np.max(eps_nom)):.1e}) added to the envelope")
    return {
        "available": True,
        "radius": radius,
        "norm": "max over the steady window of ||e_q||_2, e_q = [q_a - q_a^d; q_u - q_u^e] (controller coordinates)",
        "assumptions": assumptions,
        "ratio": radius / observed if observed > 0 else float("inf"),
        "observed_max": observed,
        "b": [float(x) for x in b],
        "b_norm": float(np.linalg.norm(b)),
        "b_noise": [float(x) for x in b_noise],
        "radius_worst_case": radius_worst,
        "ratio_worst_case": radius_worst / observed if observed > 0 else float("inf"),
        "deterministic_max": float(np.linalg.norm(e_nom[:k], axis=1)[mask].max()),
        "deterministic_source": source,
        "deterministic_eps": [float(x) for x in eps_nom],
        "contained_fraction": float(np.mean(contained[mask])),
        "inside_fraction": float(np.mean(e_norm[mask] <= radius)),
        "channel_bounds": {nm: float(w) for nm, w in zip(channels.channel_names, W)},
        "error_names": channels.error_names,
        "spectral_radius": channels.spectral_radius,
        "impulse_steps": int(l1["steps"]),
        "kappa": float(kappa),
        "noise_std": float(gap.noise_std),
    }


def bound_metrics(result) -> dict:
    """Metrics hook: ``{"bound": certified_bound(result)}``; never raises (says why instead).

    Parameters
    ----------
    result : RunResult
        A finished run.
    """
    if result.metrics.get("status") != "ok":
        return {"bound": {"available": False, "reason": f"run {result.metrics.get('status')}"}}
    try:
        return {"bound": certified_bound(result)}
    except EicError as exc:
        return {"bound": {"available": False, "reason": str(exc)}}
    except Exception as exc:  # a run must finish even if the analysis fails
        return {"bound": {"available": False, "reason": f"{type(exc).__name__}: {exc}"}}
