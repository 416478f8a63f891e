"""The robot's balanced operating point, its time constant and its default push point.

Found from the ``MultibodyPlant`` itself, so that a robot whose upright is not ``q = 0``
(Drake's acrobot and cart-pole stand up at ``π``) is measured from the right place
(docs/robots.md#upright):

- :func:`find_upright`: the unactuated joints at the maximum of the potential energy
  ``V(q_a, q_u)`` over ``q_u`` with the actuated joints at the reference's start (a grid
  over each revolute joint's circle, refined by Newton steps on ``∂V/∂q_u = −τ_g,u = 0``);
- :func:`unstable_rate`: ``λ = sqrt(max eig(M_uu⁻¹ ∂τ_g,u/∂q_u))`` at the upright with the
  actuated joints locked, the rate (1/s) at which the robot falls; the robot's own time
  scale for ``gains: auto`` (docs/robots.md#auto-gains);
- :func:`default_push_point`: the far end of the outermost link moved by the last
  unactuated joint (centre of mass plus the half length of the uniform rod with the same
  inertia about the joint axis).
"""

import itertools
from typing import Optional

import numpy as np
from pydrake.multibody.tree import JointIndex

from .errors import ConfigurationError

_GRID = 24


def _potential(plant, context, q):
    plant.SetPositions(context, q)
    return plant.CalcPotentialEnergy(context)


def _gravity(plant, context, q):
    plant.SetPositions(context, q)
    return plant.CalcGravityGeneralizedForces(context)


def gravity_stiffness(plant, q, eps: float = 1e-6) -> np.ndarray:
    """``K = ∂τ_g/∂q`` (plant order) by central differences.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    q : (N,) array_like
        Configuration.
    eps : float
        Difference step.
    """
    context = plant.CreateDefaultContext()
    q = np.asarray(q, float)
    N = q.size
    K = np.zeros((N, N))
    for j in range(N):
        dq = np.zeros(N)
        dq[j] = eps
        K[:, j] = (_gravity(plant, context, q + dq) - _gravity(plant, context, q - dq)) / (2 * eps)
    return K


def _revolute(plant, name):
    return plant.GetJointByName(name).type_name() == "revolute"


def find_upright(plant, partition, start=None, given: Optional[dict] = None) -> np.ndarray:
    """The balanced configuration (plant order): ``q_u`` maximising the potential at ``q_a = start``.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    partition : Partition
        Its joints.
    start : (N,) array_like, optional
        Configuration whose actuated entries are kept (default zeros).
    given : dict, optional
        Joint -> value fixed by the user (``--set upright={JOINT: VALUE}``) or the
        description file; other unactuated joints are searched.

    Returns
    -------
    (N,) ndarray
        The upright; revolute angles in ``(−π, π]``.
    """
    names = list(partition.joint_names)
    q = np.zeros(len(names)) if start is None else np.array(start, float)
    given = dict(given or {})
    for joint, value in given.items():
        if joint not in names:
            raise ConfigurationError(f"upright: unknown joint '{joint}' (joints: {', '.join(names)})")
        q[names.index(joint)] = float(value)
    free = [names.index(j) for j in partition.unactuated_names if j not in given and _revolute(plant, j)]
    if not free:
        return q
    context = plant.CreateDefaultContext()
    grid = np.linspace(-np.pi, np.pi, _GRID, endpoint=False)
    if len(free) <= 3:
        candidates = itertools.product(grid, repeat=len(free))
    else:  # coordinate-wise grid for long chains
        candidates = [tuple(np.where(np.arange(len(free)) == k, g, 0.0)) for k in range(len(free)) for g in grid]
    best, best_v, values = None, -np.inf, []
    for cand in candidates:
        trial = q.copy()
        trial[free] = cand
        v = _potential(plant, context, trial)
        values.append(v)
        if v > best_v:
            best, best_v = trial, v
    if max(values) - min(values) < 1e-9:  # gravity does not act on these joints
        return q
    x = best
    for _ in range(30):  # Newton on the gradient of V over the free joints
        g = _gravity(plant, context, x)[free]
        if np.abs(g).max() < 1e-12:
            break
        K = gravity_stiffness(plant, x)[np.ix_(free, free)]
        try:
            step = np.linalg.solve(K, g)
        except np.linalg.LinAlgError:
            break
        x = x.copy()
        x[free] -= step
    x[free] = np.angle(np.exp(1j * x[free]))
    for k in free:  # π and −π are the same angle: report +π
        if abs(abs(x[k]) - np.pi) < 1e-9:
            x[k] = np.pi
        elif abs(x[k]) < 1e-12:
            x[k] = 0.0
    return x


def unstable_rate(plant, partition, q_up) -> float:
    """``λ`` (1/s): the fastest rate at which the robot falls from ``q_up`` with actuated joints locked.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    partition : Partition
        Its joints.
    q_up : (N,) array_like
        The upright (plant order).

    Returns
    -------
    float
        ``sqrt(max eig(M_uu⁻¹ K_uu))`` with ``K = ∂τ_g/∂q``; 0 if the upright is not unstable.
    """
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.asarray(q_up, float))
    M = plant.CalcMassMatrix(context)
    K = gravity_stiffness(plant, q_up)
    u = [partition.joint_names.index(j) for j in partition.unactuated_names]
    eig = np.linalg.eigvals(np.linalg.solve(M[np.ix_(u, u)], K[np.ix_(u, u)])).real
    return float(np.sqrt(max(eig.max(), 0.0)))


