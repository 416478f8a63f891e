"""The ``eic-drake`` command line.

Verbs are contributed by the modules listed in :data:`COMMAND_MODULES`; each defines
``register(subparsers)`` adding its sub-commands with ``set_defaults(func=...)``. A
user error (unknown experiment, unknown key, bad value, unreadable file) prints one line
naming it and exits 2; a run that diverges is a result (exit 0). Exit codes and the
interrupt and disk-full behaviour are in docs/errors.md#exit-codes.
"""

from __future__ import annotations

from .blas import pin_one_thread

# One BLAS thread for the command line and the worker processes it starts, before numpy is
# imported: a GP run's last bits depend on the thread count, and the GP's small products
# are faster on one thread (docs/simulation.md#repeatability). A value the user set wins.
pin_one_thread()

import argparse  # noqa: E402
import errno  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402

from . import __version__, interrupts  # noqa: E402
from .errors import DiskFullError, EicError  # noqa: E402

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


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line (``eic-drake: error: ...``), exit 2."""

    def error(self, message):
        """Print ``message`` on one line and exit 2.

        Parameters
        ----------
        message : str
            argparse's message.
        """
        verb = self.prog.split()[-1] + ": " if " " in self.prog else ""
        print(f"eic-drake: error: {verb}{message}", file=sys.stderr)
        raise SystemExit(2)


def _apply_option_limits(parser: argparse.ArgumentParser):
    """Give every numeric option named in :data:`~eic_drake.schema.OPTION_LIMITS` its range check."""
    from .schema import OPTION_LIMITS

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in set(action.choices.values()):
                _apply_option_limits(sub)
        elif action.dest in OPTION_LIMITS and action.type in (int, float) and action.option_strings:
            action.type = OPTION_LIMITS[action.dest].parse(action.option_strings[-1])


def build_parser() -> argparse.ArgumentParser:
    """The ``eic-drake`` argument parser with the verbs of every :data:`COMMAND_MODULES` entry.

    Numeric options are range-checked from :data:`eic_drake.schema.OPTION_LIMITS`.
    """
    parser = OneLineParser(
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
    _apply_option_limits(parser)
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
        Exit code: 0 done (a diverged or wall-limited run included), 1 disk full, 2 a user
        error, 130 interrupted (SIGINT or SIGTERM; a run's files are written first).
    """
    previous = interrupts.install() if threading.current_thread() is threading.main_thread() else None
    try:
        try:
            parser = build_parser()
            args = parser.parse_args(argv)
        except SystemExit as exc:  # a usage error (2, printed on one line); --help/--version exit as usual
            if not exc.code:
                raise
            return int(exc.code)
        try:
            code = args.func(args)
        except DiskFullError as exc:
            print(f"eic-drake: error: {exc}", file=sys.stderr)
            return 1
        except OSError as exc:
            if exc.errno != errno.ENOSPC:
                raise
            print(f"eic-drake: error: disk full: {exc.filename or exc}", file=sys.stderr)
            return 1
        if interrupts.pending() and not code:  # a simulation took the interrupt and the verb went on
            print("eic-drake: interrupted", file=sys.stderr)
            return 130
        return int(code or 0)
    except EicError as exc:
        print(f"eic-drake: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("eic-drake: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            interrupts.restore(previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
