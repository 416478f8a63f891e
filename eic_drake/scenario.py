"""Scenarios: an experiment's settings as a dataclass, read and written as YAML.

Every experiment has a default scenario (a dataclass instance); ``--set KEY=VALUE``
overrides any key with a YAML value, nested keys with dots (``gains.kp1=20``). Each
override is checked against the key's type and range (:mod:`eic_drake.schema`) before it is
merged; the merged document is checked by Drake's ``yaml_load_typed`` against the
dataclass, then by :meth:`Scenario.validate` (every key again, then relations between keys).

Keys every experiment has (the public contract): ``robot``, ``duration``, ``seed``,
``gap``, ``reference``, ``gains`` (``kp1``, ``kd1``, ``kp2``, ``kd2``), ``initial_state``,
``disturbance`` (``time``, ``impulse``; null for none). NEIC adds ``alpha``, PEIC ``q_au``.
"""


import copy
import dataclasses
import re
from typing import Optional

import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from .errors import ConfigurationError
from .gap import RealityGap, gap_preset
from .schema import check_overrides, check_scenario


@dataclasses.dataclass
class Gains:
    """Constant parts of the gains (docs/controllers.md): tracking ``kp1, kd1``, balance ``kp2, kd2``.

    Attributes
    ----------
    kp1, kd1 : float
        External (tracking) gains of ``v_ext = q̈_a^d − k_p1 e_a − k_d1 ė_a`` (1/s², 1/s).
    kp2, kd2 : float
        Balance gains of ``v_u^int = q̈_u^e − k_p2 e_u − k_d2 ė_u`` (1/s², 1/s).
    """

    kp1: float = 10.0
    kd1: float = 3.0
    kp2: float = 1000.0
    kd2: float = 100.0


@dataclasses.dataclass
class Disturbance:
    """A horizontal push at the tip of the last link: ``impulse`` N s over ``duration`` s.

    Attributes
    ----------
    time : float
        Start of the push (s).
    impulse : float
        Impulse (N s); 0.05 is the papers' 1 N for 50 ms.
    duration : float
        Length of the push (s).
    """

    time: float = 17.0
    impulse: float = 0.05
    duration: float = 0.05


