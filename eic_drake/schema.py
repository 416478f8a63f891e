"""One schema of allowed values: scenario keys, command-line options, library entry points.

Every value a user gives is checked here before anything is built (see
docs/errors.md#validation): its type (from the scenario dataclass's annotations, or the
option's kind), that it is finite, and its range (:data:`SCENARIO_LIMITS`,
:data:`OPTION_LIMITS`). A failed check raises :class:`~eic_drake.errors.ConfigurationError`
with one line naming the key, the value and the allowed range, e.g.

    'duration' = 1e+09 is too large (allowed 0 < duration <= 1e+05 s)

The tables are data: ``tests/test_bad_inputs.py`` generates its catalogue from them.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Optional

import numpy as np

from .errors import ConfigurationError


@dataclasses.dataclass(frozen=True)
class Limit:
    """An allowed interval of a number: ``lo <(=) x <(=) hi``, finite, optionally an integer.

    Attributes
    ----------
    lo, hi : float or None
        Bounds (``None``: unbounded on that side; the value must still be finite).
    lo_open, hi_open : bool
        Strict bounds.
    integer : bool
        The value must be an integer (counts, seeds, steps).
    unit : str
        Unit printed after the range.
    label : str
        How messages name the key (default ``'KEY'``).
    """

    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    unit: str = ""
    label: str = ""

    def describe(self, key: str) -> str:
        """The range as text, e.g. ``0 < duration <= 1e+05 s``.

        Parameters
        ----------
        key : str
            Name printed in the middle.
        """
        parts = []
        if self.lo is not None:
            parts.append(f"{_num(self.lo)} {'<' if self.lo_open else '<='} ")
        parts.append(key)
        if self.hi is not None:
            parts.append(f" {'<' if self.hi_open else '<='} {_num(self.hi)}")
        if self.lo is None and self.hi is None:
            parts.append(" finite")
        text = "".join(parts) + (f" {self.unit}" if self.unit else "")
        return ("integer " if self.integer else "") + text

    def check(self, key: str, value):
        """``value`` if allowed, else :class:`ConfigurationError` naming key, value and range.

        Parameters
        ----------
        key : str
            Key or option name (in the message).
        value : int or float
            The value (``bool`` is not a number here).
        """
        name = self.label or f"'{key}'"
        allowed = f"(allowed {self.describe(key)})"
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            kind = "an integer" if self.integer else "a number"
            raise ConfigurationError(f"{name} needs {kind}, got {value!r} {allowed}")
        if self.integer and not float(value).is_integer():
            raise ConfigurationError(f"{name} needs an integer, got {value!r} {allowed}")
        v = float(value)
        if not math.isfinite(v):
            raise ConfigurationError(f"{name} must be {self._phrase()}, got {_num(v)} {allowed}")
        low = self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo)
        high = self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi)
        if low and self.lo != 0:
            raise ConfigurationError(f"{name} = {_num(value)} is too small {allowed}")
        if low:
            raise ConfigurationError(f"{name} must be {self._phrase()}, got {_num(value)} {allowed}")
        if high:
            raise ConfigurationError(f"{name} = {_num(value)} is too large {allowed}")
        return int(value) if self.integer else value

    def _phrase(self) -> str:
        if self.lo == 0 and self.lo_open:
            return "positive and finite"
        if self.lo == 0:
            return "non-negative and finite"
        return "finite"

    def parse(self, option: str):
        """An ``argparse`` ``type=`` function: text -> checked number.

        Parameters
        ----------
        option : str
            The option (``--runs``) named in the message.
        """
        def convert(text: str):
            try:
                value = int(text) if self.integer else float(text)
            except ValueError:
                kind = "an integer" if self.integer else "a number"
                raise ConfigurationError(
                    f"{option} needs {kind}, got '{text}' (allowed {self.describe(option)})") from None
            return dataclasses.replace(self, label=option).check(option, value)

        convert.__name__ = "number"
        return convert


def _num(x) -> str:
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x)) if abs(int(x)) < 10 ** 12 else f"{float(x):.6g}"
    return f"{float(x):.6g}"


_POS = dict(lo=0.0, lo_open=True)
_NONNEG = dict(lo=0.0)
_GAIN = Limit(0.0, 1e9, lo_open=True)
MAX_DURATION = 1e5
MAX_SEED = 2 ** 32

#: Scenario key (dotted path; ``NAME.*`` for every entry of a mapping or list) -> limit.
#: A number not listed must be finite (and ``|x| <= 1e12``).
SCENARIO_LIMITS: dict = {
    "seed": Limit(0, MAX_SEED, hi_open=True, integer=True),
    "duration": Limit(hi=MAX_DURATION, unit="s", **_POS),
    "wall_limit": Limit(hi=1e6, unit="s (wall clock)", **_POS),
    "simulator_config.max_step_size": Limit(hi=1e3, unit="s", **_POS),
    "simulator_config.accuracy": Limit(hi=1.0, **_POS),
    "simulator_config.start_time": Limit(0.0, 0.0, unit="s (runs start at 0)"),
    "simulator_config.target_realtime_rate": Limit(hi=1e6, **_NONNEG),
    "rate": Limit(hi=1e5, unit="Hz", **_POS),
    "estimator_bandwidth": Limit(hi=1e6, unit="rad/s", **_POS),
    "input_limit": Limit(hi=1e6, **_POS),
    "steady_window": Limit(hi=MAX_DURATION, unit="s", **_NONNEG),
    "unactuated_bound": Limit(hi=1e3, unit="rad", **_POS),
    "actuated_bound": Limit(hi=1e6, **_POS),
    "gains.kp1": dataclasses.replace(_GAIN, label="gain 'kp1'"),
    "gains.kd1": dataclasses.replace(_GAIN, label="gain 'kd1'"),
    "gains.kp2": dataclasses.replace(_GAIN, label="gain 'kp2'"),
    "gains.kd2": dataclasses.replace(_GAIN, label="gain 'kd2'"),
    **{f"{g}{i}": dataclasses.replace(_GAIN, label=f"gain {g}{i}") for g in "ab" for i in range(4)},
    "alpha": dataclasses.replace(_GAIN, label="alpha"),
    "disturbance.time": Limit(hi=MAX_DURATION, unit="s", **_NONNEG),
    "disturbance.impulse": Limit(-1e3, 1e3, unit="N s"),
    "disturbance.duration": Limit(hi=1e3, unit="s", **_POS),
    "initial_state.*": Limit(-1e3, 1e3, unit="rad or m"),
    "initial_velocity.*": Limit(-1e4, 1e4, unit="rad/s or m/s"),
    "reference.*": Limit(-1e4, 1e4),
    "gap_options.*": Limit(hi=1e6, **_NONNEG),
    "gap_options.encoder_counts": Limit(0, 2 ** 31, hi_open=True, integer=True),
    "gap_options.delay_steps": Limit(0, 10_000, integer=True),
    "points": Limit(5, 1_000_000, integer=True),
    "data_duration": Limit(hi=MAX_DURATION, unit="s", **_POS),
    "kn.*": Limit(hi=1e9, **_NONNEG),
    "variance_limit.*": Limit(hi=1e9, **_POS),
    "lqr_q.*": Limit(hi=1e12, **_NONNEG),
    "lqr_r.*": Limit(hi=1e12, **_POS),
    "lqr.q.*": Limit(hi=1e12, **_NONNEG),
    "lqr.r.*": Limit(hi=1e12, **_POS),
    "data_runs.*": Limit(-1e4, 1e4),
    "dither.*": Limit(-1e4, 1e4),
}
_ANY_NUMBER = Limit(-1e12, 1e12)
_ANY_INTEGER = Limit(-2 ** 63, 2 ** 63, hi_open=True, integer=True)

#: Command-line option ``dest`` -> limit (applied to every verb's option of that name).
OPTION_LIMITS: dict = {
    "duration": SCENARIO_LIMITS["duration"],
    "seed": SCENARIO_LIMITS["seed"],
    "wall_limit": SCENARIO_LIMITS["wall_limit"],
    "runs": Limit(1, 1_000_000, integer=True),
    "workers": Limit(1, 1024, integer=True),
    "timeout": Limit(hi=3600.0, unit="s", **_POS),
    "box_actuated": Limit(hi=1e3, unit="rad or m", **_NONNEG),
    "box_unactuated": Limit(hi=1e3, unit="rad", **_NONNEG),
    "points": SCENARIO_LIMITS["points"],
    "data_duration": SCENARIO_LIMITS["data_duration"],
    "tune_seed": SCENARIO_LIMITS["seed"],
    "samples": Limit(0, 100_000, integer=True),
    "rays": Limit(0, 10_000, integer=True),
    "iterations": Limit(0, 10_000, integer=True),
    "degree": Limit(1, 5, integer=True),
    "maxiter": Limit(1, 100_000, integer=True),
    "popsize": Limit(1, 10_000, integer=True),
    "eps": Limit(hi=1.0, **_POS),
    "spread": Limit(hi=1e6, **_POS),
    "tolerance": Limit(hi=1e3, **_POS),
    "quantile": Limit(0.0, 1.0, lo_open=True, hi_open=True),
    "converged_after": Limit(hi=MAX_DURATION, unit="s", **_NONNEG),
}


def limit_of(path: str) -> Optional[Limit]:
    """The limit of a scenario key: exact dotted path, then ``PARENT.*``, then the last name.

    Parameters
    ----------
    path : str
        Dotted key, list indices as ``.*`` (``kn.*``, ``reference.theta1.*``).
    """
    if path in SCENARIO_LIMITS:
        return SCENARIO_LIMITS[path]
    parts = path.split(".")
    for k in range(len(parts) - 1, 0, -1):
        key = ".".join(parts[:k]) + ".*"
        if key in SCENARIO_LIMITS:
            return SCENARIO_LIMITS[key]
    return SCENARIO_LIMITS.get(parts[-1])


# ----------------------------------------------------------------------------- scenarios

def _struct_fields(hint):
    """``{name: type}`` of a dataclass or of a Drake struct bound with ``__fields__`` (SimulatorConfig)."""
    if dataclasses.is_dataclass(hint):
        return typing.get_type_hints(hint)
    fields = getattr(hint, "__fields__", None)
    if isinstance(hint, type) and isinstance(fields, tuple) and all(hasattr(f, "name") for f in fields):
        return {f.name: f.type for f in fields}
    return None


def _describe_type(hint) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Union:
        inner = [a for a in args if a is not type(None)]
        return _describe_type(inner[0]) + " or null"
    if _struct_fields(hint) is not None:
        return "a mapping"
    if origin is dict or hint is dict:
        return "a mapping"
    if origin is list or hint is list:
        return "a list"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(hint, str(hint))


def check_value(path: str, value, hint):
    """Check one scenario value against its annotation and limit (recursively).

    Parameters
    ----------
    path : str
        Dotted key (for the message and the limit lookup).
    value : object
        The value (plain YAML data or a dataclass instance).
    hint : type
        The field's annotation (``float``, ``Optional[Disturbance]``, ``dict[str, float]``, ...).
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Union:
        if value is None and type(None) in args:
            return
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    key = path.replace(".*", "")

    def wrong():
        lim = limit_of(path)
        extra = f" (allowed {lim.describe(key)})" if lim is not None and hint in (int, float) else ""
        raise ConfigurationError(f"scenario key '{key}' needs {_describe_type(hint)}, got {value!r}{extra}")

    hints = _struct_fields(hint)
    if hints is not None:
        if isinstance(value, dict):
            items = value
        elif isinstance(value, hint):
            items = {name: getattr(value, name) for name in hints}
        else:
            wrong()
        for name, item in items.items():
            if name in hints:
                check_value(f"{path}.{name}", item, hints[name])
        return
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            wrong()
        inner = args[1] if len(args) == 2 else float
        for name, item in value.items():
            if not isinstance(name, str):
                raise ConfigurationError(f"scenario key '{key}' needs names as keys, got {name!r}")
            check_value(f"{path}.{name}", item, inner)
        return
    if origin is list or hint is list:
        if not isinstance(value, (list, tuple)):
            wrong()
        inner = args[0] if args else None
        if inner is not None:
            for item in value:
                check_value(path if path.endswith(".*") else f"{path}.*", item, inner)
        return
    if hint is bool:
        if not isinstance(value, (bool, np.bool_)):
            wrong()
        return
    if hint is str:
        if not isinstance(value, str) or not value.strip():
            wrong()
        return
    if hint in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            wrong()
        lim = limit_of(path) or (_ANY_INTEGER if hint is int else _ANY_NUMBER)
        if hint is int and not lim.integer:
            lim = dataclasses.replace(lim, integer=True)
        lim.check(key, value)


