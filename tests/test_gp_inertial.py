"""The URDF's inertial parameters identified by instrumental variables (``inertial-iv``, issue 12).

docs/gp.md#inertial-basis. Cheap tests on synthetic leg data (the URDF with known body
factors, errors-in-variables accelerations, no simulation); one slow closed-loop run.
"""

import types

import numpy as np
import pytest

from eic_drake.errors import ConfigurationError, ModelError
from eic_drake.gap import RealityGap, apply_parameter_errors
from eic_drake.gp.data import default_settings
from eic_drake.gp.inertial import FEATURES, InertialBasis, InertialPart, fit_inertial
from eic_drake.gp.instrumental import excitation_frequencies, fit_parametric
from eic_drake.robots import make_plant, partition_of

#: Body factors of the synthetic robot: link 2 and link 3 with mass errors of opposite sign
#: (hardware gap, seed 3), which one URDF gravity scale plus a constant cannot hold.
TRUE_FACTORS = {"link1": (1.2, 0.8, 0.95), "link2": (0.8, 1.2, 1.05), "link3": (1.2, 0.8, 0.95)}


def _inverse_dynamics(plant, ctx, q, v, a):
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    return plant.CalcMassMatrix(ctx) @ a + plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)


def _gravity(plant, ctx, q):
    plant.SetPositions(ctx, q)
    return -plant.CalcGravityGeneralizedForces(ctx)


def _synthetic(noise=2.0):
    """A data log of the leg whose bodies have :data:`TRUE_FACTORS`: the actuated joints move
    on the data run's excitation (θ2 within ±0.45 rad), link 3 sways about its absolute upright,
    the measured acceleration carries white noise (errors in variables), targets for the
    URDF nominal ``H^e = τ − D q̂̈ − H``."""
    settings = default_settings("leg3", nominal="physical", formulation="inertial-iv", runs=[[1.0, 1.0, 0.0]])
    plant = make_plant("leg3")
    true_ctx, urdf_ctx = plant.CreateDefaultContext(), plant.CreateDefaultContext()
    for name, f in TRUE_FACTORS.items():
        from eic_drake.gp.inertial import set_body_factors

        body = plant.GetBodyByName(name)
        set_body_factors(plant, true_ctx, [body], [f])
    rng = np.random.default_rng(12)
    t = np.arange(0.0, 30.0, 1 / 200)
    w = excitation_frequencies(settings, settings.runs[0])    # 1.5, 3 (reference), 9, 7, 13 (dither)
    terms = [[(0.35, w[0]), (0.01, w[2])], [(0.3, w[1]), (0.1, w[0]), (0.02, w[3]), (0.01, w[4])]]
    Q, V, A = (np.zeros((t.size, 3)) for _ in range(3))
    for j, tj in enumerate(terms):
        for amp, om in tj:
            Q[:, j] += amp * np.sin(om * t)
            V[:, j] += amp * om * np.cos(om * t)
            A[:, j] -= amp * om * om * np.sin(om * t)
    lean = [(0.08, w[3]), (0.05, w[0])]                      # link 3 sways about its upright
    Q[:, 2], V[:, 2], A[:, 2] = -Q[:, 1], -V[:, 1], -A[:, 1]
    for amp, om in lean:
        Q[:, 2] += amp * np.sin(om * t)
        V[:, 2] += amp * om * np.cos(om * t)
        A[:, 2] -= amp * om * om * np.sin(om * t)
    A_meas = A + noise * rng.standard_normal(A.shape)
    Y = np.array([_inverse_dynamics(plant, true_ctx, q, v, a) - _inverse_dynamics(plant, urdf_ctx, q, v, am)
                  for q, v, a, am in zip(Q, V, A, A_meas)])
    data = types.SimpleNamespace(t=t, q=Q, v=V, a=A_meas, partition=partition_of(plant))
    return dict(settings=settings, data=data, Y=Y, plant=plant, true_ctx=true_ctx, urdf_ctx=urdf_ctx)


@pytest.fixture(scope="module")
def synthetic():
    """:func:`_synthetic` once per module."""
    return _synthetic()


def test_inertial_basis_extrapolates_the_gravity_error_where_one_gravity_scale_does_not(synthetic):
    s = synthetic
    part = fit_inertial(s["data"], s["Y"], "leg3", s["settings"], usable=np.arange(s["data"].t.size))
    old = fit_parametric(s["data"], s["Y"], "leg3", s["settings"], usable=np.arange(s["data"].t.size))
    plant = s["plant"]
    errors_new, errors_old = [], []
    for th2 in (-0.8, 0.8):                                   # outside the data (|θ2| ≤ 0.45)
        q = np.array([0.2, th2, -th2])
        truth = _gravity(plant, s["true_ctx"], q)[1] - _gravity(plant, s["urdf_ctx"], q)[1]
        _, h_new = part.terms(q, np.zeros(3))
        _, h_old = old.terms(q, np.zeros(3))
        errors_new.append(abs(h_new[1] - truth))
        errors_old.append(abs(h_old[1] - truth))
    # N m; the gravity error itself is +0.015 and −0.154 there, the single scale's fit is off by ≈ 0.14
    assert max(errors_new) < 0.05
    assert min(errors_old) > 0.1
    # The inertia of the actuated rows, off the data as well: the correction removes most of D − D_URDF.
    q = np.array([0.2, -0.8, 0.8])
    A_hat, _ = part.terms(q, np.zeros(3))
    plant.SetPositions(s["true_ctx"], q)
    plant.SetPositions(s["urdf_ctx"], q)
    dD = plant.CalcMassMatrix(s["true_ctx"]) - plant.CalcMassMatrix(s["urdf_ctx"])
    assert np.max(np.abs(A_hat[:2] - dD[:2])) < 0.5 * np.max(np.abs(dD[:2]))
    # Link 3's mass factor is identified (the prior pulls only the unobservable directions).
    assert part.beta[2, 0] == pytest.approx(TRUE_FACTORS["link3"][0] - 1.0, abs=0.05)


