"""Verb ``diagram``: a picture of an experiment's closed-loop diagram.

The closed loop is built exactly as ``eic-drake run`` builds it (same scenario, same
``--set`` overrides), then Drake's ``GetGraphvizString`` describes it and Graphviz's
``dot`` renders it to SVG or PNG. ``--out FILE.dot`` writes the Graphviz source itself
and needs no Graphviz. When ``dot`` is missing the command says how to install it in one
line and exits 2.
"""

from __future__ import annotations

from ..graphviz import (FORMATS, INSTALL_HINT, GraphvizMissing, dot_executable, graphviz_string,  # noqa: F401
                        output_format, render)
from .common import add_scenario_arguments, overrides_of


def register(sub):
    p = sub.add_parser("diagram", help="render an experiment's closed-loop diagram (Graphviz) to SVG or PNG")
    add_scenario_arguments(p, duration=False)
    p.add_argument("--out", required=True, metavar="FILE.svg|png|dot",
                   help="output file; the suffix picks the format (.dot: Graphviz source, no Graphviz needed)")
    p.add_argument("--depth", type=int, default=1,
                   help="levels of nested diagrams to expand (default 1: the closed loop's blocks; "
                        "2 also opens the estimator, motor and friction sub-diagrams)")
    p.set_defaults(func=cmd_diagram)


def cmd_diagram(args):
    fmt = output_format(args.out)
    if fmt != "dot":
        dot_executable()  # fail before building anything
    source = graphviz_string(args.name, overrides_of(args), seed=args.seed, max_depth=args.depth)
    path = render(source, args.out, fmt)
    print(f"wrote {path} (closed loop of {args.name})")
    return 0
