"""Instrumental-variable identification of the acceleration terms (``structured-iv``, issue 12).

docs/gp.md#instrumental-variables. Cheap tests on synthetic data, one short data run of
the Furuta under the ``hardware`` gap (20 s, no GP fit).
"""

import numpy as np
import pytest

from eic_drake.errors import ModelError
from eic_drake.gp.data import collect, default_settings, nominal_for, residual_targets
from eic_drake.gp.instrumental import (PhysicalBasis, excitation_frequencies, fit_parametric, instruments,
                                       run_index, two_stage_least_squares)
from eic_drake.gp.structured import fit_structured


def test_2sls_recovers_a_known_inertia_where_least_squares_is_attenuated():
    # Errors in variables: y = u − D̄ â with the measured acceleration â = ẍ + n; the truth
    # u = D ẍ + c ẋ. Least squares of y on [â, ẋ, 1] attenuates D − D̄ towards −D̄; the
    # excitation's sinusoids are independent of n and recover it.
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 60.0, 1 / 400)
    freqs = [0.8, 1.6, 2.7, 11.0, 17.0]
    amps = [0.5, 0.3, 0.2, 0.004, 0.002]
    x_dd = sum(-a * w * w * np.sin(w * t) for a, w in zip(amps, freqs))
    x_d = sum(a * w * np.cos(w * t) for a, w in zip(amps, freqs))
    D, c, D_bar = 0.065, 0.6, 0.02
    u = D * x_dd + c * x_d + 0.05 * rng.standard_normal(t.size)
    a_meas = x_dd + 8.0 * rng.standard_normal(t.size)     # noise comparable with the signal
    y = u - D_bar * a_meas
    Phi = np.column_stack([a_meas, x_d, np.ones_like(t)])
    Z = np.column_stack([f(w * t) for w in freqs for f in (np.sin, np.cos)] + [np.ones_like(t)])
    ls = np.linalg.lstsq(Phi, y, rcond=None)[0]
    iv = two_stage_least_squares(Phi, Z, y)
    assert abs(D_bar + ls[0] - D) > 0.3 * D                # least squares: biased by > 30 %
    assert D_bar + iv[0] == pytest.approx(D, rel=0.05)     # 2SLS: within 5 %
    assert iv[1] == pytest.approx(c, rel=0.05)
    with pytest.raises(ModelError, match="instruments"):
        two_stage_least_squares(Phi, Z[:, :2], y)


def test_instruments_are_per_run_blocks_of_the_excitation():
    st = default_settings("leg3")
    f0 = excitation_frequencies(st, st.runs[0])
    f1 = excitation_frequencies(st, st.runs[1])
    assert f0[:2] == pytest.approx([1.5, 3.0]) and f1[:2] == pytest.approx([1.5 * 0.9, 3.0 * 0.9])
    assert 9.0 in f0 and 13.0 in f1                        # the dither is not scaled
    t = np.concatenate([np.arange(0, 1, 0.1)] * len(st.runs))
    assert run_index(t).tolist() == sum([[r] * 10 for r in range(len(st.runs))], [])
    Z = instruments(t, st)
    assert Z.shape == (t.size, sum(1 + 2 * len(excitation_frequencies(st, v)) for v in st.runs))
    # every row has exactly its own run's columns: the constant of run r is 1 on run r only.
    assert np.count_nonzero(Z[:10, len(f0) * 2 + 1:]) == 0
    assert Z[10:20, 0].sum() == 0 and Z[10:20, 2 * len(f0) + 1].sum() == 10


def test_gravity_basis_is_the_gradient_of_the_urdf_potential():
    basis = PhysicalBasis("furuta", [[0, 1], [0]])
    plant, ctx = basis._plant, basis._plant.CreateDefaultContext()
    q, h = np.array([0.3, 0.4]), 1e-6
    grad = []
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        V = []
        for s in (1, -1):
            plant.SetPositions(ctx, q + s * e)
            V.append(plant.CalcPotentialEnergy(ctx))
        grad.append((V[0] - V[1]) / (2 * h))
    assert basis.gravity(q) == pytest.approx(grad, abs=1e-6)
    assert abs(basis.gravity(q)[1]) > 1e-3 and basis.gravity(np.zeros(2))[1] == pytest.approx(0.0, abs=1e-9)
    # The basis is the full H = C(q, q̇) q̇ − τ_g: at rest the gravity, in motion also the
    # centrifugal term, which for the pendulum row is quadratic in the arm speed.
    assert basis.rest(q, np.zeros(2))[:, 0] == pytest.approx(grad, abs=1e-6)
    h1, h2 = (basis.bias(q, [w, 0.0])[1] - basis.gravity(q)[1] for w in (5.0, 10.0))
    assert abs(h1) > 1e-4 and h2 == pytest.approx(4 * h1, rel=1e-6)


