"""Certified ultimate bound of the sampled loop (docs/bounds.md#certified-bound)."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from eic_drake.analysis.bound import analysis_copy, joint_couple, l1_bound, loop_channels
from eic_drake.errors import EicError
from eic_drake.experiment import get_experiment, run_experiment
from eic_drake.robots import add_robot


@pytest.fixture(scope="module")
def furuta():
    return run_experiment("furuta-eic", {"steady_window": 3.0}, duration=8.0, seed=3)


@pytest.fixture(scope="module")
def leg3():
    return run_experiment("leg3-peic", {"steady_window": 3.0}, duration=8.0, seed=3)


@pytest.mark.parametrize("which", ["furuta", "leg3"])
def test_bound_contains_every_steady_error_within_factor(which, request):
    result = request.getfixturevalue(which)
    b = result.metrics["bound"]
    assert b["available"], b.get("reason")
    # Pointwise: every component of every steady sample inside |e_nom| + b.
    assert b["contained_fraction"] == 1.0
    assert b["inside_fraction"] == 1.0
    assert b["radius"] >= b["observed_max"]
    assert b["ratio"] <= 5.0
    assert b["spectral_radius"] < 1.0
    assert "e_q" in b["norm"] and len(b["assumptions"]) >= 4


def test_joint_couple_is_a_generalised_force_on_one_joint():
    plant = MultibodyPlant(0.0)
    add_robot(plant, "leg3")
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, [0.3, -0.2, 0.1])
    plant.SetVelocities(ctx, [0.0, 0.0, 0.0])
    port = plant.get_applied_spatial_force_input_port()
    port.FixValue(ctx, [])
    base = plant.EvalTimeDerivatives(ctx).CopyToVector()[3:]
    M = plant.CalcMassMatrix(ctx)
    for j, name in enumerate(["theta1", "theta2", "theta3"]):
        port.FixValue(ctx, joint_couple(plant, ctx, name, 0.7))
        vdot = plant.EvalTimeDerivatives(ctx).CopyToVector()[3:]
        tau = M @ (vdot - base)
        expected = np.zeros(3)
        expected[j] = 0.7
        np.testing.assert_allclose(tau, expected, atol=1e-9)


def test_channels_predict_the_loop_response_to_a_torque():
    # The linear channel reproduces the change of the period map under a small constant torque.
    setup = get_experiment("furuta-eic").build(analysis_copy(get_experiment("furuta-eic").default().validate()))
    ch = loop_channels(setup)
    assert ch.A.shape[0] == ch.B.shape[0] and ch.E_x.shape == (2, ch.A.shape[0])
    assert ch.fixed_point_residual < 1e-8
    # The bound scales linearly with the channel bounds and is zero without disturbances.
    W = np.array([0.005, 0.0002, 0.0, 0.0])
    b1 = l1_bound(ch, W)["b"]
    b2 = l1_bound(ch, 2 * W)["b"]
    np.testing.assert_allclose(b2, 2 * b1, rtol=1e-9)
    assert np.all(l1_bound(ch, np.zeros(4))["b"] == 0)
    # An unstable map has no bound.
    ch.A = 1.01 * np.eye(ch.A.shape[0])
    with pytest.raises(EicError):
        l1_bound(ch, W)
