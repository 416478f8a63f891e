"""Robots from URDF: the partition comes from the plant's actuators."""

import numpy as np
import pytest

from eic_drake.errors import PartitionError
from eic_drake.robots import SHIPPED_ROBOTS, joint_damping, make_plant, partition_of, resolve_robot

EXPECTED = {
    "furuta": (("theta1", "theta2"), (True, False)),
    "leg3": (("theta1", "theta2", "theta3"), (True, True, False)),
    "leg3_b2": (("theta1", "theta2", "theta3"), (True, True, False)),
    "triple_cart": (("x", "theta1", "theta2", "theta3"), (True, False, False, False)),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_partition_read_from_urdf(name):
    part = partition_of(make_plant(name))
    joints, actuated = EXPECTED[name]
    assert part.joint_names == joints
    assert part.actuated == actuated
    assert part.n == sum(actuated) and part.m == len(joints) - sum(actuated)
    # B = [I; 0] after reordering by the partition.
    B = part.permutation() @ part.actuation_matrix()
    assert np.allclose(B[: part.n], np.eye(part.n)) and np.allclose(B[part.n:], 0)


def test_families():
    assert partition_of(make_plant("furuta")).family == "EIC"
    assert partition_of(make_plant("leg3")).family == "PEIC/NEIC"
    assert partition_of(make_plant("triple_cart")).family == "CEIC"


def test_no_effort_limits_on_actuators():
    for name in SHIPPED_ROBOTS:
        plant = make_plant(name)
        for idx in plant.GetJointActuatorIndices():
            assert np.isinf(plant.get_joint_actuator(idx).effort_limit()), name


def test_urdf_damping_is_read():
    assert np.allclose(joint_damping(make_plant("furuta")), [0.0024, 0.0024])


def test_user_urdf_by_path_and_unknown_joint():
    name, path = resolve_robot("furuta")
    plant = make_plant(str(path))
    part = partition_of(plant)
    assert part.index("theta2") == 1
    with pytest.raises(PartitionError, match="unknown joint 'theta9'"):
        part.index("theta9")