def test_coverage_variance_is_zero_on_the_data_and_one_far_even_when_noise_dominates():
    rng = np.random.default_rng(1)
    M = 80
    X = np.column_stack([rng.uniform(-0.5, 0.5, (M, 2)), rng.normal(0, 1, (M, 2)), rng.normal(0, 5, (M, 2))])
    Y = np.column_stack([0.05 * np.sin(X[:, 2]), 0.02 * X[:, 1]]) + rng.normal(0, 1.0, (M, 2))
    post = fit_structured(X, Y, [True, False], max_iterations=40, acceleration_terms=False)
    cov = fit_structured(X, Y, [True, False], max_iterations=40, acceleration_terms=False,
                         metadata={"variance_kind": "coverage"})
    assert np.all(cov.hyper["sa2"] == 0)
    on = np.array([cov.mean_and_variance(x)[1] for x in X[:20]])
    far = cov.mean_and_variance(np.r_[5.0, 5.0, 20.0, 20.0, 0.0, 0.0])[1]
    assert on.max() < 0.1 and np.all(far > 0.95)
    # The posterior variance of a GP that learned almost nothing stays near 1 on the data.
    assert np.mean([post.mean_and_variance(x)[1] for x in X[:20]]) > 0.5
    with pytest.raises(ModelError, match="variance_kind"):
        fit_structured(X, Y, [True, False], max_iterations=2, metadata={"variance_kind": "bogus"})


def test_coverage_leaves_out_the_cyclic_arm_angle():
    from eic_drake.gp.instrumental import cyclic_coordinates

    # The Furuta's and the leg's first joints turn about the vertical axis: D, C q̇ and τ_g do
    # not depend on them; every other position changes the dynamics.
    assert cyclic_coordinates("furuta") == [0]
    assert cyclic_coordinates("leg3") == [0]
    rng = np.random.default_rng(2)
    M = 60
    X = np.column_stack([rng.uniform(-0.5, 0.5, (M, 2)), rng.normal(0, 1, (M, 2)), rng.normal(0, 5, (M, 2))])
    Y = rng.normal(0, 1.0, (M, 2))
    kw = dict(max_iterations=5, acceleration_terms=False)
    cov = fit_structured(X, Y, [True, False], metadata={"variance_kind": "coverage", "coverage_inputs": [1, 2, 3]}, **kw)
    full = fit_structured(X, Y, [True, False], metadata={"variance_kind": "coverage"}, **kw)
    x = X[3].copy()
    x[0] += 10.0  # the arm far from every training angle, the rest on the data
    assert cov.mean_and_variance(x)[1].max() < 0.1 and full.mean_and_variance(x)[1].min() > 0.95
    x = X[3].copy()
    x[1] += 10.0  # the pendulum angle does count
    assert cov.mean_and_variance(x)[1].min() > 0.95
    with pytest.raises(ModelError, match="coverage_inputs"):
        fit_structured(X, Y, [True, False], metadata={"variance_kind": "coverage", "coverage_inputs": [4]}, **kw)


