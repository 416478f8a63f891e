"""Robot description files: the facts about a robot that its URDF does not hold.

A robot file ``NAME.urdf`` (or ``.sdf``) may have a description file ``NAME.yaml`` in the
same folder (or one named by the scenario key ``description``), read with Drake's
``yaml_load_typed`` into :class:`RobotDescription`: the upright configuration, where a
push acts, the reality gap's friction magnitudes, the absolute-angle chains of
``coordinates: absolute``, the input (a DC motor or direct joint effort, its limit),
default gains and the names of the nominal models written for it. A robot is never
recognised by its file's stem: a user's ``furuta.urdf`` elsewhere without a description
file gets the generic defaults (:func:`generic_description`), see docs/robots.md#schema.
"""


import copy
import dataclasses
import functools
from pathlib import Path
from typing import Optional

from .errors import RobotDescriptionError


@dataclasses.dataclass
class PushPoint:
    """Where the push acts: a point of a link, or a frame of the model.

    Attributes
    ----------
    body : str or None
        Link name (``frame`` unset), or unset with ``frame`` set.
    point : list of float
        Point in the link's frame (m), or offset from ``frame``'s origin in that frame.
    frame : str or None
        A frame of the model (e.g. Drake's acrobot ``hand``); unset: use ``body``.
    """

    body: Optional[str] = None
    point: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    frame: Optional[str] = None


@dataclasses.dataclass
class FrictionPreset:
    """Friction magnitudes of the ``hardware`` gap preset (``mild`` uses a quarter).

    Attributes
    ----------
    coulomb_actuated, coulomb_unactuated : float
        Coulomb friction ``F_c`` (N m, or N on prismatic joints).
    viscous_actuated, viscous_unactuated : float
        Viscous friction ``b`` on top of the URDF damping (N m s/rad or N s/m).
    """

    coulomb_actuated: float = 0.02
    coulomb_unactuated: float = 0.001
    viscous_actuated: float = 0.005
    viscous_unactuated: float = 0.0005

    def values(self) -> tuple:
        """``(coulomb_actuated, coulomb_unactuated, viscous_actuated, viscous_unactuated)``."""
        return (self.coulomb_actuated, self.coulomb_unactuated, self.viscous_actuated, self.viscous_unactuated)


@dataclasses.dataclass
class InputSpec:
    """The robot's input.

    Attributes
    ----------
    kind : str
        ``effort``: the controller commands joint effort directly (N m on revolute, N on
        prismatic joints); ``motor``: the Quanser SRV02 DC motor's voltage (V) drives it.
    limit : float or None
        Saturation of the controller output (V or N m / N); ``None``: the URDF's actuator
        effort limit when finite, else :data:`GENERIC_INPUT_LIMIT`.
    """

    kind: str = "effort"
    limit: Optional[float] = None


@dataclasses.dataclass
class DefaultGains:
    """Default EIC gains of a robot (see docs/controllers.md).

    Attributes
    ----------
    kp1, kd1, kp2, kd2 : float
        Tracking and balance gains.
    """

    kp1: float = 10.0
    kd1: float = 3.0
    kp2: float = 1000.0
    kd2: float = 100.0


@dataclasses.dataclass
class RobotDescription:
    """Everything about a robot that its URDF does not say (schema: docs/robots.md#schema).

    Attributes
    ----------
    summary : str
        One line for ``eic-drake robots`` and ``describe``.
    upright : dict
        Joint -> value of the balanced configuration; joints left out (or an empty map)
        are found from the model (:func:`eic_drake.upright.find_upright`).
    push : PushPoint or None
        Where the push acts; ``None``: the far end of the last unactuated link.
    friction : FrictionPreset or None
        Friction of the gap presets; ``None``: :data:`GENERIC_FRICTION`.
    absolute_chains : dict
        Joint -> parent joint, made absolute by ``coordinates: absolute``.
    input : InputSpec
        Motor or direct effort, limit.
    gains : DefaultGains or None
        Default gains; ``None``: designed by ``gains: auto`` (generic experiments).
    nominal_models : list of str
        Nominal models (:mod:`eic_drake.nominal`) written for this robot.
    weld : str
        Link welded to the world when the file has a floating base (empty: none).
    coordinates : str
        Controller coordinates of the generic experiments' ``coordinates: auto``
        (``joint`` or ``absolute``; empty: ``joint``).
    bem_velocity : str
        BEM velocities of ``bem_velocity: auto`` (``measured`` or ``reference``; empty: ``measured``).
    source : str
        Where this description came from (set by the loader, not read from the file).
    """

    summary: str = ""
    upright: dict[str, float] = dataclasses.field(default_factory=dict)
    push: Optional[PushPoint] = None
    friction: Optional[FrictionPreset] = None
    absolute_chains: dict[str, str] = dataclasses.field(default_factory=dict)
    input: InputSpec = dataclasses.field(default_factory=InputSpec)
    gains: Optional[DefaultGains] = None
    nominal_models: list[str] = dataclasses.field(default_factory=list)
    weld: str = ""
    coordinates: str = ""
    bem_velocity: str = ""
    source: str = ""

    @property
    def is_generic(self) -> bool:
        """True when no description file was found (generic defaults)."""
        return self.source == GENERIC_SOURCE

    def friction_values(self) -> tuple:
        """Friction magnitudes (the file's, else :data:`GENERIC_FRICTION`)."""
        return (self.friction or FrictionPreset()).values()


