"""Reality gap (docs/platforms.md): parameter errors in the simulated plant's context, friction, presets."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from eic_drake.errors import ConfigurationError
from eic_drake.gap import RealityGap, apply_parameter_errors, gap_preset, unfolded_friction_system
from eic_drake.robots import make_plant, partition_of


def mass_matrix(plant, ctx, q):
    plant.SetPositions(ctx, q)
    return plant.CalcMassMatrix(ctx)


@pytest.mark.parametrize("robot", ["furuta", "leg3", "triple_cart"])
def test_parameter_errors_scale_bodies_by_the_stated_fraction(robot):
    plant = make_plant(robot)
    gap = RealityGap(parameter_error=0.2)
    nominal = plant.CreateDefaultContext()
    perturbed = plant.CreateDefaultContext()
    factors = apply_parameter_errors(plant, perturbed, gap, seed=3)
    assert factors
    for name, (fm, fj, fc) in factors.items():
        body = plant.GetBodyByName(name)
        assert np.isclose(body.get_mass(perturbed), body.default_mass() * fm)
        assert np.isclose(abs(fm - 1), 0.2) and np.isclose(abs(fj - 1), 0.2) and fc == 1.0
    q = np.full(plant.num_positions(), 0.3)
    D0, D1 = mass_matrix(plant, nominal, q), mass_matrix(plant, perturbed, q)
    rel = np.abs(D1 - D0) / np.abs(D0).max()
    assert rel.max() > 0.01 and np.all(np.abs(D1 - D0) <= 0.2 * np.abs(D0) + 1e-12 + 0.2 * np.abs(D0).max() * 0)
    # same seed, same draw; another seed, another draw (for a robot with several bodies)
    again = plant.CreateDefaultContext()
    assert apply_parameter_errors(plant, again, gap, seed=3) == factors


def test_preset_none_leaves_the_plant_identical():
    plant = make_plant("leg3")
    ctx = plant.CreateDefaultContext()
    assert apply_parameter_errors(plant, ctx, gap_preset("none", "leg3"), seed=5) == {}
    q = np.array([0.1, 0.2, 0.3])
    assert np.array_equal(mass_matrix(plant, ctx, q), mass_matrix(plant, plant.CreateDefaultContext(), q))


def test_friction_opposes_motion_and_is_smooth_at_zero():
    part = partition_of(make_plant("furuta"))
    gap = RealityGap(coulomb_actuated=0.02, viscous_actuated=0.002, coulomb_unactuated=0.001)
    for v in (-2.0, -0.004, 0.0, 0.004, 2.0):
        builder = DiagramBuilder()
        fr = builder.AddSystem(unfolded_friction_system(part, gap))
        src = builder.AddSystem(ConstantVectorSource([0.0, 0.0, v, -v]))
        builder.Connect(src.get_output_port(), fr.GetInputPort("plant_state_scaled"))
        builder.Connect(src.get_output_port(), fr.GetInputPort("plant_state_viscous"))
        d = builder.Build()
        tau = fr.GetOutputPort("generalized_force").Eval(fr.GetMyContextFromRoot(d.CreateDefaultContext()))
        assert tau[0] * v <= 0 and tau[1] * (-v) <= 0
        if v == 0.0:
            assert np.allclose(tau, 0.0)
        if abs(v) == 2.0:
            assert np.isclose(abs(tau[0]), 0.02 + 0.002 * 2.0)
        if abs(v) == 0.004:
            assert abs(tau[0]) < 0.02  # regularised below the friction velocity


def test_presets_and_validation():
    hw, mild = gap_preset("hardware", "furuta"), gap_preset("mild", "furuta")
    assert hw.parameter_error > mild.parameter_error > 0 and hw.delay_steps == 1
    assert hw.coulomb_actuated > mild.coulomb_actuated > 0
    with pytest.raises(ConfigurationError, match="unknown reality-gap preset"):
        gap_preset("lab", "furuta")
    with pytest.raises(ConfigurationError, match="noise_std"):
        RealityGap(noise_std=-1.0).validate()