def test_pruned_gp_remainder_leaves_the_basis_and_the_fast_path_follows():
    from eic_drake.gp.fast_predict import FastStructuredGp
    from eic_drake.gp.instrumental import ParametricPart, acceleration_columns
    from eic_drake.gp.structured import StructuredGp

    rng = np.random.default_rng(5)
    M = 70
    X = np.column_stack([rng.uniform(-0.5, 0.5, (M, 2)), rng.normal(0, 1, (M, 2)), rng.normal(0, 5, (M, 2))])
    # A remainder with an offset (the training subset's sample mean) and a velocity term.
    Y = np.column_stack([0.3 + 0.5 * X[:, 2], 0.2 + 0.1 * np.sin(X[:, 3])]) + rng.normal(0, 0.05, (M, 2))
    cols = acceleration_columns([True, False])
    part = ParametricPart(PhysicalBasis("furuta", cols),
                          [rng.normal(0, 0.1, len(c) + len(PhysicalBasis.FEATURES)) for c in cols])
    meta = {"variance_kind": "coverage", "parametric": part.to_json(), "coverage_inputs": [1, 2, 3]}
    centred = fit_structured(X, Y, [True, False], metadata=meta, max_iterations=30, acceleration_terms=False)
    zero_mean = fit_structured(X, Y, [True, False], metadata=meta, max_iterations=30, acceleration_terms=False,
                               center=False)
    assert np.all(centred.scaling["y_mean"] > 0.1) and np.all(zero_mean.scaling["y_mean"] == 0)
    pruned = StructuredGp(centred.X, centred.Y, centred.hyper, centred.scaling, dict(meta, gp_remainder=[False, True]))
    fast = FastStructuredGp(pruned)
    for x in X[:10] + rng.normal(0, 0.3, (10, 6)):
        q, v = x[:2], x[2:4]
        A_p, h_p = part.terms(q, v)
        A, b = pruned.terms(q, v)
        A_c, b_c = centred.terms(q, v)
        assert np.allclose(A[0], A_p[0]) and b[0] == pytest.approx(h_p[0])     # basis only
        assert np.allclose(A[1], A_c[1]) and b[1] == pytest.approx(b_c[1])     # remainder kept
        assert abs(b_c[0] - h_p[0]) > 0.05
        A_f, b_f = fast.terms(q, v)
        assert np.allclose(A_f, A, atol=1e-10) and np.allclose(b_f, b, atol=1e-10)
        assert np.allclose(fast.mean_and_variance(x)[1], pruned.mean_and_variance(x)[1], atol=1e-6)


@pytest.mark.slow
def test_iv_identifies_the_furuta_arm_inertia_from_a_hardware_gap_data_run():
    from eic_drake.gap import apply_parameter_errors
    from eic_drake.motor import DcMotorParameters

    st = default_settings("furuta", seed=0, duration=20.0, formulation="structured-iv")
    data = collect(st)
    Y = residual_targets(data, nominal_for(st))
    part = fit_parametric(data, Y, "furuta", st)
    basis = part.basis
    plant, ctx = basis._plant, basis._plant.CreateDefaultContext()
    apply_parameter_errors(plant, ctx, st.reality_gap(), st.seed)
    plant.SetPositions(ctx, np.zeros(2))
    D = plant.CalcMassMatrix(ctx) / DcMotorParameters().torque_per_volt     # volts, the data's unit
    D_bar, _ = nominal_for(st).plant_dynamics(np.zeros(2), np.zeros(2))
    D_hat = D_bar + part.A
    assert D_hat[0, 0] == pytest.approx(D[0, 0], rel=0.15)
    assert D_hat[0, 1] == pytest.approx(D[0, 1], rel=0.25)
    # The unactuated row is learned as the robot's scaled by D̄_uu / D_uu.
    assert D_hat[1, 0] / D_bar[1, 1] == pytest.approx(D[1, 0] / D[1, 1], rel=0.15)
    # Least squares on the same regressors is attenuated (the bias this replaces).
    idx = np.flatnonzero(data.t >= st.skip)
    Phi = basis.design(0, basis.rest_batch(data.q[idx], data.v[idx]), data.a[idx])
    ls = np.linalg.lstsq(Phi, Y[idx, 0], rcond=None)[0]
    assert D_bar[0, 0] + ls[0] < 0.6 * D[0, 0]


def test_table1_rows_use_the_iv_formulation_and_pair_every_gp_row():
    from eic_drake.gp.tables import PAIRS, table_rows

    rows = {label: (exp, ov) for label, exp, ov in table_rows("table1")}
    assert rows["S^n1 (GP)"][1]["gp_formulation"] == "structured-iv" == rows["S^n2 (GP)"][1]["gp_formulation"]
    assert rows["S^n2 (GP, paper k_n)"][1]["kn"] == [50.0, 10.0, 500.0, 200.0]
    assert rows["S^n1 (GP, structured)"][1]["gp_formulation"] == "structured"
    for label, (exp, ov) in rows.items():
        assert ov["gap"] == "hardware"
        if exp == "furuta-eic-gp":
            assert PAIRS["table1"][label] == "physical-model EIC"


def test_table2_gp_rows_are_paired_with_their_model_rows():
    from eic_drake.gp.tables import PAIRS, table_rows

    rows = {label: (exp, ov) for label, exp, ov in table_rows("table2")}
    for label, (exp, ov) in rows.items():
        if exp.endswith("-gp"):
            pair = PAIRS["table2"][label]
            assert pair in rows and rows[pair][0] == exp[:-3]
            assert ov.get("alpha") == rows[pair][1].get("alpha")
            # the physical-model rows identify the URDF's body parameters (docs/gp.md#inertial-basis)
            assert ov["gp_formulation"] == ("inertial-iv" if ov.get("nominal") == "physical" else "structured-iv")