#: Friction of a robot without a description (``hardware`` preset; ``mild`` is a quarter).
GENERIC_FRICTION = FrictionPreset().values()
#: Input saturation of a robot without a description or URDF effort limit (N m or N).
GENERIC_INPUT_LIMIT = 100.0
#: ``source`` of :func:`generic_description`.
GENERIC_SOURCE = "generic defaults (no description file)"


def generic_description() -> RobotDescription:
    """The documented defaults for a robot without a description file (docs/robots.md#generic-defaults)."""
    return RobotDescription(source=GENERIC_SOURCE)


def description_path(robot: str, description: str = "") -> Optional[Path]:
    """The description file of a robot: ``description`` if given, else ``STEM.yaml`` beside it.

    Parameters
    ----------
    robot : str
        Shipped name, robot file path or ``package://`` URL.
    description : str
        Explicit description file (scenario key ``description``); empty: look beside the file.

    Returns
    -------
    pathlib.Path or None
        ``None`` when the robot file has no description beside it.
    """
    if description:
        path = Path(description).expanduser()
        if not path.is_file():
            raise RobotDescriptionError(f"description file not found: {path}")
        return path.resolve()
    from .robots import resolve_robot

    _, robot_path = resolve_robot(robot)
    candidate = robot_path.with_suffix(".yaml")
    return candidate if candidate.is_file() else None


@functools.lru_cache(maxsize=64)
def _load(path: str, mtime: float) -> RobotDescription:
    from pydrake.common.yaml import yaml_load_typed

    try:
        loaded = yaml_load_typed(schema=RobotDescription, filename=path, defaults=RobotDescription())
    except (RuntimeError, ValueError, TypeError) as exc:
        raise RobotDescriptionError(f"description file {path}: {str(exc).strip().splitlines()[0]}") from None
    loaded.source = path
    if loaded.input.kind not in ("effort", "motor"):
        raise RobotDescriptionError(f"description file {path}: input.kind must be 'effort' or 'motor', "
                                    f"got '{loaded.input.kind}'")
    for key, allowed in (("coordinates", ("", "joint", "absolute")), ("bem_velocity", ("", "measured", "reference"))):
        if getattr(loaded, key) not in allowed:
            raise RobotDescriptionError(f"description file {path}: {key} must be one of "
                                        f"{', '.join(a for a in allowed if a)}, got '{getattr(loaded, key)}'")
    if loaded.input.limit is not None and not loaded.input.limit > 0:
        raise RobotDescriptionError(f"description file {path}: input.limit must be > 0")
    return loaded


def load_description(path) -> RobotDescription:
    """Read one description file (``yaml_load_typed``; unknown keys are errors).

    Parameters
    ----------
    path : str or pathlib.Path
        The YAML file.
    """
    path = Path(path).resolve()
    return copy.deepcopy(_load(str(path), path.stat().st_mtime))


def robot_description(robot: str, description: str = "") -> RobotDescription:
    """The description of a robot: its own file's, else :func:`generic_description`.

    Parameters
    ----------
    robot : str
        Shipped name, robot file path or ``package://`` URL.
    description : str
        Explicit description file (scenario key ``description``).
    """
    path = description_path(robot, description)
    return load_description(path) if path is not None else generic_description()


def absolute_chains(robot: str, description: str = "") -> dict:
    """Joint -> parent joint of the robot's absolute coordinates (empty if none are described).

    Parameters
    ----------
    robot : str
        Shipped name, robot file path or ``package://`` URL.
    description : str
        Explicit description file.
    """
    return dict(robot_description(robot, description).absolute_chains)


def nominal_models_of(robot: str, description: str = "") -> list:
    """Names of the nominal models written for a robot (its description's ``nominal_models``).

    Parameters
    ----------
    robot : str
        Shipped name, robot file path or ``package://`` URL.
    description : str
        Explicit description file.
    """
    return list(robot_description(robot, description).nominal_models)


def robot_weld(scenario) -> str:
    """The link welded to the world: the scenario's ``weld`` key, else the description's.

    Parameters
    ----------
    scenario : Scenario
        Its ``robot``, ``description`` and optional ``weld``.
    """
    return getattr(scenario, "weld", "") or robot_description(
        scenario.robot, getattr(scenario, "description", "")).weld
