"""Every public function, method and class of the package documents its parameters.

Scope: the modules of ``eic_drake`` (all sub-packages) and ``eic_drake.diagrams``; public means no
leading underscore, defined in that module (not imported into it). Checked:

- functions and methods defined in a public class: every parameter except ``self`` /
  ``cls`` is named in the numpydoc ``Parameters`` (or ``Other Parameters``) section of
  the docstring, as ``name : type``, ``name`` or ``a, b : type``; ``*args`` and
  ``**kwargs`` as ``*args`` / ``**kwargs``. An overriding method without a docstring
  of its own is documented by the method it overrides (``inspect.getdoc``);
- classes: the parameters of ``__init__`` in the class docstring's ``Parameters``
  section (numpydoc's convention) or in ``__init__``'s own;
- dataclasses: every field declared in the class in the class docstring's
  ``Parameters`` or ``Attributes`` section, or by a ``#:`` comment on the line(s) above
  the field (the Sphinx convention this code base uses); a field redeclared with a new
  default may be documented by a base class;
- every public module-level function and every public class has a docstring.

Modelled on python-control's ``control/tests/docstrings_test.py``, stricter: a missing
parameter fails instead of warning. :data:`CALLBACKS` lists the only exemptions.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import re

import pytest

import eic_drake
import eic_drake.diagrams

#: Exempt by name: framework callbacks whose signature is fixed by the caller.
#: Drake's ``LeafSystem`` overrides (``Do*``), and the command modules' ``register(sub)``
#: and ``cmd_*(args)`` handlers that argparse calls (documented by their ``--help``).
CALLBACKS = (
    re.compile(r"^Do[A-Z]\w*$"),
    re.compile(r"^eic_drake\.commands\.\w+\.(register|cmd_\w+)$"),
    # installed by pydrake's TemplateSystem on every instantiation (not this library's code)
    re.compile(r"^(ToScalarType|ToAutoDiffXd|ToSymbolic)\w*$"),
)

_SECTION = re.compile(r"^(?P<title>[A-Z][A-Za-z ]+)\n-{3,}\s*$", re.M)
_NAME = r"\*{0,2}[A-Za-z_]\w*"
_ENTRY = re.compile(rf"^(?P<names>{_NAME}(?:\s*,\s*{_NAME})*)\s*(?::.*)?$")


def modules():
    """Every module of ``eic_drake`` (recursively) and ``eic_drake.diagrams``."""
    found = []
    for package in (eic_drake, eic_drake.diagrams):
        if package not in found:
            found.append(package)
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            if module not in found:
                found.append(module)
    return found


def sections(docstring: str) -> dict:
    """numpydoc sections of a cleaned docstring: title -> body text."""
    out = {}
    matches = list(_SECTION.finditer(docstring))
    for k, match in enumerate(matches):
        end = matches[k + 1].start() if k + 1 < len(matches) else len(docstring)
        out[match.group("title").strip()] = docstring[match.end():end]
    return out


def documented_names(docstring, titles=("Parameters", "Other Parameters")) -> set:
    """Names given in a docstring's parameter sections (entries at the section's indent)."""
    names = set()
    for title, body in sections(inspect.cleandoc(docstring or "")).items():
        if title not in titles:
            continue
        lines = [ln for ln in body.splitlines() if ln.strip()]
        if not lines:
            continue
        indent = min(len(ln) - len(ln.lstrip()) for ln in lines)
        for line in lines:
            if len(line) - len(line.lstrip()) != indent:
                continue
            match = _ENTRY.match(line.strip())
            if match:
                names.update(n.strip() for n in match.group("names").split(","))
    return names


def _spelled(param: inspect.Parameter) -> str:
    if param.kind is inspect.Parameter.VAR_POSITIONAL:
        return "*" + param.name
    if param.kind is inspect.Parameter.VAR_KEYWORD:
        return "**" + param.name
    return param.name


def _parameters(func) -> list:
    try:
        signature = inspect.signature(func)
    except (TypeError, ValueError):  # builtins without a signature
        return []
    return [p for p in signature.parameters.values() if p.name not in ("self", "cls")]


def _exempt(qualified: str, name: str) -> bool:
    return any(rx.match(name) or rx.match(qualified) for rx in CALLBACKS)


def _commented_fields(cls) -> set:
    """Dataclass fields preceded by a ``#:`` comment line in the class source."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return set()
    names = set()
    previous = ""
    for line in source.splitlines():
        stripped = line.strip()
        match = re.match(r"^([A-Za-z_]\w*)\s*:", stripped)
        if match and previous.startswith("#:"):
            names.add(match.group(1))
        if stripped.startswith("#:") or (previous.startswith("#:") and stripped.startswith("#")):
            previous = "#:"
        else:
            previous = stripped
    return names