def is_hanging(plant, partition, q) -> bool:
    """True when ``q`` is an equilibrium at which the unactuated joints hang (a potential minimum).

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    partition : Partition
        Its joints.
    q : (N,) array_like
        Configuration (plant order).
    """
    q = np.asarray(q, float)
    u = [partition.joint_names.index(j) for j in partition.unactuated_names]
    tau = _gravity(plant, plant.CreateDefaultContext(), q)
    if np.abs(tau[u]).max() > 1e-9:
        return False
    K = gravity_stiffness(plant, q)[np.ix_(u, u)]
    # V has Hessian −K: a minimum of V (hanging) when −K is positive definite.
    return bool(np.all(np.linalg.eigvalsh(-(K + K.T) / 2) > 1e-9))


def _outermost_body(plant, joint):
    moved = plant.GetBodiesKinematicallyAffectedBy([joint.index()])

    def depth(body_index):
        d, body = 0, plant.get_body(body_index)
        while body.index() != plant.world_body().index():
            joints = [plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())]
            parent = next((j.parent_body() for j in joints if j.child_body().index() == body.index()), None)
            if parent is None:
                break
            body, d = parent, d + 1
        return d

    return plant.get_body(max(moved, key=lambda b: (depth(b), int(b))))


def default_push_point(plant, partition, q_up) -> tuple:
    """``(body name, point in body frame)``: the far end of the outermost link of the last unactuated joint.

    The far end is the centre of mass moved away from the link's inboard joint by
    ``sqrt(3 I_a / m)``, the half length of a uniform rod with the link's inertia ``I_a``
    about the joint axis (a point mass: its centre of mass).

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    partition : Partition
        Its joints.
    q_up : (N,) array_like
        The upright (for the joint axis in the link's frame).
    """
    joint = plant.GetJointByName(partition.unactuated_names[-1])
    body = _outermost_body(plant, joint)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.asarray(q_up, float))
    inertia = body.default_spatial_inertia()
    mass = inertia.get_mass()
    com = np.asarray(inertia.get_com(), float)
    inboard = next((plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())
                    if plant.get_joint(JointIndex(i)).child_body().index() == body.index()), None)
    p_joint = np.zeros(3) if inboard is None else \
        np.asarray(inboard.frame_on_child().GetFixedPoseInBodyFrame().translation(), float)
    d = com - p_joint
    if np.linalg.norm(d) < 1e-9 or mass <= 0 or joint.type_name() != "revolute":
        return body.name(), tuple(float(x) for x in com)
    axis_w = plant.CalcRelativeTransform(context, plant.world_frame(), joint.frame_on_parent()).rotation() \
        @ np.asarray(joint.revolute_axis(), float)
    axis_b = plant.CalcRelativeTransform(context, body.body_frame(), plant.world_frame()).rotation() @ axis_w
    I_c = inertia.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
    half = np.sqrt(max(3.0 * float(axis_b @ I_c @ axis_b) / mass, 0.0))
    point = com + d / np.linalg.norm(d) * half
    return body.name(), tuple(float(x) for x in point)


def resolve_push_point(plant, push, partition, q_up) -> tuple:
    """``(body name, point in body frame)`` of a description's push (``None``: the default).

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.
    push : PushPoint or None
        ``body`` + ``point``, or ``frame`` (+ ``point`` as an offset in that frame).
    partition : Partition
        Its joints.
    q_up : (N,) array_like
        The upright.
    """
    if push is None:
        return default_push_point(plant, partition, q_up)
    point = np.asarray(push.point if push.point else [0.0, 0.0, 0.0], float)
    if point.shape != (3,):
        raise ConfigurationError(f"push point needs 3 coordinates, got {point.tolist()}")
    if push.frame:
        if not plant.HasFrameNamed(push.frame):
            raise ConfigurationError(f"push frame '{push.frame}' is not a frame of the robot")
        frame = plant.GetFrameByName(push.frame)
        X = frame.GetFixedPoseInBodyFrame()
        return frame.body().name(), tuple(float(x) for x in X.translation() + X.rotation() @ point)
    if not push.body or not plant.HasBodyNamed(push.body):
        from pydrake.multibody.tree import BodyIndex

        bodies = [plant.get_body(BodyIndex(i)).name() for i in range(1, plant.num_bodies())]
        raise ConfigurationError(f"push body '{push.body}' is not a link of the robot (links: {', '.join(bodies)})")
    return push.body, tuple(float(x) for x in point)


def upright_of(scenario, plant, partition, reference=None) -> np.ndarray:
    """The scenario's upright (plant order): given joints, else found from the model.

    Joints come from the scenario's ``upright`` key (if it has one), then the robot's
    description file; the others are found by
    :func:`~eic_drake.operating_point.find_upright` with the actuated joints at the
    reference's start (docs/robots.md#upright).

    Parameters
    ----------
    scenario : Scenario
        Its ``robot``, ``description`` and optional ``upright``.
    plant : MultibodyPlant
        The finalized robot.
    partition : Partition
        Its joints.
    reference : SumOfSinusoids, optional
        The reference (its value at t = 0 places the actuated joints).
    """
    from .robot_description import robot_description

    given = dict(robot_description(scenario.robot, getattr(scenario, "description", "")).upright)
    given.update(getattr(scenario, "upright", None) or {})
    start = np.zeros(plant.num_positions())
    if reference is not None:
        qd, _, _ = reference.evaluate(0.0)
        for k, joint in enumerate(partition.actuated_names):
            if joint not in given:
                start[partition.joint_names.index(joint)] = qd[k]
    return find_upright(plant, partition, start, given)