@dataclasses.dataclass
class Scenario:
    """Settings shared by every experiment (see the module docstring for the contract).

    Attributes
    ----------
    robot : str
        Shipped robot name (``eic-drake robots``) or URDF path: the simulated robot.
    duration : float
        Simulated seconds.
    seed : int
        Seed of the reality gap's draws and the sensor noise.
    gap : str
        Reality-gap preset (``none``, ``mild``, ``hardware``; :func:`~eic_drake.gap.gap_preset`).
    gains : Gains
        Constant controller gains.
    start_at_reference_velocity : bool
        Actuated joints not in ``initial_velocity`` start at the reference velocity.
    disturbance : Disturbance or None
        The tip push (``None``: no push).

    The other fields are documented where they are declared (``#:`` comments).
    """

    robot: str = "furuta"
    #: Robot description file (docs/robots.md#schema); empty: ``STEM.yaml`` beside the robot file.
    description: Optional[str] = None
    duration: float = 30.0
    seed: int = 0
    gap: str = "mild"
    #: Overrides of single reality-gap options on top of the preset (``RealityGap`` fields).
    gap_options: dict[str, float] = dataclasses.field(default_factory=dict)
    #: Actuated joint -> list of ``[amplitude, frequency_rad_per_s]`` terms.
    reference: dict[str, list[list[float]]] = dataclasses.field(default_factory=dict)
    gains: Gains = dataclasses.field(default_factory=Gains)
    #: Joint -> initial angle (rad) or position (m), plant joint coordinates.
    initial_state: dict[str, float] = dataclasses.field(default_factory=dict)
    #: Joint -> initial velocity; actuated joints not listed start at the reference velocity
    #: when ``start_at_reference_velocity``.
    initial_velocity: dict[str, float] = dataclasses.field(default_factory=dict)
    start_at_reference_velocity: bool = True
    disturbance: Optional[Disturbance] = None
    #: Control rate (Hz) of sensor, estimator, controller and logs.
    rate: float = 400.0
    #: State-estimator bandwidth (rad/s).
    estimator_bandwidth: float = 150.0
    #: Saturation of the controller output (V for the Furuta motor, else N m or N).
    input_limit: float = 10.0
    #: Start (s) of the window over which steady errors are averaged.
    steady_window: float = 5.0
    #: Balance is lost when an unactuated coordinate exceeds this (rad).
    unactuated_bound: float = 1.2
    #: Stop when an actuated coordinate exceeds this (null: no bound).
    actuated_bound: Optional[float] = None
    #: Drake's integrator settings (``ApplySimulatorConfig``); steps never exceed the
    #: control period (docs/simulation.md#simulator-config).
    simulator_config: SimulatorConfig = dataclasses.field(default_factory=SimulatorConfig)
    #: Wall-clock seconds after which a run stops with status ``wall_limit`` (log kept).
    wall_limit: float = 600.0
    #: A run is ``unbalanced`` when an actuated error exceeds this (null: 5 × the reference's
    #: peak, at least 2π rad or 2 m; docs/robots.md#status).
    tracking_bound: Optional[float] = None

    def reality_gap(self) -> RealityGap:
        """The preset named by ``gap`` with ``gap_options`` applied.

        Returns
        -------
        RealityGap
            Validated; an unknown option raises :class:`ConfigurationError`.
        """
        gap = gap_preset(self.gap, self.robot, self.description)
        fields = {f.name for f in dataclasses.fields(RealityGap)}
        for key, value in self.gap_options.items():
            if key not in fields:
                raise ConfigurationError(f"unknown reality-gap option '{key}': use one of {', '.join(sorted(fields))}")
            setattr(gap, key, type(getattr(gap, key))(value))
        return gap.validate()

    def validate(self):
        """Check every key against the schema (docs/errors.md#validation), then the relations
        between keys; raise :class:`ConfigurationError`."""
        check_scenario(self)  # types, finiteness and ranges of every key (eic_drake.schema)
        for joint, terms in self.reference.items():
            for term in terms:
                if len(term) not in (2, 3):
                    raise ConfigurationError(
                        f"reference term {term} of '{joint}' must be [amplitude, frequency_rad_per_s]")
        schemes = GetIntegrationSchemes()
        if self.simulator_config.integration_scheme not in schemes:
            raise ConfigurationError(f"simulator_config.integration_scheme '{self.simulator_config.integration_scheme}' "
                                     f"is not one of {', '.join(schemes)}")
        self.reality_gap()
        return self


def robot_name(robot: str) -> str:
    """Shipped name of a robot key (the stem of a URDF path).

    Parameters
    ----------
    robot : str
        Shipped robot name or URDF path.
    """
    from pathlib import Path

    return Path(str(robot)).stem if ("/" in str(robot) or str(robot).endswith(".urdf")) else str(robot)


def to_dict(scenario) -> dict:
    """The scenario as plain data (for YAML, JSON and ``metrics.json``).

    Parameters
    ----------
    scenario : Scenario
        Any scenario dataclass.
    """
    return _plain(dataclasses.asdict(scenario))