def check_overrides(overrides: dict, schema):
    """Type and range check of ``--set`` overrides before they are merged (one line each).

    Parameters
    ----------
    overrides : dict
        Nested overrides (unknown keys were rejected before).
    schema : type
        The scenario dataclass.
    """
    hints = typing.get_type_hints(schema)
    for name, value in overrides.items():
        if name in hints:
            check_value(name, value, hints[name])


def check_scenario(scenario):
    """Check every field of a scenario (after merging) against its type and limit.

    Parameters
    ----------
    scenario : dataclass instance
        A scenario (any experiment's dataclass).
    """
    hints = typing.get_type_hints(type(scenario))
    for f in dataclasses.fields(scenario):
        check_value(f.name, getattr(scenario, f.name), hints[f.name])
    return scenario


def leaf_keys(scenario) -> list:
    """``[(key, annotation, value)]`` of every number-valued key of a scenario.

    Numbers inside lists are given once per list with the key ``NAME.*`` and the whole
    list as value; ``gap_options`` lists every reality-gap option. The catalogue test
    tries each key with a wrong type, an out-of-range and a non-finite value.

    Parameters
    ----------
    scenario : dataclass instance
        A default scenario.
    """
    from .gap import RealityGap

    out = []

    def numeric_list(hint) -> bool:
        while typing.get_origin(hint) is list:
            hint = typing.get_args(hint)[0] if typing.get_args(hint) else None
        return hint in (int, float)

    def walk(path, value, hint):
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        if origin is typing.Union:
            hint = next(a for a in args if a is not type(None))
            if value is None:
                value = hint() if dataclasses.is_dataclass(hint) else 1.0
            origin, args = typing.get_origin(hint), typing.get_args(hint)
        fields = _struct_fields(hint)
        if fields is not None:
            for name, sub in fields.items():
                walk(f"{path}.{name}", getattr(value, name), sub)
        elif hint in (int, float):
            out.append((path, hint, value))
        elif origin is list and numeric_list(hint) and value:
            out.append((f"{path}.*", hint, value))
        elif path == "gap_options":
            gap_hints = typing.get_type_hints(RealityGap)
            for f in dataclasses.fields(RealityGap):
                out.append((f"gap_options.{f.name}", gap_hints[f.name], getattr(RealityGap(), f.name)))
        elif origin is dict and isinstance(value, dict):
            for name, item in value.items():
                walk(f"{path}.{name}", item, args[1])

    hints = typing.get_type_hints(type(scenario))
    for f in dataclasses.fields(scenario):
        walk(f.name, getattr(scenario, f.name), hints[f.name])
    return out