def test_inertial_part_round_trips_predicts_its_terms_and_drops_its_coulomb_feature():
    part = InertialPart("leg3", [[0.1, -0.1, 0.02], [-0.2, 0.1, 0.0], [0.15, 0.0, -0.03]],
                        [[0.001, 0.03, 0.0], [0.006, 0.02, -0.01], [0.0, 0.001, 0.0]])
    q, v, a = np.array([0.1, -0.3, 0.4]), np.array([0.5, -1.0, 0.8]), np.array([2.0, -3.0, 1.0])
    A, h = part.terms(q, v)
    again = InertialPart.from_json(part.to_json())
    A2, h2 = again.terms(q, v)
    np.testing.assert_allclose(A2, A, rtol=0, atol=1e-15)
    np.testing.assert_allclose(h2, h, rtol=0, atol=1e-15)
    np.testing.assert_allclose(part.predict(q[None], v[None], a[None])[0], A @ a + h, atol=1e-14)
    # the corrected model is the URDF with the scaled bodies: D + A = D_β
    plant = make_plant("leg3")
    ctx, ctx0 = plant.CreateDefaultContext(), plant.CreateDefaultContext()
    factors = 1.0 + part.beta
    gap_like = {b.name(): tuple(f) for b, f in zip(part.bodies, factors)}
    from eic_drake.gp.inertial import set_body_factors

    set_body_factors(plant, ctx, part.bodies, [gap_like[b.name()] for b in part.bodies])
    for c in (ctx, ctx0):
        plant.SetPositions(c, q)
    np.testing.assert_allclose(plant.CalcMassMatrix(ctx) - plant.CalcMassMatrix(ctx0), A, atol=1e-14)
    no_c = part.without_coulomb()
    k = FEATURES.index("coulomb")
    assert np.all(no_c.w[:, k] == 0) and np.all(part.w[:, k] != 0)
    _, h3 = no_c.terms(q, v)
    np.testing.assert_allclose(h - h3, part.w[:, k] * np.tanh(v / 0.05), atol=1e-14)


def test_inertial_part_refuses_a_non_physical_body_and_the_basis_matches_the_gap():
    with pytest.raises(ModelError, match="not all positive"):
        InertialPart("leg3", [[-1.2, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], np.zeros((3, 3)))
    # the regressor of a factor is the change of the inverse dynamics when the gap scales it:
    # apply_parameter_errors' scaling of link 3's mass by 1.2 = 0.2 × its mass column.
    basis = InertialBasis("leg3")
    plant = make_plant("leg3")
    ctx0 = plant.CreateDefaultContext()
    gap = RealityGap(parameter_error=0.2)
    factors = apply_parameter_errors(plant, plant.CreateDefaultContext(), gap, 0)
    ctx = plant.CreateDefaultContext()
    apply_parameter_errors(plant, ctx, gap, 0)
    q, v, a = np.array([0.3, -0.2, 0.5]), np.array([0.4, 1.0, -0.7]), np.array([1.0, 2.0, -4.0])
    R = basis.regressors(q, v, a)
    beta = np.array([[factors[b.name()][0] - 1, factors[b.name()][1] - 1, 0.0] for b in basis.bodies]).ravel()
    np.testing.assert_allclose(R @ beta, _inverse_dynamics(plant, ctx, q, v, a) - _inverse_dynamics(plant, ctx0, q, v, a),
                               atol=1e-10)


def test_inertial_iv_needs_the_physical_nominal():
    with pytest.raises(ConfigurationError, match="inertial-iv.*physical"):
        default_settings("leg3", nominal="leg3", formulation="inertial-iv")
    assert default_settings("leg3", nominal="physical", formulation="inertial-iv").formulation == "inertial-iv"


@pytest.mark.slow
def test_neic_gp_alpha_half_seed_4_balances_past_the_old_fall_with_the_inertial_basis():
    # structured-iv fell on this seed at 8.1 s; inertial-iv balances 30 s with either BLAS thread
    # count (docs/gp.md#table-2-inertial-basis-on-the-physical-rows-current); 14 s here are
    # well past the old fall. The physical-model NEIC α = 0.5 falls on this seed at 1.0 s.
    from eic_drake.experiment import run_experiment

    r = run_experiment("leg3-neic-gp", dict(gap="hardware", nominal="physical", gp_channels="actuated",
                                            gp_formulation="inertial-iv", kn=[0, 0, 0, 0], alpha=0.5),
                       duration=14.0, seed=4)
    assert r.metrics["status"] == "ok"
    assert r.metrics["errors"]["theta1"]["mean"] < 0.157     # the model row's only balanced seed: 0.157
