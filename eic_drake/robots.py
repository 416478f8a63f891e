"""Robots described in URDF, loaded into Drake's ``MultibodyPlant``.

The shipped robots live in the top-level ``urdf/`` folder of the source tree and are
installed as package data (``eic_drake/urdf``). A robot is named either by a shipped
name (``furuta``, ``leg3``, ``leg3_b2``, ``triple_cart``) or by a path to a URDF file.

A robot is named by a shipped name, a file path, or a ``package://`` URL resolved through
Drake's ``PackageMap`` (``package://drake/examples/acrobot/Acrobot.urdf``). Facts about a
robot that the file does not hold (upright, push point, friction, input, gains) come from
its description file beside it (:mod:`eic_drake.robot_description`, docs/robots.md).

The actuated/unactuated partition is read from the plant's actuators (the joints
with a ``<transmission>``), never from a hard-coded list: see :class:`Partition`.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex

from .errors import PartitionError, RobotDescriptionError

#: Shipped robots: name -> (file, one-line description).
SHIPPED_ROBOTS = {
    "furuta": ("furuta.urdf", "Quanser rotary (Furuta) pendulum: arm theta1 actuated, pendulum theta2"),
    "leg3": ("leg3.urdf", "3-link rotary inverted pendulum, balanceable 'riser' geometry (docs/findings.md)"),
    "leg3_b2": ("leg3_b2.urdf", "3-link rotary inverted pendulum, literal Appendix-B2 geometry"),
    "triple_cart": ("triple_cart.urdf", "triple inverted pendulum on a cart: x actuated, theta1..3"),
}

_SUPPORTED_JOINTS = ("revolute", "prismatic")


def urdf_directory() -> Path:
    """Folder holding the shipped URDF files (installed package data or source tree)."""
    source = Path(__file__).resolve().parent.parent / "urdf"
    if (source / "furuta.urdf").is_file():
        return source  # a source checkout (or an editable install)
    try:
        path = Path(str(importlib.resources.files("eic_drake.urdf")))
        if (path / "furuta.urdf").is_file():
            return path  # installed package data
    except Exception:  # noqa: BLE001 - any resource-loader failure means "not installed"
        pass
    installed = Path(__file__).resolve().parent / "urdf"
    if (installed / "furuta.urdf").is_file():
        return installed
    raise RobotDescriptionError(
        "the shipped URDF files were not found (neither eic_drake/urdf nor ./urdf)")


def resolve_robot(name_or_path: str | os.PathLike) -> tuple[str, Path]:
    """Return ``(robot_name, urdf_path)`` for a shipped robot name, a file path or a package URL.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A shipped robot name (``eic-drake robots``), a path to a URDF/SDF file, or a
        ``package://PACKAGE/PATH`` URL (Drake's ``PackageMap``: ``drake`` and the packages
        of ``ROS_PACKAGE_PATH``).

    Raises
    ------
    RobotDescriptionError
        If the name is not shipped and no such file exists.
    """
    text = str(name_or_path)
    if text.startswith("package://"):
        from pydrake.multibody.parsing import PackageMap

        package_map = PackageMap()
        package_map.PopulateFromRosPackagePath()
        try:
            resolved = Path(package_map.ResolveUrl(text))
        except RuntimeError as exc:
            raise RobotDescriptionError(f"cannot resolve '{text}': {str(exc).strip().splitlines()[0]}") from None
        if not resolved.is_file():
            raise RobotDescriptionError(f"robot file not found: {text} -> {resolved}")
        return resolved.stem, resolved
    if text in SHIPPED_ROBOTS:
        return text, urdf_directory() / SHIPPED_ROBOTS[text][0]
    path = Path(text).expanduser()
    if path.suffix.lower() in (".urdf", ".xml", ".sdf") or os.sep in text or path.exists():
        if not path.is_file():
            raise RobotDescriptionError(f"robot file not found: {path}")
        return path.stem, path.resolve()
    raise RobotDescriptionError(
        f"unknown robot '{text}': use one of {', '.join(SHIPPED_ROBOTS)} or a URDF path")


def _check_xml(path: Path) -> None:
    try:
        ET.parse(path)
    except ET.ParseError as exc:
        raise RobotDescriptionError(f"{path.name} is not valid XML: {exc}") from None


def _check_packages(path: Path, package_map) -> None:
    # Without a SceneGraph the parser skips geometry, so an unknown package would pass
    # silently; name it here instead.
    for element in ET.parse(path).iter():
        for value in element.attrib.values():
            if value.startswith("package://"):
                package = value[len("package://"):].split("/", 1)[0]
                if not package_map.Contains(package):
                    raise RobotDescriptionError(
                        f"{path.name}: URI '{value}' refers to unknown package '{package}' "
                        f"(known: {', '.join(sorted(package_map.GetPackageNames()))})")


def add_robot(plant: MultibodyPlant, name_or_path: str | os.PathLike, weld: str = ""):
    """Parse a robot into ``plant`` (not finalized) and return its model instance.

    Parameters
    ----------
    plant : MultibodyPlant
        The plant to add the robot to.
    name_or_path : str or path
        Shipped robot name, URDF/SDF path or ``package://`` URL.
    weld : str
        Name of a link to weld to the world (the root of a floating-base model,
        ``--set weld=LINK``); empty: none.

    Returns
    -------
    ModelInstanceIndex
        The robot's model instance.

    Raises
    ------
    RobotDescriptionError
        Missing file, malformed XML, unknown ``package://`` URI, or any parser error.
    """
    _, path = resolve_robot(name_or_path)
    _check_xml(path)
    parser = Parser(plant)
    _check_packages(path, parser.package_map())
    try:
        instances = parser.AddModels(str(path))
    except RuntimeError as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
        raise RobotDescriptionError(f"cannot load {path.name}: {message}") from None
    if len(instances) != 1:
        raise RobotDescriptionError(f"{path.name} must hold exactly one model, found {len(instances)}")
    if weld:
        if not plant.HasBodyNamed(weld, instances[0]):
            bodies = [plant.get_body(i).name() for i in plant.GetBodyIndices(instances[0])]
            raise RobotDescriptionError(f"weld: {path.name} has no link '{weld}' (links: {', '.join(bodies)})")
        plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(weld, instances[0]).body_frame())
    return instances[0]


def make_plant(name_or_path: str | os.PathLike, time_step: float = 0.0, weld: str = "") -> MultibodyPlant:
    """A finalized, stand-alone ``MultibodyPlant`` holding one robot.

    The partition of the finalized plant is checked (see :func:`partition_of`), so an
    unusable robot fails here with a message naming the problem.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A shipped robot name or a URDF path.
    time_step : float
        Plant time step (s); 0 (default) is a continuous plant.
    weld : str
        Link welded to the world (see :func:`add_robot`).
    """
    plant = MultibodyPlant(time_step)
    add_robot(plant, name_or_path, weld)
    finalize_plant(plant, name_or_path)
    partition_of(plant, source=str(name_or_path))
    return plant


def finalize_plant(plant: MultibodyPlant, source) -> MultibodyPlant:
    """``plant.Finalize()`` with its errors (a closed kinematic loop, ...) as one-line errors.

    Parameters
    ----------
    plant : MultibodyPlant
        A plant holding the robot, not finalized.
    source : str or path
        Robot name or URDF path (named in the message).

    Raises
    ------
    RobotDescriptionError
        The robot's joints form a loop, or Drake refuses the model for another reason.
    """
    name = Path(str(source)).name
    try:
        plant.Finalize()
    except RuntimeError as exc:
        text = str(exc).strip()
        if "loops in the system graph" in text:
            raise RobotDescriptionError(
                f"{name}: the joints form a closed kinematic loop; MultibodyPlant needs a tree of "
                "joints (see https://drake.mit.edu/troubleshooting.html#mbp-loops-in-graph)") from None
        raise RobotDescriptionError(f"cannot use {name}: {text.splitlines()[0] if text else repr(exc)}") from None
    return plant


@dataclasses.dataclass(frozen=True)
class Partition:
    """The actuated/unactuated split of a robot's joints.

    Attributes
    ----------
    joint_names : tuple of str
        All single-dof joints, in the plant's generalized-position order.
    actuated : tuple of bool
        Whether each joint carries an actuator (a URDF transmission).
    actuated_names, unactuated_names : tuple of str
        Names in partition order ``q = [q_a; q_u]`` (plant order within each group).
    position_indices : ndarray of int
        Plant position index of each partition coordinate, ``q_partition = q_plant[position_indices]``.
    velocity_indices : ndarray of int
        Same for velocities.
    actuator_joint_order : tuple of str
        Joint name driven by each entry of the plant's actuation input, in actuator order.
    n, m : int
        Number of actuated and unactuated coordinates.
    """

    joint_names: tuple
    actuated: tuple
    actuated_names: tuple
    unactuated_names: tuple
    position_indices: np.ndarray
    velocity_indices: np.ndarray
    actuator_joint_order: tuple

    @property
    def n(self) -> int:
        return len(self.actuated_names)

    @property
    def m(self) -> int:
        return len(self.unactuated_names)

    @property
    def names(self) -> tuple:
        """Coordinate names in partition order."""
        return self.actuated_names + self.unactuated_names

    @property
    def family(self) -> str:
        """Controller family that applies: EIC (n = m), PEIC/NEIC (n > m), CEIC (n < m)."""
        if self.n == self.m:
            return "EIC"
        return "PEIC/NEIC" if self.n > self.m else "CEIC"

    def permutation(self) -> np.ndarray:
        """Matrix ``P`` with ``q_partition = P q_plant``."""
        size = len(self.joint_names)
        P = np.zeros((size, size))
        P[np.arange(size), self.position_indices] = 1.0
        return P

    def actuation_matrix(self) -> np.ndarray:
        """Plant input matrix ``B`` (plant order) mapping the actuation input to generalized forces."""
        size = len(self.joint_names)
        B = np.zeros((size, len(self.actuator_joint_order)))
        for k, name in enumerate(self.actuator_joint_order):
            B[self.joint_names.index(name), k] = 1.0
        return B

    def index(self, name: str) -> int:
        """Plant position index of a joint, with a clear error for unknown names.

        Parameters
        ----------
        name : str
            Joint name.
        """
        if name not in self.joint_names:
            raise PartitionError(
                f"unknown joint '{name}': this robot has {', '.join(self.joint_names)}")
        return self.joint_names.index(name)


def partition_of(plant: MultibodyPlant, source: str = "robot") -> Partition:
    """Read the partition of a finalized plant from its joints and actuators.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant; a joint is actuated when an actuator (URDF transmission) drives it.
    source : str
        Name used in error messages (robot name or path).

    Returns
    -------
    Partition

    Raises
    ------
    RobotDescriptionError
        A floating base, a multi-dof or unsupported joint type.
    PartitionError
        No actuated joint, or every joint actuated (no balance problem).
    """
    floating = [plant.get_body(i).name() for i in plant.GetFloatingBaseBodies()] \
        if hasattr(plant, "GetFloatingBaseBodies") else []
    if floating:
        raise RobotDescriptionError(
            f"{source}: link '{floating[0]}' is a floating base (no joint to the world); weld it "
            f"to the world with --set weld={floating[0]} (only fixed-base robots with "
            "revolute/prismatic joints are supported)")
    if plant.num_positions() != plant.num_velocities():
        raise RobotDescriptionError(
            f"{source}: has a floating base or quaternion joint; only fixed-base robots "
            "with revolute/prismatic joints are supported (weld a floating root with --set weld=LINK)")
    joints = []
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_positions() == 0:
            continue
        if joint.num_positions() != 1 or joint.type_name() not in _SUPPORTED_JOINTS:
            raise RobotDescriptionError(
                f"{source}: joint '{joint.name()}' of type '{joint.type_name()}' is not "
                f"supported (use {' or '.join(_SUPPORTED_JOINTS)} joints with one degree of freedom)")
        joints.append(joint)
    for body_index in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(body_index))
        floating = body.is_floating_base_body() if hasattr(body, 'is_floating_base_body') else body.is_floating()
        if floating:
            raise RobotDescriptionError(
                f"{source}: body '{body.name()}' is floating (not attached to the world by joints); "
                f"weld it with --set weld={body.name()}")
    joints.sort(key=lambda j: j.position_start())
    names = tuple(j.name() for j in joints)
    actuator_joints = tuple(
        plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices())
    if not actuator_joints:
        raise PartitionError(
            f"{source}: no actuated joint (add a <transmission> to the joints that have motors)")
    if set(actuator_joints) == set(names):
        raise PartitionError(
            f"{source}: every joint is actuated, so there is no balance problem; the EIC "
            "family needs at least one unactuated joint")
    actuated = tuple(name in actuator_joints for name in names)
    a_names = tuple(nm for nm, a in zip(names, actuated) if a)
    u_names = tuple(nm for nm, a in zip(names, actuated) if not a)
    pos = np.array([joints[names.index(nm)].position_start() for nm in a_names + u_names])
    vel = np.array([joints[names.index(nm)].velocity_start() for nm in a_names + u_names])
    return Partition(names, actuated, a_names, u_names, pos, vel, actuator_joints)


def joint_damping(plant: MultibodyPlant) -> np.ndarray:
    """URDF joint damping per generalized velocity (plant order).

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant.

    Returns
    -------
    (N,) ndarray
        Viscous coefficients (N m s/rad or N s/m).
    """
    b = np.zeros(plant.num_velocities())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 1:
            b[joint.velocity_start()] = float(np.ravel(joint.default_damping_vector())[0])
    return b
