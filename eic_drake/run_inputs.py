"""What a scenario gives a simulation: initial state, reference terms and the impact.

:func:`initial_conditions` (``q0, v0`` from ``initial_state`` / ``initial_velocity``),
:func:`reference_terms` (the sum-of-sinusoid reference per actuated coordinate) and
:func:`impact_of` (the ``disturbance`` as an :class:`~eic_drake.push.Impact` at the robot's
push point, docs/robots.md#push). Used by :func:`eic_drake.experiment.closed_loop_setup` and
the experiments' builders; re-exported from :mod:`eic_drake.experiment`.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .errors import PartitionError
from .push import Impact
from .robot_description import robot_weld
from .scenario import Scenario


def initial_conditions(scenario: Scenario, partition, reference, upright=None) -> tuple:
    """``(q0, v0)`` in plant order from ``initial_state`` / ``initial_velocity``.

    Parameters
    ----------
    scenario : Scenario
        Its ``initial_state``, ``initial_velocity`` and ``start_at_reference_velocity``.
    partition : Partition
        The robot's joints.
    reference : SumOfSinusoids
        The reference, for the initial actuated velocities.
    upright : (N,) array_like, optional
        Positions of joints not in ``initial_state`` (default zeros).
    """
    names = list(partition.joint_names)
    q0 = np.zeros(len(names)) if upright is None else np.array(upright, float)
    v0 = np.zeros(len(names))
    for key, table in (("initial_state", scenario.initial_state), ("initial_velocity", scenario.initial_velocity)):
        for joint, value in table.items():
            if joint not in names:
                raise PartitionError(f"{key}: unknown joint '{joint}' (joints: {', '.join(names)})")
    for joint, value in scenario.initial_state.items():
        q0[names.index(joint)] = float(value)
    if scenario.start_at_reference_velocity:
        _, qd_dot, _ = reference.evaluate(0.0)
        for k, joint in enumerate(partition.actuated_names):
            v0[names.index(joint)] = qd_dot[k]
    for joint, value in scenario.initial_velocity.items():
        v0[names.index(joint)] = float(value)
    return q0, v0


def reference_terms(scenario: Scenario, partition) -> list:
    """Sum-of-sinusoid terms per actuated coordinate (partition order) from ``reference``.

    Parameters
    ----------
    scenario : Scenario
        Its ``reference`` (actuated joint -> ``[[amplitude, rad/s], ...]``).
    partition : Partition
        The robot's joints (unknown or unactuated joints raise :class:`PartitionError`).
    """
    for joint in scenario.reference:
        if joint not in partition.actuated_names:
            raise PartitionError(
                f"reference for '{joint}': references are for actuated joints "
                f"({', '.join(partition.actuated_names)})")
    return [scenario.reference.get(joint, []) for joint in partition.actuated_names]


def impact_of(scenario: Scenario, robot_key: str, plant=None, partition=None, upright=None) -> Optional[Impact]:
    """The scenario's disturbance as an :class:`Impact` at the robot's push point.

    The point is the description file's ``push`` (docs/robots.md#push), else the far end
    of the last unactuated link (:func:`~eic_drake.operating_point.default_push_point`).

    Parameters
    ----------
    scenario : Scenario
        Its ``disturbance`` (``None``: no impact), ``description`` and optional ``push``.
    robot_key : str
        Shipped robot name, robot file or ``package://`` URL.
    plant : MultibodyPlant, optional
        The finalized robot (built from ``robot_key`` if not given).
    partition : Partition, optional
        Its joints.
    upright : (N,) array_like, optional
        The upright (default zeros).
    """
    from .operating_point import resolve_push_point
    from .robot_description import robot_description
    from .robots import make_plant, partition_of

    if scenario.disturbance is None:
        return None
    push = getattr(scenario, "push", None) or robot_description(robot_key, getattr(scenario, "description", "")).push
    if plant is None:
        plant = make_plant(robot_key, weld=robot_weld(scenario))
    partition = partition or partition_of(plant)
    q_up = np.zeros(plant.num_positions()) if upright is None else upright
    body, point = resolve_push_point(plant, push, partition, q_up)
    d = scenario.disturbance
    return Impact(d.time, d.impulse, body, tuple(point), d.duration)
