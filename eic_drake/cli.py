"""The ``eic-drake`` command line.

Verbs are contributed by the modules listed in :data:`COMMAND_MODULES`; each defines
``register(subparsers)`` adding its sub-commands with ``set_defaults(func=...)``. A
user error (unknown experiment, unknown key, bad value, unreadable file) prints one line
naming it and exits 2; a run that diverges is a result (exit 0).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .errors import EicError

#: Modules that add verbs to the command line.
COMMAND_MODULES = [
    "eic_drake.commands.core",
    "eic_drake.commands.analysis",
    "eic_drake.commands.verify",
    "eic_drake.commands.montecarlo",
    "eic_drake.commands.faults",
    "eic_drake.commands.diagram",
    "eic_drake.commands.ceic",
    "eic_drake.commands.gp",
    "eic_drake.commands.roa",
    "eic_drake.commands.export",
]


def build_parser() -> argparse.ArgumentParser:
    """The ``eic-drake`` argument parser with the verbs of every :data:`COMMAND_MODULES` entry."""
    parser = argparse.ArgumentParser(
        prog="eic-drake",
        description="EIC-family balance controllers and GP models in Drake: run the papers' experiments.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            print(f"eic-drake: warning: command module {name} is missing; its verbs are unavailable",
                  file=sys.stderr)
            continue
        module.register(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the console script.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 done (a diverged run included), 2 a user error, 130 interrupted.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except EicError as exc:
        print(f"eic-drake: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("eic-drake: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
