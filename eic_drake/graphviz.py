"""Pictures of a closed loop: Drake's ``GetGraphvizString`` rendered by Graphviz's ``dot``.

Used by ``eic-drake diagram`` and by the notebooks. The closed loop is built exactly as
``eic-drake run`` builds it (same scenario, same ``--set`` overrides). ``.dot`` output is
the Graphviz source itself and needs no Graphviz.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Optional

from .errors import ConfigurationError
from .experiment import get_experiment, make_scenario

__all__ = ["FORMATS", "INSTALL_HINT", "GraphvizMissing", "dot_executable", "graphviz_string", "output_format",
           "render"]

#: Output formats by file suffix (``dot`` means the Graphviz source, no rendering).
FORMATS = {".svg": "svg", ".png": "png", ".dot": "dot"}

#: The one-line install hint printed when Graphviz is missing.
INSTALL_HINT = ("Graphviz 'dot' is not installed: install it with `apt-get install graphviz` "
                "(or `conda install graphviz`, `brew install graphviz`)")


class GraphvizMissing(ConfigurationError):
    """Graphviz's ``dot`` is not on ``PATH``."""


def graphviz_string(name: str, overrides: Optional[dict] = None, seed: Optional[int] = None,
                    max_depth: int = 1) -> str:
    """Graphviz source of an experiment's closed-loop diagram.

    Parameters
    ----------
    name : str
        Experiment name (``eic-drake list``).
    overrides : dict, optional
        Nested scenario overrides (as from ``--set``).
    seed : int, optional
        Seed of the scenario (changes nothing in the picture but is accepted for symmetry
        with ``run``).
    max_depth : int
        Levels of nested diagrams to expand (1: the closed loop's blocks; 2 also opens
        the estimator, motor and friction sub-diagrams).

    Returns
    -------
    str
        The ``dot`` source from Drake's ``GetGraphvizString``.
    """
    if max_depth < 1:
        raise ConfigurationError(f"--depth must be >= 1, got {max_depth}")
    scenario = make_scenario(name, overrides, seed=seed)
    setup = get_experiment(name).build(scenario)
    return setup.loop.diagram.GetGraphvizString(max_depth=max_depth, options={"plant/split": "I/O"})


def output_format(path) -> str:
    """The format (``svg``, ``png`` or ``dot``) named by a file's suffix.

    Parameters
    ----------
    path : str or pathlib.Path
        Output file name.

    Returns
    -------
    str
        One of the values of :data:`FORMATS`; :class:`ConfigurationError` otherwise.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ConfigurationError(f"--out must end in {', '.join(FORMATS)}, got '{path}'")
    return FORMATS[suffix]


def dot_executable() -> str:
    """Path of Graphviz's ``dot``; :class:`GraphvizMissing` with the install hint otherwise."""
    exe = shutil.which("dot")
    if exe is None:
        raise GraphvizMissing(INSTALL_HINT)
    return exe


def render(source: str, out, fmt: Optional[str] = None) -> Path:
    """Write Graphviz source to ``out``, rendered by ``dot`` unless the format is ``dot``.

    Parameters
    ----------
    source : str
        Graphviz source (as from :func:`graphviz_string`).
    out : str or pathlib.Path
        Output file; its parent folder is created.
    fmt : str, optional
        ``svg``, ``png`` or ``dot`` (default: from the suffix of ``out``).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    out = Path(out)
    fmt = output_format(out) if fmt is None else fmt
    exe = None if fmt == "dot" else dot_executable()
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigurationError(f"cannot create the folder of '{out}': {exc.strerror or exc}") from None
    if fmt == "dot":
        try:
            out.write_text(source)
        except OSError as exc:
            raise ConfigurationError(f"cannot write '{out}': {exc.strerror or exc}") from None
        return out
    proc = subprocess.run([exe, f"-T{fmt}", "-o", str(out)], input=source.encode(), capture_output=True)
    if proc.returncode != 0:
        msg = proc.stderr.decode(errors="replace").strip().splitlines()
        raise ConfigurationError(f"dot failed writing '{out}': {msg[-1] if msg else f'exit {proc.returncode}'}")
    return out
