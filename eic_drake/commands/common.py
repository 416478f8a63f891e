"""Helpers shared by the command modules: ``--set`` parsing, tables, JSON output."""

from __future__ import annotations

from ..report import format_table  # noqa: F401 (re-exported)
from ..scenario import parse_overrides


def add_scenario_arguments(parser, duration=True):
    """``NAME``, ``--duration``, ``--wall-limit``, ``--seed``, ``--set KEY=VALUE`` (repeatable).

    Numeric options are range-checked by the parser (:data:`eic_drake.schema.OPTION_LIMITS`).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        A verb's sub-parser.
    duration : bool
        Add ``--duration`` (verbs that do not simulate leave it out).
    """
    parser.add_argument("name", metavar="NAME", help="experiment name (see 'eic-drake list')")
    if duration:
        parser.add_argument("--duration", type=float, default=None, help="simulated seconds")
        parser.add_argument("--wall-limit", type=float, default=None, metavar="SECONDS",
                            help="wall-clock seconds after which a run stops with status wall_limit, "
                                 "its log kept (scenario key wall_limit, default 600)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the gap, noise and draws")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key with a YAML value (nested keys with dots)")


def overrides_of(args) -> dict:
    """The nested overrides of the ``--set`` options.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments (its ``overrides`` list and ``wall_limit``, if any).
    """
    tree = parse_overrides(getattr(args, "overrides", []))
    if getattr(args, "wall_limit", None) is not None:
        tree["wall_limit"] = args.wall_limit
    return tree


def dump_json(data) -> str:
    """Indented JSON (NumPy scalars and arrays, paths converted).

    Parameters
    ----------
    data : object
        JSON-serialisable data.
    """
    from ..io import json_text

    return json_text(data)