def public_objects():
    """``(qualified name, object, owning class or None)`` for everything checked."""
    seen = set()
    for module in modules():
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if not (inspect.isfunction(obj) or inspect.isclass(obj)) or id(obj) in seen:
                continue
            seen.add(id(obj))
            qualified = f"{module.__name__}.{name}"
            yield qualified, obj, None
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    if isinstance(member, (staticmethod, classmethod)):
                        member = member.__func__
                    if inspect.isfunction(member):
                        yield f"{qualified}.{attr}", member, obj


def undocumented(qualified: str, obj, owner) -> list:
    """Problems of one object (empty when fully documented)."""
    name = qualified.rsplit(".", 1)[-1]
    if _exempt(qualified, name):
        return []
    # a method without a docstring of its own takes its base class's (inspect.getdoc)
    doc = inspect.getdoc(obj) if owner is None else inspect.getdoc(getattr(owner, name, obj))
    if inspect.isfunction(obj):
        params = _parameters(obj)
        if not params:
            return [] if (doc or owner is not None) else [f"{qualified}: no docstring"]
        if not doc:
            return [f"{qualified}: no docstring (parameters {', '.join(_spelled(p) for p in params)})"]
        have = documented_names(doc)
        return [f"{qualified}: parameter '{_spelled(p)}' not documented"
                for p in params if _spelled(p) not in have]
    # a class
    if not inspect.getdoc(obj) or obj.__doc__ is None:
        return [f"{qualified}: no docstring"]
    problems = []
    if dataclasses.is_dataclass(obj):
        # a field redeclared with a new default keeps the documentation of a base class
        have = set()
        for cls in obj.__mro__:
            if dataclasses.is_dataclass(cls) and cls.__doc__:
                have |= documented_names(cls.__doc__, ("Parameters", "Attributes", "Other Parameters"))
                have |= _commented_fields(cls)
        own = vars(obj).get("__annotations__", {})  # inherited fields are checked on their class
        for field in dataclasses.fields(obj):
            if field.name in own and field.init and not field.name.startswith("_") and field.name not in have:
                problems.append(f"{qualified}: field '{field.name}' not documented")
        return problems
    init = vars(obj).get("__init__")
    # only an __init__ written in the class (not one that typing.Protocol installs)
    if inspect.isfunction(init) and init.__qualname__ == f"{obj.__qualname__}.__init__":
        have = documented_names(obj.__doc__) | documented_names(init.__doc__)
        problems += [f"{qualified}: __init__ parameter '{_spelled(p)}' not documented"
                     for p in _parameters(init) if _spelled(p) not in have]
    return problems


def test_the_parser_reads_numpydoc_parameter_sections():
    doc = """Summary.

    Parameters
    ----------
    a, b : float
        Two numbers,
        over two lines: not an entry.
    plain
    *args, **kwargs
        Passed on.

    Returns
    -------
    c : float
    """
    assert documented_names(doc) == {"a", "b", "plain", "*args", "**kwargs"}


def test_the_check_finds_an_undocumented_parameter():
    def documented(x, y=1):
        """Add.

        Parameters
        ----------
        x : float
        """

    assert undocumented("m.documented", documented, None) == ["m.documented: parameter 'y' not documented"]


def test_the_scan_covers_the_package():
    names = {q for q, _, _ in public_objects()}
    for expected in ("eic_drake.experiment.run_experiment", "eic_drake.closed_loop.build_closed_loop",
                     "eic_drake.controllers.eic.EicFamilyController", "eic_drake.diagrams.furuta.furuta_eic_scenario"):
        assert expected in names


def test_every_public_parameter_is_documented():
    problems = [p for q, obj, owner in public_objects() for p in undocumented(q, obj, owner)]
    assert not problems, f"{len(problems)} undocumented:\n" + "\n".join(problems)