def _plain(value):
    """Drake's serialisable structs (``SimulatorConfig``) as dicts of their ``__fields__``."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    fields = getattr(type(value), "__fields__", None)
    if fields is not None and not dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in fields}
    return value


def to_yaml(scenario) -> str:
    """The whole scenario as YAML (keys in declaration order).

    Parameters
    ----------
    scenario : Scenario
        Any scenario dataclass.
    """
    return yaml.safe_dump(to_dict(scenario), sort_keys=False, default_flow_style=None)


def parse_overrides(pairs) -> dict:
    """``["a.b=1", "c=[1, 2]"]`` → nested dict with YAML-parsed values.

    Parameters
    ----------
    pairs : iterable of str, optional
        ``KEY=VALUE`` strings (``--set``); nested keys with dots.
    """
    tree: dict = {}
    for pair in pairs or ():
        if "=" not in pair:
            raise ConfigurationError(f"--set needs KEY=VALUE, got '{pair}'")
        key, text = pair.split("=", 1)
        key = key.strip()
        if not key or any(not part for part in key.split(".")):
            raise ConfigurationError(f"--set has an empty key in '{pair}'")
        try:
            value = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError as exc:
            raise ConfigurationError(f"--set {key}: value '{text}' is not valid YAML ({exc.problem})") from None
        value = _yaml11_exponents(value)
        node = tree
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigurationError(f"--set {key}: '{part}' is set both as a value and a mapping")
        node[parts[-1]] = value
    return tree


_EXPONENT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def _yaml11_exponents(value):
    """``1e9`` is a string in YAML 1.1 (PyYAML); as a ``--set`` value it means the number."""
    if isinstance(value, str) and _EXPONENT.match(value.strip()):
        return float(value)
    if isinstance(value, list):
        return [_yaml11_exponents(v) for v in value]
    if isinstance(value, dict):
        return {k: _yaml11_exponents(v) for k, v in value.items()}
    return value


def _check_keys(tree: dict, schema, path: str = ""):
    """Unknown keys get a message listing the known ones (before Drake's own check)."""
    fields = {f.name: f for f in dataclasses.fields(schema)}
    for key, value in tree.items():
        if key not in fields:
            raise ConfigurationError(
                f"unknown scenario key '{path}{key}' (known: {', '.join(fields)})")
        sub_type = _dataclass_type(schema, key)
        if not isinstance(value, dict) and _wants_mapping(schema, key) and not (
                value is None and _optional(schema, key)):
            raise ConfigurationError(
                f"scenario key '{path}{key}' needs a mapping (set its entries as "
                f"{path}{key}.NAME=VALUE or give {{...}}), got {value!r}")
        if _wants_list(schema, key) and not isinstance(value, list):
            raise ConfigurationError(
                f"scenario key '{path}{key}' needs a list such as [a, b], got {value!r}")
        if isinstance(value, dict) and sub_type is not None:
            _check_keys(value, sub_type, f"{path}{key}.")


def _optional(schema, key) -> bool:
    import typing

    hint = typing.get_type_hints(schema).get(key)
    return typing.get_origin(hint) is typing.Union and type(None) in typing.get_args(hint)


def _wants_mapping(schema, key) -> bool:
    import typing

    hint = typing.get_type_hints(schema).get(key)
    return any(dataclasses.is_dataclass(c) or typing.get_origin(c) is dict or c is dict
               for c in (hint, *typing.get_args(hint)))


def _wants_list(schema, key) -> bool:
    import typing

    hint = typing.get_type_hints(schema).get(key)
    return typing.get_origin(hint) is list or hint is list


def _dataclass_type(schema, key):
    import typing

    hints = typing.get_type_hints(schema)
    hint = hints.get(key)
    for candidate in (hint, *typing.get_args(hint)):
        if dataclasses.is_dataclass(candidate):
            return candidate
    return None


def apply_overrides(scenario, overrides: dict):
    """A new scenario with ``overrides`` (nested dict) replacing values at their keys.

    Parameters
    ----------
    scenario : Scenario
        The base scenario (not modified).
    overrides : dict
        Nested overrides; a mapping given replaces the default mapping at its key.

    Returns
    -------
    Scenario
        Type-checked by Drake's ``yaml_load_typed`` and by :meth:`Scenario.validate`.
    """
    if not overrides:
        return copy.deepcopy(scenario).validate()
    schema = type(scenario)
    overrides = _auto_gains(overrides, schema)
    _check_keys(overrides, schema)
    check_overrides(overrides, schema)
    # Replace semantics at the given key: mappings given by the user replace the default.
    data = yaml.safe_dump(overrides, default_flow_style=None)
    defaults = copy.deepcopy(scenario)
    _clear_replaced_maps(defaults, overrides)
    try:
        merged = yaml_load_typed(schema=schema, data=data, defaults=defaults, retain_map_defaults=False)
    except (RuntimeError, ValueError, TypeError) as exc:
        raise ConfigurationError(f"bad scenario value: {str(exc).splitlines()[0]}") from None
    return merged.validate()


def _auto_gains(overrides: dict, schema) -> dict:
    """``gains: auto`` -> ``gains_auto: true``; given gains -> ``gains_auto: false`` (docs/robots.md#auto-gains)."""
    if "gains_auto" not in {f.name for f in dataclasses.fields(schema)} or "gains" not in overrides:
        return overrides
    overrides = dict(overrides)
    if overrides["gains"] == "auto":
        del overrides["gains"]
        overrides.setdefault("gains_auto", True)
    else:
        overrides.setdefault("gains_auto", False)
    return overrides


def _clear_replaced_maps(obj, overrides: dict):
    for key, value in overrides.items():
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            _clear_replaced_maps(current, value)
        elif current is None and isinstance(value, dict):
            sub = _dataclass_type(type(obj), key)
            if sub is not None:
                setattr(obj, key, sub())
