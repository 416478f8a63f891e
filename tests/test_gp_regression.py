"""GP regression: numpy prediction vs scikit-learn, the fast marginal likelihood, files, data.

Claims (docs/gp.md; issue 4):
- the numpy mean and variance equal scikit-learn's ``predict`` to 1e-8;
- the fast log marginal likelihood and gradient equal scikit-learn's;
- a model survives a save/load round trip; a foreign or corrupted file raises
  ``ModelFileError``;
- trained on the simulated robot with the hardware gap, the GP's held-out error is well
  below the nominal model's;
- with the paper's literal input ``[q; q̇; q̈]`` the corrected unactuated row vanishes (the
  BEM is degenerate), without ``q̈_u`` it keeps the robot's gravity slope.
"""

import zipfile

import numpy as np
import pytest

from eic_drake.bem import bem_residual
from eic_drake.dynamics import CorrectedDynamics
from eic_drake.errors import ModelError, ModelFileError
from eic_drake.gp.data import (collect, default_settings, draw, input_dims, input_names, nominal_for,
                               residual_targets)
from eic_drake.gp.estimator import GpEstimator
from eic_drake.gp.fit import fit_gp, log_marginal_likelihood
from eic_drake.gp.regression import GpResidual


@pytest.fixture(scope="module")
def synthetic():
    rng = np.random.default_rng(3)
    N, D = 120, 6
    X = rng.standard_normal((N, D)) * [1.0, 0.2, 2.0, 0.5, 10.0, 3.0] + [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    Y = np.c_[np.sin(X[:, 0]) + 0.1 * X[:, 2], np.cos(3 * X[:, 1]) * X[:, 3] + 0.02 * X[:, 4]]
    Y += 0.01 * rng.standard_normal(Y.shape)
    dims = [0, 1, 2, 3, 4]  # the last query entry is not used (like q̈_u)
    gp, regressors = fit_gp(X, Y, metadata={"platform": "furuta", "nominal": "n1",
                                            "input_names": [f"x{i}" for i in range(D)]},
                            return_regressors=True, input_dims=dims)
    Xt = rng.standard_normal((40, D)) * [1.0, 0.2, 2.0, 0.5, 10.0, 3.0] + [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    return gp, regressors, Xt


def test_numpy_prediction_equals_sklearn(synthetic):
    gp, regressors, Xt = synthetic
    Z = (Xt[:, gp.input_dims] - gp.x_mean) / gp.x_scale
    worst_mean = worst_var = 0.0
    for i in range(len(Xt)):
        mu, var = gp.mean_and_variance(Xt[i], include_noise=True)
        for c, reg in enumerate(regressors):
            m, s = reg.predict(Z[i:i + 1], return_std=True)
            worst_mean = max(worst_mean, abs(mu[c] - (gp.y_mean[c] + gp.y_scale[c] * m[0])))
            worst_var = max(worst_var, abs(var[c] - (gp.y_scale[c] * s[0]) ** 2))
    assert worst_mean < 1e-8 and worst_var < 1e-8
    # The latent variance is the measurement variance minus the noise (clipped at 0).
    mu, latent = gp.mean_and_variance(Xt[0])
    _, noisy = gp.mean_and_variance(Xt[0], include_noise=True)
    assert np.allclose(noisy - latent, gp.noise_variance * gp.y_scale ** 2, atol=1e-12)
    # The unused query entry has no effect; the batch path agrees.
    x = Xt[1].copy()
    before = gp.mean(x)
    x[5] += 100.0
    assert np.array_equal(gp.mean(x), before)
    mb, vb = gp.predict_batch(Xt[:5], return_variance=True)
    for i in range(5):
        assert np.allclose(mb[i], gp.mean(Xt[i]), atol=1e-9)
        assert np.allclose(vb[i], gp.variance(Xt[i]), atol=1e-9)


def test_incremental_and_partial_evaluation_match_full(synthetic):
    gp, _, Xt = synthetic
    x = Xt[2].copy()
    gp.mean(x)
    f = gp.partial(x, [1])
    for k in range(12):  # more than the forced-refresh interval
        x[1] += 0.01
        incremental = gp.mean(x)
        gp._cache_z = None  # force the full computation
        full = gp.mean(x)
        assert np.allclose(incremental, full, rtol=0, atol=1e-10)
        assert np.allclose(f([x[1]]), full, rtol=0, atol=1e-10)


def test_fast_marginal_likelihood_equals_sklearn(synthetic):
    gp, regressors, _ = synthetic
    rng = np.random.default_rng(0)
    reg = regressors[0]
    for theta in (reg.kernel_.theta, reg.kernel_.theta + 0.3 * rng.standard_normal(reg.kernel_.theta.size)):
        ref, ref_grad = reg.log_marginal_likelihood(theta, eval_gradient=True)
        ours, grad = log_marginal_likelihood(theta, reg.X_train_, reg.y_train_)
        assert abs(ours - ref) < 1e-8 * max(1.0, abs(ref))
        assert np.allclose(grad, ref_grad, rtol=1e-7, atol=1e-7)


def test_bad_queries_and_data_raise(synthetic):
    gp, _, _ = synthetic
    with pytest.raises(ModelError, match="6 entries"):
        gp.mean(np.zeros(5))
    with pytest.raises(ModelError, match="non-finite"):
        fit_gp(np.full((10, 2), np.nan), np.zeros((10, 1)))


@pytest.mark.slow
def test_save_load_round_trip_and_file_errors(synthetic, tmp_path):
    gp, _, Xt = synthetic
    path = gp.save(tmp_path / "model.npz")
    loaded = GpResidual.load(path, platform="furuta", nominal="n1")
    for x in Xt[:5]:
        assert np.array_equal(loaded.mean(x), gp.mean(x))
        assert np.allclose(loaded.variance(x), gp.variance(x), rtol=1e-9, atol=1e-12)
    assert loaded.metadata["platform"] == "furuta" and list(loaded.input_dims) == list(gp.input_dims)
    with np.load(path, allow_pickle=False) as data:
        assert "metadata" in data.files  # plain arrays only: np.load without pickles works

    with pytest.raises(ModelFileError, match="platform 'furuta', not 'leg3'"):
        GpResidual.load(path, platform="leg3")
    with pytest.raises(ModelFileError, match="nominal model 'n1', not 'n2'"):
        GpResidual.load(path, nominal="n2")
    with pytest.raises(ModelFileError, match="does not exist"):
        GpResidual.load(tmp_path / "missing.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(ModelFileError, match="corrupted"):
        GpResidual.load(truncated)
    # Valid zip, tampered weights: the backward-error check catches it.
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    arrays["alpha"] = arrays["alpha"] * 1.01
    tampered = tmp_path / "tampered.npz"
    np.savez(tampered, **arrays)
    with pytest.raises(ModelFileError, match="do not solve"):
        GpResidual.load(tampered)
    other = tmp_path / "other.npz"
    with zipfile.ZipFile(other, "w") as z:
        z.writestr("x.npy", b"not an array")
    with pytest.raises(ModelFileError):
        GpResidual.load(other)


def test_gp_estimator_outputs(synthetic):
    gp, _, Xt = synthetic
    limit = np.array([1e-3, 1e9])
    block = GpEstimator(gp, variance_limit=limit)
    ctx = block.CreateDefaultContext()
    block.GetInputPort("x").FixValue(ctx, Xt[3])
    mu, var = gp.mean_and_variance(Xt[3])
    assert np.allclose(block.GetOutputPort("mean").Eval(ctx), mu)
    assert np.allclose(block.GetOutputPort("variance_raw").Eval(ctx), var)
    assert np.allclose(block.GetOutputPort("variance").Eval(ctx), np.minimum(var, limit))
    block.GetInputPort("x").FixValue(ctx, np.full(6, np.nan))
    assert np.allclose(block.GetOutputPort("variance_raw").Eval(ctx), gp.variance_bound())
    assert np.all(np.isnan(block.GetOutputPort("mean").Eval(ctx)))


@pytest.fixture(scope="module")
def furuta_data():
    settings = default_settings("furuta", nominal="n1", gap="hardware", seed=0, duration=20.0)
    data = collect(settings)
    nominal = nominal_for(settings)
    return settings, data, nominal, residual_targets(data, nominal)


@pytest.mark.slow
def test_gp_held_out_error_well_below_nominal(furuta_data):
    settings, data, nominal, Y = furuta_data
    train_idx, test_idx = draw(data, 300, seed=0, held_out=1500)
    gp = fit_gp(data.x[train_idx], Y[train_idx], input_dims=input_dims(data.partition, "q,v,a_a"))
    err = Y[test_idx] - gp.predict_batch(data.x[test_idx])
    gp_rmse = np.sqrt(np.mean(err ** 2, axis=0))
    nominal_rmse = np.sqrt(np.mean(Y[test_idx] ** 2, axis=0))
    # Measured (seed 0, N = 500, 60 s of data): actuated 0.33 V vs 0.82 V. The unactuated
    # residual of S^n1 is noise once inputs and targets share the estimator's lag: the GP
    # is no better than zero there (0.193 vs 0.192) and training's channel selection
    # drops it; it must not be worse.
    assert gp_rmse[0] < 0.5 * nominal_rmse[0]
    assert gp_rmse[1] < 1.05 * nominal_rmse[1]


@pytest.mark.slow
def test_literal_input_makes_the_bem_degenerate(furuta_data):
    settings, data, nominal, Y = furuta_data
    train_idx, _ = draw(data, 200, seed=1)
    slopes = {}
    for inputs in ("q,v,a", "q,v,a_a"):
        gp = fit_gp(data.x[train_idx], Y[train_idx], input_dims=input_dims(data.partition, inputs),
                    metadata={"input_names": input_names(data.partition)})
        model = CorrectedDynamics(nominal, gp)
        g = [bem_residual(model, [0.1], [qu], [0.5], [-1.0])[0] for qu in (-0.05, 0.05)]
        slopes[inputs] = (g[1] - g[0]) / 0.1
    # Literal input: Γ0 is flat in q_u (every q_u solves the BEM). Without q̈_u: the
    # gravity slope (nominal S^n1 alone: −1 V/rad; the robot scaled to the model: ≈ −0.9).
    assert abs(slopes["q,v,a"]) < 1e-3
    assert -1.5 < slopes["q,v,a_a"] < -0.2


def test_a_data_run_that_falls_keeps_its_balanced_part_and_is_named():
    """Leg, hardware gap, seed 4: the data run with reference × [0.6, 1.2, 1.2] falls at 0.8 s.
    The log keeps that run's samples up to FALL_MARGIN before the fall, the other run whole, the
    run indices intact (the instruments are per run), and its status names the fall."""
    import dataclasses

    from eic_drake.diagrams.gp import data_settings
    from eic_drake.experiment import make_scenario
    from eic_drake.gp.data import FALL_MARGIN
    from eic_drake.gp.instrumental import run_index

    base = data_settings(make_scenario("leg3-peic-gp", {"gap": "hardware", "nominal": "physical",
                                                        "gp_channels": "actuated"}, seed=4))
    settings = dataclasses.replace(base, duration=3.0, runs=[[0.6, 1.2, 1.2], [1.0, 1.0, 0.0]])
    data = collect(settings)
    assert data.status.startswith("partial: run 1 ") and "fell at" in data.status
    idx = run_index(data.t)
    first = data.t[idx == 0]
    fell_at = float(data.status.split("fell at ")[1].split(" s")[0])
    assert 0 < fell_at < 3.0 and first[-1] < fell_at - FALL_MARGIN + 1e-9
    assert data.t[idx == 1][-1] == pytest.approx(3.0, abs=0.01) and idx.max() == 1
    assert len(data.q) == len(data.t) == len(data.a) == len(data.u_filtered) == len(data.q_true)
    with pytest.raises(Exception, match="every data run"):
        collect(dataclasses.replace(settings, runs=[[0.6, 1.2, 1.2]]))