# ----------------------------------------------------------------------------- library entry points

def check_state(name: str, value, length: int, names=None) -> np.ndarray:
    """A finite vector of ``length`` entries, or :class:`ConfigurationError` naming it.

    Parameters
    ----------
    name : str
        What the vector is (``q0``, ``bem_guess``).
    value : array_like
        The vector.
    length : int
        Required length.
    names : sequence of str, optional
        Entry names for the message.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} needs {length} numbers, got {value!r}") from None
    if a.ndim != 1 or a.shape[0] != length:
        what = f" ({', '.join(names)})" if names else ""
        raise ConfigurationError(f"{name} needs {length} values{what}, got {np.shape(a)[0] if a.ndim == 1 else np.shape(a)}: "
                                 f"{np.asarray(value).tolist()}")
    if not np.all(np.isfinite(a)):
        raise ConfigurationError(f"{name} is not finite: {a.tolist()}")
    return a


def check_simulate_inputs(loop, duration, q0, v0, bem_guess=None, wall_limit=None) -> tuple:
    """Check :func:`~eic_drake.simulation.simulate`'s arguments before anything reaches C++.

    Drake's ``SetPositions`` and the BEM warm start abort the process (a DEMAND) on a wrong
    length; here they raise :class:`ConfigurationError` instead.

    Parameters
    ----------
    loop : ClosedLoop
        The loop (its plant and partition give the lengths).
    duration : float
        Simulated seconds (:data:`SCENARIO_LIMITS` ``duration``).
    q0, v0 : array_like
        Initial plant positions and velocities.
    bem_guess : array_like, optional
        BEM warm start (m entries, controller coordinates).
    wall_limit : float, optional
        Wall-clock limit (s).

    Returns
    -------
    tuple
        ``(q0, v0, bem_guess)`` as float arrays.
    """
    from .interrupts import raise_if_pending

    raise_if_pending()  # a command interrupted during an earlier simulation stops here
    SCENARIO_LIMITS["duration"].check("duration", duration)
    if wall_limit is not None:
        SCENARIO_LIMITS["wall_limit"].check("wall_limit", wall_limit)
    plant = loop.plant
    names = list(loop.partition.joint_names)
    try:
        q0 = check_state("q0 (initial positions)", q0, plant.num_positions(), names)
        v0 = check_state("v0 (initial velocities)", v0, plant.num_velocities(), names)
    except ConfigurationError as exc:
        if "not finite" in str(exc):
            raise ConfigurationError(f"initial state is not finite: {str(exc).split(': ', 1)[1]}") from None
        raise
    if bem_guess is not None:
        bem_guess = check_state("bem_guess", bem_guess, loop.partition.m, list(loop.partition.unactuated_names))
    return q0, v0, bem_guess
